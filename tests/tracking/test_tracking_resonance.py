"""Resonances, not maxima: the one rule of find_resonance, and estimators smooth in the signal."""

from __future__ import annotations

import numpy as np
import pytest
from torsion.ingest.tracking import find_resonance, track_run
from torsion.ingest.tracking import synthetic as sy


def _lorentzian(rpm, peak, critical, width):
    # single-degree-of-freedom magnitude swept slowly (synthetic.OrderComponent's closed form)
    return peak / np.sqrt(1.0 + (2.0 * (rpm - critical) / width) ** 2)


@pytest.mark.parametrize("critical", [850.0, 851.3, 852.6, 853.9])
def test_fit_recovers_a_resonance_between_rpm_increments(critical):
    # Truth: the closed-form curve itself, sampled on the 5 rpm lattice of the study.
    rpm = np.arange(650.0, 1300.0, 5.0)
    amp = _lorentzian(rpm, 71.9, critical, 120.0)
    r = find_resonance(rpm, amp, 3.0)
    assert r.is_resonance
    assert r.critical_rpm == pytest.approx(critical, abs=0.01)
    assert r.frequency_hz == pytest.approx(3.0 * critical / 60.0, abs=1e-3)
    assert r.peak_amplitude_rpm == pytest.approx(71.9, rel=1e-4)
    assert r.width_3db_rpm == pytest.approx(120.0, rel=1e-3)
    assert r.damping_ratio == pytest.approx(120.0 / (2 * critical), rel=1e-3)


def test_estimates_move_smoothly_with_the_signal():
    # The old 3-point parabola moved in lattice-sized steps; the fit follows a 0.1 rpm shift
    # of the truth by 0.1 rpm (within 2 %), also with a 10 % linear excitation slope.
    rpm = np.arange(650.0, 1300.0, 5.0)
    found = []
    for c in np.arange(850.0, 852.0, 0.1):
        amp = _lorentzian(rpm, 70.0, c, 150.0) * (1.0 + 0.1 * (rpm - 850.0) / 150.0)
        found.append(find_resonance(rpm, amp, 3.0).critical_rpm)
    steps = np.diff(found)
    assert np.all(steps > 0)
    assert np.allclose(steps, 0.1, rtol=0.02)


def test_a_maximum_at_an_end_or_a_plateau_is_not_a_resonance():
    rpm = np.arange(650.0, 2000.0, 5.0)
    rising = 10.0 + 0.02 * (rpm - 650.0)  # grows with the gas torque, no fall inside the run
    r = find_resonance(rpm, rising, 3.0)
    assert not r.is_resonance
    assert np.isnan(r.critical_rpm) and np.isnan(r.frequency_hz)
    assert r.max_amplitude_rpm == pytest.approx(rising[-1]) and r.max_at_rpm == rpm[-1]
    # A bump of 2 dB (less than 3 dB) on a constant level: a maximum, not a resonance.
    bump = 25.0 * (1.0 + 0.26 * np.exp(-(((rpm - 1200.0) / 60.0) ** 2)))
    assert not find_resonance(rpm, bump, 3.0).is_resonance
    # 4 dB rise and fall: a resonance.
    bump = 25.0 * (1.0 + 0.6 * np.exp(-(((rpm - 1200.0) / 60.0) ** 2)))
    assert find_resonance(rpm, bump, 3.0).is_resonance


def test_samples_within_the_settling_time_are_never_a_peak():
    # A start-up transient (a bump to twice the level 0.1 s after the start) on a constant
    # order: within settle_s of the start it is ignored, so the cut is constant (no resonance).
    t = np.linspace(0.0, 10.0, 5001)
    rpm = 650.0 + 135.0 * t
    amp = 25.0 * (1.0 + np.exp(-(((t - 0.1) / 0.03) ** 2)))
    assert find_resonance(rpm, amp, 3.5).is_resonance  # taken for a peak without the rule
    r = find_resonance(rpm, amp, 3.5, time_s=t, settle_s=0.25)
    assert not r.is_resonance
    assert r.max_amplitude_rpm == pytest.approx(25.0, rel=1e-3)


def test_constant_order_tracked_jointly_is_constant_and_no_resonance():
    # Issue 12: a constant 25 rpm order 3.5 beside the 3rd-order resonance, tracked jointly.
    # Truth: the synthetic amplitude (constant 25 rpm peak).
    components = [
        sy.OrderComponent(3.0, 71.9, 850.0, 120.0, 30.0),
        sy.OrderComponent(3.5, 25.0),
    ]
    for sweep in (1.0, 3.0):
        run = sy.swept_run(
            {"gearbox_input": sy.SyntheticChannel(components, 0.2)},
            650.0,
            2000.0,
            10.0 / sweep,
            2048.0,
            seed=1,
        )
        result = track_run(run, orders=(3, 3.5), method="vkf", channels=["gearbox_input"])
        track = result.order("gearbox_input", 3.5)
        assert not track.resonance.is_resonance
        assert np.isnan(track.resonance.critical_rpm)
        assert np.allclose(track.amplitude_rpm, 25.0, rtol=0.05)
        assert track.to_json_dict()["resonance"] is False
        assert result.order("gearbox_input", 3).resonance.is_resonance


def test_tracked_frequency_is_monotone_in_the_damper_stiffness():
    """Issue 11 pt 2: ±5 % damper main stiffness in 1 % steps, 10th gear full-load WOT run-ups.

    Truth: the clutch-mode frequency grows monotonically with the damper stiffness (a stiffer
    spring raises every mode it takes part in, Rayleigh's principle), and over ±5 % the change
    is close to linear: every step of the tracked frequency stays within 20 % of the mean step.
    """
    from torsion.model.nonlinear import Scenario, Simulator
    from torsion.model.params import load_parameters

    params = load_parameters(load="full")
    k0 = params.parameter("damper.main_stiffness")
    scenario = Scenario(kind="run_up", throttle=1.0, start_rpm=650.0, end_rpm=1250.0)
    found: dict[str, list[float]] = {"vkf": [], "map": []}
    for factor in np.linspace(0.95, 1.05, 11):
        value = f"{float(k0.value) * float(factor)!r} {k0.si_unit}"
        p = params.with_values({"damper.main_stiffness": value}, "stiffness sweep")
        sim = Simulator(p, 10).run(scenario, rate_hz=2048.0)
        speeds = sim.place_speeds()
        speeds = {k: speeds[k] for k in ("flywheel", "gearbox_input")}
        from torsion.ingest.tracking import track_speeds

        for method in found:
            tracked = track_speeds(
                sim.time_s, speeds, orders=(3,), method=method, maps=method == "map"
            )
            r = tracked.order("gearbox_input", 3).resonance
            assert r.is_resonance
            found[method].append(r.frequency_hz)
    for method, freqs in found.items():
        steps = np.diff(freqs)
        assert np.all(steps > 0), (method, freqs)
        assert np.max(np.abs(steps / steps.mean() - 1.0)) < 0.2, (method, steps)
