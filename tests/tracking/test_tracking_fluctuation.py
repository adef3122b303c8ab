"""Trend removal, clutch relative speed and the reference angle on closed-form signals."""

from __future__ import annotations

import numpy as np
import pytest
from torsion.ingest.tracking.fluctuation import (
    clutch_relative_speed,
    reference_angle_rev,
    rms,
    speed_fluctuation,
    speed_trend,
)

RATE = 2048.0


def test_trend_of_a_ramp_with_fluctuation_is_the_ramp_to_the_ends():
    t = np.arange(int(6 * RATE)) / RATE
    ramp = 650.0 + 135.0 * t
    wiggle = 8.0 * np.cos(2 * np.pi * 33.0 * t) + 3.0 * np.cos(2 * np.pi * 3.3 * t + 1.0)
    trend = speed_trend(ramp + wiggle, RATE)
    # 2 Hz low-pass: the 33 Hz part is gone, the 3.3 Hz shuffle passes to the fluctuation
    # (Butterworth 4, zero phase: |H|² = 1/(1 + (3.3/2)^8) = 1.8 % left in the trend).
    core = slice(int(1.5 * RATE), int(4.5 * RATE))
    assert np.max(np.abs(trend[core] - ramp[core])) < 0.15
    # The ends: no start-up transient from the fluctuation's value at the first sample.
    assert np.max(np.abs(trend - ramp)) < 1.0
    fluct = speed_fluctuation(ramp + wiggle, RATE)
    assert rms(fluct[core]) == pytest.approx(rms(wiggle[core]), rel=0.01)


def test_clutch_relative_speed_rms_matches_phasor_difference():
    t = np.arange(int(4 * RATE)) / RATE
    base = 900.0 + 50.0 * t
    fly = base + 6.0 * np.cos(2 * np.pi * 45.0 * t)
    gbi = base + 40.0 * np.cos(2 * np.pi * 45.0 * t + 2.0)
    rel = clutch_relative_speed(fly, gbi)
    expected = abs(6.0 - 40.0 * np.exp(2.0j)) / np.sqrt(2)
    assert rms(rel) == pytest.approx(expected, rel=1e-3)


def test_reference_angle_of_constant_speed():
    angle = reference_angle_rev(np.full(2049, 1200.0), RATE)
    assert angle[-1] == pytest.approx(20.0)  # 1 s at 20 rev/s
