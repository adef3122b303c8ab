"""Issue 24's acceptance case on the nonlinear model: a 60-2 flywheel and a 36-1 gearbox-input
wheel on a full-load WOT run-up, their pickups simulated (``model.sensors.SensorPickup``) and
turned into speeds by ingest. Truths: the simulated shaft angle (revolutions) and the same
simulation's speed output (the 3rd-order resonance). ``benchmarks/wheels.py`` prints the same
figures for 8th, 10th and 12th gear and several wheel realisations."""

from __future__ import annotations

import functools
import math

import numpy as np
import pytest
from torsion.ingest.speed import pulses_to_speed
from torsion.ingest.tracking import track_run
from torsion.ingest.types import Run
from torsion.model.nonlinear import Scenario, Simulator
from torsion.model.params import ParameterSet
from torsion.model.sensors import SensorPickup
from torsion.sample_data.generate import NOISE_RMS_V, TOOTH_SPACING_RMS_DEG

from torsion.sensors import Sensor

RATE_HZ = 2048.0
WHEELS = {"flywheel": (60, 2), "gearbox_input": (36, 1)}


@functools.lru_cache(maxsize=1)
def _run_up(gear: int):
    params = ParameterSet.preset().with_load("full")
    sim = Simulator(params, gear)
    record = {p: sim.net.inertias[sim.net.places[p]].name for p in WHEELS}
    scenario = Scenario(
        kind="run_up", throttle=1.0, start_rpm=650.0, end_rpm=2000.0, end_time_s=14.0, delay_s=1.0
    )
    return sim.run(scenario, rate_hz=RATE_HZ, record_angles=list(record.values())), record


def _speeds(result, record, noise: float, pitch: float, seed: int = 3):
    out = {}
    for number, (place, (teeth, missing)) in enumerate(WHEELS.items()):
        sensor = Sensor(
            channel=place,
            location=place,
            teeth=teeth,
            missing=missing,
            pitch_error_deg=pitch * TOOTH_SPACING_RMS_DEG,
            noise_v=noise * NOISE_RMS_V,
            seed=seed + number,
        )
        volts = SensorPickup(sensor).signal(result.angles_rad[record[place]], result.angle_rate_hz)
        # the options the ingest pipeline gives: the flywheel turns at engine speed, the
        # gearbox input's ratio to it is measured
        options = {"shaft_ratio": 1.0} if place == "flywheel" else {}
        if place != "flywheel":
            options["engine_speed"] = (out["flywheel"].time_s, out["flywheel"].speed_rpm)
        out[place] = pulses_to_speed(
            volts.astype(np.float32),
            result.angle_rate_hz,
            teeth,
            out_rate_hz=RATE_HZ,
            missing=missing,
            **options,
        )
    return out


@pytest.mark.parametrize("gear", [8, 12])
def test_gaps_are_found_with_five_times_the_sample_datas_errors(gear):
    result, record = _run_up(gear)
    for place, speed in _speeds(result, record, noise=5.0, pitch=5.0).items():
        angle = result.angles_rad[record[place]]
        revolutions = (angle[-1] - angle[0]) / (2 * math.pi)
        d = speed.diagnostics
        assert d.gaps_expected == pytest.approx(revolutions, abs=1.0)
        assert d.gaps_found / d.gaps_expected >= 0.999
        assert not speed.dropouts_s.size  # no gap taken for a dropout


def _third_order(speeds: dict, result) -> dict:
    """The 3rd-order resonance (Vold-Kalman) of each place: ``{place: (pulses, simulation)}``."""
    lo = max(s.time_s[0] for s in speeds.values())
    hi = min(s.time_s[-1] for s in speeds.values())
    grid = np.arange(math.ceil(lo * RATE_HZ), math.floor(hi * RATE_HZ) + 1) / RATE_HZ
    measured = {p: np.interp(grid, s.time_s, s.speed_rpm) for p, s in speeds.items()}
    truth = {p: np.interp(grid, result.time_s, result.place(p)) for p in speeds}
    found = {}
    for label, data in (("pulses", measured), ("simulation", truth)):
        run = Run(label, grid[0], RATE_HZ, data, reference="flywheel")
        tracked = track_run(run, orders=(3,), method="vkf", maps=False)
        found[label] = {p: tracked.channels[p].orders[3.0].resonance for p in data}
    return {p: (found["pulses"][p], found["simulation"][p]) for p in speeds}


def test_third_order_resonance_from_the_wheels_matches_the_simulation():
    """5x the sample data's noise and its pitch error (a pitch error at the engine orders'
    harmonics cannot be told from vibration locked to the angle by any run: it stays, see
    benchmarks/wheels.py)."""
    result, record = _run_up(10)
    for got, want in _third_order(_speeds(result, record, noise=5.0, pitch=1.0), result).values():
        assert got.peak_amplitude_rpm == pytest.approx(want.peak_amplitude_rpm, rel=0.02)
        assert got.frequency_hz == pytest.approx(want.frequency_hz, rel=0.005)


def test_a_missing_tooth_keeps_the_vibration_inside_its_gap():
    """Ideal wheels (no noise, no pitch error): what is left is the chain's own error, and the
    gap's inserted edge is most of it. A cubic in angle over the gap's eight neighbouring edges
    (80 deg of a 36-1 wheel, two thirds of a 3rd-order cycle) flattened the vibration there and
    cost the gearbox input 0.8 % of its peak; the quintic keeps it within 0.4 %."""
    result, record = _run_up(10)
    for place, (got, want) in _third_order(_speeds(result, record, 0.0, 0.0), result).items():
        assert got.peak_amplitude_rpm == pytest.approx(want.peak_amplitude_rpm, rel=0.004), place
        assert got.frequency_hz == pytest.approx(want.frequency_hz, rel=0.001), place
