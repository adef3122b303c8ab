"""The shuffle estimator (ingest/shuffle.py): matrix-pencil fit of a damped oscillation.

Truths: an analytic damped sinusoid (its frequency and damping are known exactly) and the
linear model's shuffle mode (model/modal.py, undamped natural frequency) for a simulated
tip-in of the nonlinear model.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from torsion.ingest.shuffle import fit_damped_oscillation, shuffle_estimate


def _damped(t, f_n, zeta, amp=5.0, offset=20.0):
    w_n = 2 * math.pi * f_n
    w_d = w_n * math.sqrt(1 - zeta**2)
    return offset + amp * np.exp(-zeta * w_n * t) * np.cos(w_d * t + 0.3)


def test_analytic_damped_oscillation_with_noise():
    rng = np.random.default_rng(11)
    t = np.arange(0, 2.0, 1 / 64)
    f_n, zeta = 3.3, 0.12
    x = _damped(t, f_n, zeta) + rng.normal(0, 0.1, len(t))  # SNR ≈ 35 at the start
    fit = fit_damped_oscillation(t, x)
    # issue 11 acceptance: frequency within 1 %, damping within 10 %
    assert fit["frequency_hz"] == pytest.approx(f_n, rel=0.01)
    assert fit["damping_ratio"] == pytest.approx(zeta, rel=0.10)
    assert fit["r2"] > 0.95


def test_speed_difference_tip_in_and_rejection():
    rate = 2048.0
    t = np.arange(0, 3.0, 1 / rate)
    rng = np.random.default_rng(5)
    ripple = 3.0 * np.sin(2 * math.pi * 45.0 * t)  # firing order: removed by the low-pass
    osc = np.where(t > 0.5, _damped(t - 0.5, 3.0, 0.1, 4.0, 0.0), 0.0)
    wheel = 300.0 + 10 * t
    engine = 3.0 * wheel + osc + ripple + rng.normal(0, 0.2, len(t))
    warnings: list[str] = []
    est = shuffle_estimate(
        t, {"flywheel": engine, "gearbox_output": wheel}, 0.5, 3.0, warnings=warnings
    )
    assert est is not None, warnings
    assert est.frequency_hz == pytest.approx(3.0, rel=0.01)
    assert est.damping_ratio == pytest.approx(0.1, rel=0.10)
    assert est.ratio == pytest.approx(3.0, rel=1e-3)
    # pure noise: no estimate, a warning, never a number
    noise = 3.0 * wheel + rng.normal(0, 2.0, len(t))
    warnings = []
    assert (
        shuffle_estimate(t, {"flywheel": noise, "gearbox_output": wheel}, 0.5, warnings=warnings)
        is None
    )
    assert warnings and "shuffle" in warnings[0]


def test_simulated_tip_in_in_10th_gear_matches_the_linear_shuffle_mode():
    from torsion.model.linear import RPM
    from torsion.model.nonlinear import Scenario, Simulator
    from torsion.model.params import ParameterSet
    from torsion.model.powertrain import Powertrain

    params = ParameterSet.preset().with_load("full")
    train = Powertrain(params)
    modes = train.modes(10, train.operating_point(900 * RPM, 0.5))
    f_model = modes.frequency_of("shuffle")
    result = Simulator(params, 10).run(
        Scenario(
            kind="tip_in_out",
            throttle=1.0,
            start_rpm=900.0,
            end_time_s=3.2,
            tip_in_s=0.5,
            tip_out_s=3.0,
            ramp_s=0.1,
        ),
        rate_hz=None,  # every step: the kernel's own output decimation does not anti-alias
    )
    warnings: list[str] = []
    est = shuffle_estimate(result.time_s, result.place_speeds(), 0.6, 3.0, warnings=warnings)
    assert est is not None, warnings
    # issue 11 acceptance: within 2 % of the linear model's shuffle mode
    assert est.frequency_hz == pytest.approx(f_model, rel=0.02)


def test_a_slow_shuffle_is_fitted_over_enough_cycles():
    # 2.2 Hz, ζ 0.08: the default 1.2 s window holds 2.6 cycles (below the 3-cycle rule); the
    # estimator fits again over five cycles of its first estimate, as far as the pedal is held.
    # Truth: the analytic oscillation's frequency and damping.
    rate = 2048.0
    t = np.arange(0, 4.0, 1 / rate)
    rng = np.random.default_rng(8)
    osc = np.where(t > 0.5, _damped(t - 0.5, 2.2, 0.08, 4.0, 0.0), 0.0)
    wheel = 300.0 + 10 * t
    speeds = {"flywheel": 3.0 * wheel + osc + rng.normal(0, 0.2, len(t)), "gearbox_output": wheel}
    warnings: list[str] = []
    est = shuffle_estimate(t, speeds, 0.5, 4.0, warnings=warnings)
    assert est is not None, warnings
    assert est.frequency_hz == pytest.approx(2.2, rel=0.01)
    assert est.damping_ratio == pytest.approx(0.08, rel=0.10)
    assert est.cycles >= 3.0
    # released after 1.6 s: no room for a longer window, the rule stands
    warnings = []
    assert shuffle_estimate(t, speeds, 0.5, 1.6, warnings=warnings) is None
    assert "cycles" in warnings[0]
