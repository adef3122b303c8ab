"""Narrow resonances crossed fast keep their peak under the default Vold-Kalman band (issue 12).

Truth: analytic run-ups (synthetic.py) whose 3rd order follows a single-degree-of-freedom
resonance ``P / sqrt(1 + (2 (n - n_c) / w)^2)`` of known peak ``P`` (71.9 rpm, the study's peak),
critical speed and -3 dB width ``w``, swept at 1-3 times the study's rate (650 -> 2000 rpm in
10 s = 135 rpm/s); the analytic envelope's maximum is ``P``. Half orders 2.5 and 3.5 at 40 % of
``P`` must change the default peak by at most 2 % (issue 12's acceptance) while the peak itself
stays within 3 % of ``P`` (before this change: -9 % at 60 rpm wide and 3x, -18 % at 40 rpm).

Why it can fail: ``P`` crossed in ``tau = w / (2 x sweep)`` has a one-sided envelope spectrum
``exp(-2 pi tau f)``; a band capped at half the order frequency keeps only about 95 % of it at
40 rpm and 3x, and jointly tracked neighbours that may bend take a further 10 % of it.
"""

from __future__ import annotations

import numpy as np
import pytest
from torsion.ingest.tracking import synthetic as sy
from torsion.ingest.tracking import track_run

PEAK = 71.9
STUDY_SWEEP_S = 10.0  # 650 -> 2000 rpm in 10 s: the study's 10th-gear WOT run-up


def _run(width: float, sweep: float, half_orders: bool, critical: float = 750.0, **kw):
    comps = [sy.OrderComponent(3.0, PEAK, critical, width, 30.0)]
    if half_orders:
        comps += [
            sy.OrderComponent(2.5, 0.4 * PEAK, phase_deg=10.0),
            sy.OrderComponent(3.5, 0.4 * PEAK, phase_deg=70.0),
        ]
    channels = {"gearbox_input": sy.SyntheticChannel(comps, 0.2)}
    start, end = (2000.0, 650.0) if kw.pop("down", False) else (650.0, 2000.0)
    return sy.swept_run(channels, start, end, STUDY_SWEEP_S / sweep, kw.pop("rate", 2048.0), **kw)


def _peak(run) -> tuple[float, dict]:
    result = track_run(run, orders=(3,), method="vkf", maps=False, channels=("gearbox_input",))
    res = result.order("gearbox_input", 3).resonance
    assert res.is_resonance
    return res.peak_amplitude_rpm, result.settings["vkf"]


@pytest.mark.parametrize("sweep", [1.0, 2.0, 3.0])
@pytest.mark.parametrize("width", [40.0, 60.0, 90.0, 120.0])
def test_narrow_fast_resonance_keeps_its_peak_and_half_orders_stay_out(width, sweep):
    clean, _ = _peak(_run(width, sweep, False, seed=1))
    noisy, vkf = _peak(_run(width, sweep, True, seed=1))
    assert clean == pytest.approx(PEAK, rel=0.03)  # the analytic envelope's maximum
    assert noisy == pytest.approx(PEAK, rel=0.03)
    assert noisy == pytest.approx(clean, rel=0.02)  # issue 12: half orders at 40 % leak <= 2 %
    assert vkf["joint_orders"] == [2.5, 3.5]


@pytest.mark.parametrize(
    ("critical", "rate", "down", "phase"),
    [(850.0, 4096.0, False, 120.0), (1200.0, 2048.0, False, -60.0), (750.0, 5120.0, True, 200.0)],
)
def test_other_speeds_rates_and_run_downs(critical, rate, down, phase):
    # the same truth on a resonance elsewhere in the run, other sample rates and a run-down
    for width in (40.0, 60.0):
        comps = [
            sy.OrderComponent(3.0, PEAK, critical, width, phase),
            sy.OrderComponent(2.5, 0.4 * PEAK, phase_deg=phase + 40.0),
            sy.OrderComponent(3.5, 0.4 * PEAK, phase_deg=phase + 100.0),
        ]
        start, end = (2000.0, 650.0) if down else (650.0, 2000.0)
        run = sy.swept_run(
            {"gearbox_input": sy.SyntheticChannel(comps, 0.2)}, start, end, 10.0 / 3.0, rate, seed=4
        )
        peak, _ = _peak(run)
        assert peak == pytest.approx(PEAK, rel=0.03)


def test_the_band_is_wide_only_at_the_peak():
    # 40 rpm wide at 3x: tau = 40 / (2 x 405) = 49 ms needs B ~ 8 / (pi tau) = 52 Hz, capped at
    # one order frequency (37.5 Hz at 750 rpm); far from the peak the band is the along-run one
    # (at most half the order frequency).
    run = _run(40.0, 3.0, True, seed=1)
    result = track_run(run, orders=(3,), method="vkf", maps=False, channels=("gearbox_input",))
    at_peak = result.settings["vkf"]["bandwidth_hz_at_peak"]["gearbox_input"]["3"]
    assert 0.5 * 37.5 < at_peak <= 37.5 * 1.01
    env = result.order("gearbox_input", 3).envelope_rpm
    assert env is not None
    # constant half orders are not taken into the 3rd far from its peak either: there the
    # analytic resonance curve (about 1.2 rpm near 1900 rpm) is what remains
    tail = slice(-len(env) // 10, -len(env) // 50)
    rpm = run.speeds_rpm[run.reference][tail]
    truth = sy.OrderComponent(3.0, PEAK, 750.0, 40.0).amplitude_rpm(rpm)
    assert np.median(env[tail]) == pytest.approx(np.median(truth), abs=0.2)
