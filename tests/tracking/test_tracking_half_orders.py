"""Vold-Kalman defaults that respect the engine: half-order caps and joint neighbours (issue 12).

Truth: analytic run-ups (synthetic.py) whose 3rd order is the study's resonance (71.9 rpm peak at
850 rpm, -3 dB width 120 rpm) with and without engine half orders 2.5 and 3.5 at 40 % of that
peak; the half orders must not change the default Vold-Kalman peak by more than 2 %.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from torsion.ingest.tracking import synthetic as sy
from torsion.ingest.tracking import track_run

PEAK = 71.9


def _run(sweep: float, half_orders: bool, ratio: float = 1.0):
    comps = [sy.OrderComponent(3.0, PEAK, 850.0, 120.0, 30.0)]
    if half_orders:
        comps += [
            sy.OrderComponent(2.5, 0.4 * PEAK, phase_deg=10.0),
            sy.OrderComponent(3.5, 0.4 * PEAK, phase_deg=70.0),
        ]
    channels = {"gearbox_input": sy.SyntheticChannel(comps, 0.2)}
    return sy.swept_run(channels, 650.0, 2000.0, 10.0 / sweep, 2048.0, seed=1)


@pytest.mark.parametrize("sweep", [1.0, 3.0])
def test_half_orders_do_not_leak_into_the_default_vkf_peak(sweep):
    clean = track_run(_run(sweep, False), orders=(3,), method="vkf", maps=False)
    noisy = track_run(_run(sweep, True), orders=(3,), method="vkf", maps=False)
    p0 = clean.order("gearbox_input", 3).resonance.peak_amplitude_rpm
    p1 = noisy.order("gearbox_input", 3).resonance.peak_amplitude_rpm
    assert p1 == pytest.approx(p0, rel=0.02)
    assert p0 == pytest.approx(PEAK, rel=0.02)  # and the default is still right (issue 5)
    vkf = noisy.settings["vkf"]
    assert vkf["joint_orders"] == [2.5, 3.5]
    # the band at the peak stays within three half-order spacings at 850 rpm (3 x 7.1 Hz)
    assert vkf["bandwidth_hz_at_peak"]["gearbox_input"]["3"] <= 3 * 0.5 * 850 / 60 * 1.05
    d = json.loads(json.dumps(noisy.to_json_dict(), allow_nan=False))
    o3 = d["channels"]["gearbox_input"]["orders"]["3"]
    assert o3["joint_orders"] == [2.5, 3.5] and o3["bandwidth_hz"] > 0


def test_without_joint_tracking_the_cap_still_keeps_the_leak_small():
    # joint_neighbours=False: the band is capped at the half-order spacing alone (1 x d);
    # a 3-orders-away neighbour at 40 % is then attenuated ~8 times (H of the s = 2 filter at 2 fc)
    clean = track_run(_run(1.0, False), orders=(3,), method="vkf", joint_neighbours=False)
    noisy = track_run(_run(1.0, True), orders=(3,), method="vkf", joint_neighbours=False)
    p0 = clean.order("gearbox_input", 3).resonance.peak_amplitude_rpm
    p1 = noisy.order("gearbox_input", 3).resonance.peak_amplitude_rpm
    assert p1 == pytest.approx(p0, rel=0.03)
    assert noisy.settings["vkf"]["joint_orders"] == []


def test_half_orders_are_mapped_onto_the_reference_shaft():
    # Reference = gearbox output turning 3 x slower than the engine (flywheel): engine half
    # orders are then 1.5 orders of the reference apart, and the neighbours of reference order 9
    # (engine order 3) are reference orders 7.5 and 10.5.
    comps = [sy.OrderComponent(3.0, PEAK, 850.0, 120.0)]
    channels = {
        "flywheel": sy.SyntheticChannel([], 0.1, ratio=1.0),
        "gearbox_output": sy.SyntheticChannel(comps, 0.1, ratio=1.0 / 3.0),
    }
    run = sy.swept_run(channels, 650.0, 2000.0, 10.0, 4096.0, seed=2)
    result = track_run(run, orders=(9,), method="vkf", reference="gearbox_output", maps=False)
    vkf = result.settings["vkf"]
    assert vkf["engine_ratio"] == pytest.approx(3.0, rel=1e-3)
    assert vkf["engine_half_order"] == pytest.approx(1.5, rel=1e-3)
    assert np.allclose(vkf["joint_orders"], [7.5, 10.5], atol=0.01)


def test_the_order_map_says_when_two_orders_share_its_cut():
    """2-revolution blocks resolve 0.5 order per line and cut ±1 order: orders 3 and 3.5 land in
    one another's band, and the 3.5th order's cut shows the 3rd's peak (its own component is 40 %
    of it); the map says so and points to VKF or longer blocks. Longer blocks separate them,
    silently."""
    run = _run(3.0, True)
    short = track_run(run, orders=(3, 3.5), method="map", frame_revolutions=2)
    a = short.order("gearbox_input", 3).amplitude_rpm
    b = short.order("gearbox_input", 3.5).amplitude_rpm
    assert np.max(b) > 0.8 * np.max(a)  # the 3rd order's peak in the 3.5th's cut
    (warning,) = [w for w in short.warnings if "not separated" in w]
    assert "orders 3 and 3.5" in warning and "--revolutions 5" in warning
    long = track_run(run, orders=(3, 3.5), method="map", frame_revolutions=8)
    assert not [w for w in long.warnings if "not separated" in w]
    c = long.order("gearbox_input", 3).amplitude_rpm
    d = long.order("gearbox_input", 3.5).amplitude_rpm
    assert np.max(d) < 0.6 * np.max(c)  # separated: the 3.5th order's own 40 %
    far = track_run(run, orders=(1.5, 3), method="map", frame_revolutions=2)
    assert not [w for w in far.warnings if "not separated" in w]
