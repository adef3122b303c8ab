"""Issue 24's acceptance case on the nonlinear model: a 60-2 flywheel and a 36-1 gearbox-input
wheel on a full-load WOT run-up, their pickups simulated (``model.sensors.SensorPickup``) and
turned into speeds by ingest. Truths: the simulated shaft angle (revolutions) and the same
simulation's speed output (the 3rd-order resonance). ``benchmarks/wheels.py`` prints the same
figures for 8th, 10th and 12th gear and several wheel realisations."""

from __future__ import annotations

import math

import pytest

from tests.ingest.wheel_runs import run_up, third_order, wheel_sensors, wheel_speeds


def _speeds(result, record, noise: float, pitch: float, seed: int = 3, measured: bool = False):
    return wheel_speeds(result, record, wheel_sensors(noise, pitch, seed), measured)


@pytest.mark.parametrize("gear", [8, 12])
def test_gaps_are_found_with_five_times_the_sample_datas_errors(gear):
    result, record = run_up(gear)
    for place, speed in _speeds(result, record, noise=5.0, pitch=5.0).items():
        angle = result.angles_rad[record[place]]
        revolutions = (angle[-1] - angle[0]) / (2 * math.pi)
        d = speed.diagnostics
        assert d.gaps_expected == pytest.approx(revolutions, abs=1.0)
        assert d.gaps_found / d.gaps_expected >= 0.999
        assert not speed.dropouts_s.size  # no gap taken for a dropout


def test_third_order_resonance_from_the_wheels_matches_the_simulation():
    """5x the sample data's noise and its pitch error (a pitch error at the engine orders'
    harmonics cannot be told from vibration locked to the angle by any run: it stays, see
    benchmarks/wheels.py)."""
    result, record = run_up(10)
    for got, want in third_order(_speeds(result, record, noise=5.0, pitch=1.0), result).values():
        assert got.peak_amplitude_rpm == pytest.approx(want.peak_amplitude_rpm, rel=0.02)
        assert got.frequency_hz == pytest.approx(want.frequency_hz, rel=0.005)


def test_five_times_the_pitch_error_with_the_wheels_measured_spacing():
    """Issue 24's 5x case in 8th gear, the flywheel's seed whose run estimate misses both
    targets (its pitch error at the 3rd harmonic stays: -2.4 % peak, -0.6 % frequency): with the
    wheels' measured tooth spacing both wheels meet them."""
    result, record = run_up(8)
    own = third_order(_speeds(result, record, 5.0, 5.0, seed=4), result)
    got, want = own["flywheel"]
    assert abs(got.peak_amplitude_rpm / want.peak_amplitude_rpm - 1) > 0.02  # the limit shown
    given = third_order(_speeds(result, record, 5.0, 5.0, seed=4, measured=True), result)
    for got, want in given.values():
        assert got.peak_amplitude_rpm == pytest.approx(want.peak_amplitude_rpm, rel=0.02)
        assert got.frequency_hz == pytest.approx(want.frequency_hz, rel=0.005)


def test_a_missing_tooth_keeps_the_vibration_inside_its_gap():
    """Ideal wheels (no noise, no pitch error): what is left is the chain's own error, and the
    gap's inserted edge is most of it. A cubic in angle over the gap's eight neighbouring edges
    (80 deg of a 36-1 wheel, two thirds of a 3rd-order cycle) flattened the vibration there and
    cost the gearbox input 0.8 % of its peak; the quintic keeps it within 0.4 %."""
    result, record = run_up(10)
    for place, (got, want) in third_order(_speeds(result, record, 0.0, 0.0), result).items():
        assert got.peak_amplitude_rpm == pytest.approx(want.peak_amplitude_rpm, rel=0.004), place
        assert got.frequency_hz == pytest.approx(want.frequency_hz, rel=0.001), place
