"""Issue 24's wheel case on the nonlinear model, for ``tests/ingest/test_wheels_simulated.py``
and ``benchmarks/wheels.py``: a 60-2 flywheel and a 36-1 gearbox-input wheel on a full-load WOT
run-up, their pickups simulated (``model.sensors.SensorPickup``) and turned into speeds by
ingest with the options its pipeline gives. Truths: the simulated shaft angle (revolutions) and
the same simulation's speed output (the 3rd-order resonance)."""

from __future__ import annotations

import functools
import math

import numpy as np
from torsion.ingest.speed import pulses_to_speed
from torsion.ingest.tracking import track_run
from torsion.ingest.types import Run
from torsion.model.nonlinear import Scenario, Simulator
from torsion.model.params import ParameterSet
from torsion.model.sensors import SensorPickup
from torsion.sample_data.generate import NOISE_RMS_V, TOOTH_SPACING_RMS_DEG

from torsion.sensors import Sensor

RATE_HZ = 2048.0  # speed output rate of the simulation and of the pulse speeds
WHEELS = {"flywheel": (60, 2), "gearbox_input": (36, 1)}


@functools.lru_cache(maxsize=1)
def run_up(gear: int):
    """Full-load WOT run-up 650 -> 2000 rpm (or 14 s) with the wheels' shaft angles:
    ``(result, {place: inertia})``."""
    params = ParameterSet.preset().with_load("full")
    sim = Simulator(params, gear)
    record = {p: sim.net.inertias[sim.net.places[p]].name for p in WHEELS}
    scenario = Scenario(
        kind="run_up", throttle=1.0, start_rpm=650.0, end_rpm=2000.0, end_time_s=14.0, delay_s=1.0
    )
    return sim.run(scenario, rate_hz=RATE_HZ, record_angles=list(record.values())), record


def wheel_sensors(noise: float, pitch: float, seed: int = 3) -> dict[str, Sensor]:
    """The two wheels with ``noise`` x the sample data's noise and ``pitch`` x its
    tooth-spacing error."""
    return {
        place: Sensor(
            channel=place,
            location=place,
            teeth=teeth,
            missing=missing,
            pitch_error_deg=pitch * TOOTH_SPACING_RMS_DEG,
            noise_v=noise * NOISE_RMS_V,
            seed=seed + number,
        )
        for number, (place, (teeth, missing)) in enumerate(WHEELS.items())
    }


def wheel_speeds(result, record: dict, sensors: dict[str, Sensor], measured: bool = False) -> dict:
    """Each wheel's speed from its simulated pickup, with the pipeline's options (the flywheel
    turns at engine speed; the gearbox input's ratio to it is measured); ``measured``: with
    each wheel's true tooth spacing given (``[[sensors]] tooth_spacing``, as a dividing head
    measures it), instead of the run's estimate."""
    out = {}
    for place, sensor in sensors.items():
        pickup = SensorPickup(sensor)
        volts = pickup.signal(result.angles_rad[record[place]], result.angle_rate_hz)
        options = {"shaft_ratio": 1.0} if place == "flywheel" else {}
        if place != "flywheel":
            options["engine_speed"] = (out["flywheel"].time_s, out["flywheel"].speed_rpm)
        if measured:
            options["tooth_spacing"] = pickup.tooth_spacing()
        out[place] = pulses_to_speed(
            volts.astype(np.float32),
            result.angle_rate_hz,
            sensor.teeth,
            out_rate_hz=RATE_HZ,
            missing=sensor.missing,
            **options,
        )
        out[place].diagnostics.channel = place
    return out


def third_order(speeds: dict, result) -> dict:
    """The 3rd-order resonance (Vold-Kalman) of each place: ``{place: (pulses, simulation)}``,
    both tracked on the grid the speeds share."""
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
