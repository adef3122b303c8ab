"""Generate the sample campaign: a virtual test of the 6x4 truck, made by the nonlinear model.

    python -m torsion.sample_data.generate [--out sample_data] [--seed 2026]

THE DATA ARE SIMULATED. A hidden "true" parameter set (``truth.toml``, the preset with several
values moved, so that calibration has something to find) drives the 16-DOF nonlinear model through
the acceleration runs of the study's test; the runs pass through the sensors' physics:

- magnetic-pickup signals (51.2 kHz, 5 places) with tooth-spacing error of the pickup wheels,
  noise and one dropped pulse, for the showcase run (10th gear, full load, WOT);
- edge timestamps of a counter-type encoder card (same wheels, timing jitter) for the others;
- the truck's J1939 CAN bus at the real rates and resolutions: EEC1 (SPN 190, 513, 10 ms),
  EEC2 (SPN 91, 50 ms), ETC1 (SPN 560, 574, 100 ms), ETC2 (SPN 523, 524, 526, 100 ms), CCVS1
  (SPN 84, 100 ms), CVW (SPN 1760, 1 s), encoded with cantools and the workbench's J1939 DBC.

Cases: 10th gear in the study's four conditions (full load WOT and POT, unloaded WOT and POT; its
Figure 16), full-load WOT run-ups in gears 6-16 (its Table 1) and WOT tip-in tests (8th-14th gear
full, 10th and 12th empty: the shuffle, for the half-shafts and tyres). Each run is one file of the
workbench's MCAP test-log format; one run is also written as BLF (CAN) + CSV (speeds) to show
other formats. ``manifest.toml`` lists the campaign. Everything is reproduced from the seed.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from torsion.vocabulary import PLACES

HERE = Path(__file__).resolve().parent
# The hidden truth: what the "test truck" really has (the preset's values are the starting guess).
TRUTH = {
    # +8 %; a softer damper would reach its spacer-pin stop at full-load resonance (twist
    # 3.5 deg + 2080 Nm / k plus about 2 deg of oscillation against the 11.3 deg end stop)
    "damper.main_stiffness": "410 Nm/deg",
    "damper.viscous_damping": "24 Nm s/rad",  # -20 %: the 3rd-order peaks rise
    # +15 %: every parameter the demo frees differs from its start, so a fit that never moves
    # one cannot pass (issue 22)
    "tyre.relaxation_length": "0.46 m",
}
# The half-shafts: all four 10 % softer (the common factor "halfshafts" = 0.9). The tip-in tests
# (below) ring the shuffle, which tells the half-shaft factor and the tyre relaxation length.
HALFSHAFT_FACTOR = 0.9
HALFSHAFT_KEYS = (
    "rear_axle.left_halfshaft_stiffness",
    "rear_axle.right_halfshaft_stiffness",
    "middle_axle.left_halfshaft_stiffness",
    "middle_axle.right_halfshaft_stiffness",
)
# Tip-in tests: creep in gear at TIP_IN_RPM, the pedal to the floor in 0.1 s at 1 s, held 2 s.
TIP_IN_RPM = 900.0
TIP_INS = ((8, "full"), (10, "full"), (12, "full"), (14, "full"), (10, "empty"), (12, "empty"))
TOOTH_SPACING_RMS_DEG = 0.01  # RMS angular position error of the teeth of every pickup wheel
EDGE_JITTER_S = 0.3e-6  # timing jitter of the counter card
NOISE_RMS_V = 0.01  # pickup noise at 1 V reference amplitude
CAN_RATES_S = {"EEC1": 0.01, "EEC2": 0.05, "ETC1": 0.1, "ETC2": 0.1, "CCVS1": 0.1, "CVW": 1.0}
SOURCE = {"EEC1": 0x00, "EEC2": 0x00, "ETC1": 0x03, "ETC2": 0x03, "CCVS1": 0x17, "CVW": 0x0B}
REFERENCE_TORQUE_NM = 2100.0  # engine reference torque for SPN 513 (% of it)


def cases(tip_ins=TIP_INS) -> list[dict]:
    out = []
    for load in ("full", "empty"):
        for throttle in ("wot", "pot"):
            out.append({"gear": 10, "load": load, "throttle": throttle})
    for gear in range(6, 17):
        if gear != 10:
            out.append({"gear": gear, "load": "full", "throttle": "wot"})
    for case in out:
        case["name"] = f"g{case['gear']:02d}_{case['load']}_{case['throttle']}"
    return out + tip_in_cases(tip_ins)


def tip_in_cases(tip_ins=TIP_INS) -> list[dict]:
    return [
        {
            "gear": gear,
            "load": load,
            "throttle": "wot",
            "kind": "tip_in",
            "name": f"t{gear:02d}_{load}_tipin",
        }
        for gear, load in tip_ins
    ]


def truth_values(base=None, truth=None, halfshaft_factor=HALFSHAFT_FACTOR) -> dict:
    """The hidden values as ``{key: "value unit"}`` (the half-shafts as SI values)."""
    from torsion.model.params import ParameterSet

    base = base or ParameterSet.preset()
    values = dict(TRUTH if truth is None else truth)
    if halfshaft_factor != 1.0:
        for key in HALFSHAFT_KEYS:
            p = base.parameter(key)
            values[key] = f"{halfshaft_factor * float(base.value(key))!r} {p.si_unit}"
    return values


def truth_parameters(truth=None, halfshaft_factor=HALFSHAFT_FACTOR):
    from torsion.model.params import ParameterSet

    base = ParameterSet.preset()
    return base.with_values(truth_values(base, truth, halfshaft_factor), "sample_data truth")


def _end_rpm(params, gear: int) -> float:
    """Run-ups go to 2000 rpm, or past the 3rd-order clutch resonance in the slow top gears."""
    from torsion.model.campbell import campbell, rpm_of_crossing
    from torsion.model.powertrain import Powertrain

    grid = np.arange(600.0, 2200.0, 20.0)
    result = campbell(Powertrain(params), gear, rpm=grid, engine_orders=(3,))
    crossing = rpm_of_crossing(result, 3.0, "clutch")
    if gear == 10:
        return 2000.0  # the study's run-up, 650 to 2000 rpm (its Figures 7-9, 13-16)
    if math.isnan(crossing):
        return 1200.0 if gear >= 15 else 2000.0
    return float(min(2000.0, max(1200.0, crossing + 500.0)))


def _edge_times(
    angle: np.ndarray,
    rate_hz: float,
    teeth: int,
    offsets: np.ndarray,
    rng: np.random.Generator,
    jitter_s: float,
) -> np.ndarray:
    """Times at which the teeth (positions 2πk/z + offset_k) pass the pickup."""
    pitch = 2 * math.pi / teeth
    turns = np.floor(angle[-1] / (2 * math.pi)) + 1
    k = np.arange(int(np.ceil(angle[0] / pitch)), int(turns * teeth))
    positions = k * pitch + offsets[k % teeth]
    positions = positions[(positions > angle[0]) & (positions < angle[-1])]
    t = np.arange(len(angle)) / rate_hz
    times = np.interp(positions, angle, t)  # the angle increases monotonically in a run-up
    return times + rng.normal(0.0, jitter_s, len(times))


def _can_frames(result, case, params, rng):
    """J1939 frames of the run, encoded with the workbench DBC (cantools)."""
    import cantools
    import pandas as pd

    dbc = cantools.database.load_file(
        HERE.parent / "ingest" / "data" / "j1939_workbench.dbc", frame_id_mask=0x03FFFF00
    )
    t = result.time_s
    engine = result.place("flywheel")
    ratio = float(params.value("gearbox.ratio", case["gear"]))
    output = result.place("gearbox_output")
    radius = float(params.value("tyre.radius"))
    final = float(params.value("driveline.final_drive_ratio"))
    vehicle = result.speeds_rpm[result.places["vehicle"]]
    vehicle_kmh = vehicle * 2 * math.pi / 60 * radius / final * 3.6
    torque_pct = 100.0 * result.engine_torque_nm / REFERENCE_TORQUE_NM
    rows = []
    for name, period in CAN_RATES_S.items():
        message = dbc.get_message_by_name(name)
        phase = rng.uniform(0.0, period)
        for time in np.arange(phase, t[-1], period):
            i = min(round(time * result.rate_hz), len(t) - 1)
            if name == "EEC1":
                values = {
                    "EngineTorqueMode": 0,
                    "DriversDemandEnginePercentTorque": float(
                        np.clip(100 * result.throttle[i], 0, 125)
                    ),
                    "ActualEnginePercentTorque": float(np.clip(torque_pct[i], -125, 125)),
                    "EngineSpeed": float(np.clip(engine[i], 0, 8031)),
                    "SourceAddressOfControllingDevice": 0,
                    "EngineStarterMode": 0,
                    "EngineDemandPercentTorque": float(np.clip(torque_pct[i], -125, 125)),
                }
            elif name == "EEC2":
                values = {
                    "AcceleratorPedal1LowIdleSwitch": 0,
                    "AcceleratorPedalKickdownSwitch": 0,
                    "RoadSpeedLimitStatus": 0,
                    "AcceleratorPedalPosition1": float(100 * result.throttle[i]),
                    "EnginePercentLoadAtCurrentSpeed": float(np.clip(torque_pct[i], 0, 125)),
                    "RemoteAcceleratorPedalPosition": 0.0,
                    "AcceleratorPedalPosition2": 0.0,
                }
            elif name == "ETC1":
                values = {
                    "TransmissionDrivelineEngaged": 1,
                    "TorqueConverterLockupEngaged": 0,
                    "TransmissionShiftInProcess": 0,
                    "TransmissionOutputShaftSpeed": float(output[i]),
                    "PercentClutchSlip": 0.0,
                    "TransmissionInputShaftSpeed": float(result.place("gearbox_input")[i]),
                }
            elif name == "ETC2":
                values = {
                    "TransmissionSelectedGear": case["gear"],
                    "TransmissionActualGearRatio": ratio,
                    "TransmissionCurrentGear": case["gear"],
                }
            elif name == "CCVS1":
                values = {
                    "TwoSpeedAxleSwitch": 0,
                    "ParkingBrakeSwitch": 0,
                    "WheelBasedVehicleSpeed": float(np.clip(vehicle_kmh[i], 0, 250)),
                    "CruiseControlActive": 0,
                    "BrakeSwitch": 0,
                    "ClutchSwitch": 0,
                    "CruiseControlSetSpeed": 0,
                }
            else:
                mass = float(params.value("vehicle.mass"))
                values = {"PoweredVehicleWeight": mass, "GrossCombinationVehicleWeight": mass}
            values = {s.name: values.get(s.name, 0) for s in message.signals}
            data = message.encode(values, padding=True, strict=False)
            frame_id = (message.frame_id & ~0xFF) | SOURCE[name]
            rows.append((float(time), frame_id, True, 8, bytes(data)))
    rows.sort(key=lambda r: r[0])
    return pd.DataFrame(rows, columns=["time_s", "arbitration_id", "is_extended", "dlc", "data"])


@dataclass(frozen=True)
class HiddenTruck:
    """Another truck's campaign (the acceptance scripts): its parameters and how it is measured.

    ``truth`` (parameter key → value, as ``--set``) and ``halfshaft_factor`` the truck;
    ``cases`` its runs (default: the sample campaign's); ``step_factor`` > 1 simulates with a step
    that many times finer than the model's default and ``cylinder_gas_scale`` gives the engine
    cylinder-to-cylinder variation (one factor per cylinder): a truck "measured" with what the
    calibration's model does not have (issue 22: no inverse crime). ``showcase`` writes the
    pickup voltages of the first run, ``other_formats`` the BLF and CSV copies.
    """

    truth: dict | None = None
    halfshaft_factor: float = HALFSHAFT_FACTOR
    cases: list[dict] | None = None
    step_factor: float = 1.0
    cylinder_gas_scale: tuple[float, ...] | None = None
    showcase: bool = False
    other_formats: bool = False


SAMPLE_TRUCK = HiddenTruck(showcase=True, other_formats=True)  # the shipped sample campaign


def generate(out: Path, seed: int = 2026, quiet: bool = False, truck: HiddenTruck | None = None):
    """Write the campaign of ``truck`` (default: the sample campaign, :data:`SAMPLE_TRUCK`) to
    ``out``: one MCAP test log per case, the manifest, ``truth.toml`` and ``cases.json``."""
    from torsion.model.sensors import DEFAULT_TEETH

    truck = SAMPLE_TRUCK if truck is None else truck
    out.mkdir(parents=True, exist_ok=True)
    (out / "logs").mkdir(exist_ok=True)
    rng_wheels = np.random.default_rng(seed)
    # the pickup wheels of the test truck: fixed tooth-position errors, the same in every run
    offsets = {
        p: rng_wheels.normal(0.0, math.radians(TOOTH_SPACING_RMS_DEG), DEFAULT_TEETH[p])
        for p in PLACES
    }
    base = truth_parameters(truck.truth, truck.halfshaft_factor)
    files, summary = [], []
    for number, case in enumerate(cases() if truck.cases is None else truck.cases):
        rng = np.random.default_rng(seed + 1 + number)
        params = base.with_load(case["load"])
        result, record = _simulate_case(params, case, truck)
        channels, edges = _wheel_channels(
            result, record, offsets, rng, seed, pickups=truck.showcase and number == 0
        )
        frames = _can_frames(result, case, params, rng)
        path = out / "logs" / f"{case['name']}.mcap"
        _write_log(path, channels, edges, frames, _log_metadata(case, params, seed))
        files.append((case, path))
        summary.append(
            {
                **case,
                "file": str(path.relative_to(out)),
                "end_s": result.time_s[-1],
                "end_rpm": float(result.place("flywheel")[-1]),
            }
        )
        if not quiet:
            print(
                f"{case['name']}: {result.time_s[-1]:5.2f} s to "
                f"{result.place('flywheel')[-1]:4.0f} rpm, {path.stat().st_size / 1e6:.1f} MB",
                file=sys.stderr,
            )
        if truck.other_formats and case["name"] == "g10_empty_wot":
            _other_formats(out, case, result, frames)
    _write_manifest(out, files)
    _write_truth(out, truck)
    from torsion.fileio import write_atomic

    write_atomic(out / "cases.json", (json.dumps(summary, indent=2) + "\n").encode())
    return {"cases": summary}


def _simulate_case(params, case: dict, truck: HiddenTruck):
    """The nonlinear simulation of one case with the shaft angles of every place recorded."""
    from torsion.model.nonlinear import Scenario, Simulator

    from torsion.vocabulary import THROTTLES

    sim = Simulator(params, case["gear"], cylinder_gas_scale=truck.cylinder_gas_scale)
    if truck.step_factor != 1.0:
        sim = Simulator(
            params,
            case["gear"],
            step_s=sim.step_s / truck.step_factor,
            cylinder_gas_scale=truck.cylinder_gas_scale,
        )
    record = [sim.net.inertias[sim.net.places[p]].name for p in PLACES]
    if case.get("kind") == "tip_in":
        scenario = Scenario(
            kind="tip_in_out",
            throttle=THROTTLES[case["throttle"]],
            start_rpm=TIP_IN_RPM,
            end_time_s=4.0,
            ramp_s=0.1,
            tip_in_s=1.0,
            tip_out_s=3.0,
        )
    else:
        scenario = Scenario(
            kind="run_up",
            throttle=THROTTLES[case["throttle"]],
            start_rpm=650.0,
            end_rpm=_end_rpm(params, case["gear"]),
            end_time_s=14.0,
            delay_s=1.0,
        )
    return sim.run(scenario, rate_hz=2048.0, record_angles=record), record


def _wheel_channels(result, record, offsets, rng, seed: int, pickups: bool):
    """Each place's wheel: pickup voltages (``pickups``, the showcase run) or edge times of a
    counter card, with the truck's fixed tooth-position errors: ``(channels, edges)``."""
    from torsion.ingest.types import EdgeChannel, SampledChannel
    from torsion.model.sensors import DEFAULT_TEETH, PickupErrors, pickup_signal

    step_rate = result.angle_rate_hz
    channels, edges = {}, {}
    for place, inertia in zip(PLACES, record, strict=True):
        angle = result.angles_rad[inertia]
        teeth = DEFAULT_TEETH[place]
        meta = {"location": place, "teeth": teeth, "sensor": "magnetic pickup"}
        if pickups:
            dropout = (float(rng.uniform(3.0, 4.0)),) if place == "gearbox_input" else ()
            volts = pickup_signal(
                angle,
                step_rate,
                teeth,
                errors=PickupErrors(
                    tooth_spacing_rms=math.radians(TOOTH_SPACING_RMS_DEG),
                    noise_rms=NOISE_RMS_V,
                    dropouts_s=dropout,
                    seed=seed + 100 + len(channels),
                ),
            )
            if place == "gearbox_input":
                meta["dropouts_s"] = list(dropout)
            # the same wheel errors as the edge recordings of the other runs
            channels[place] = SampledChannel(
                place, "V", 0.0, step_rate, volts.astype(np.float32), meta
            )
        else:
            times = _edge_times(angle, step_rate, teeth, offsets[place], rng, EDGE_JITTER_S)
            edges[place] = EdgeChannel(place, times, {**meta, "sensor": "counter card"})
    return channels, edges


def _log_metadata(case: dict, params, seed: int) -> dict:
    return {
        "vehicle": "6x4 heavy-duty truck (simulated)",
        "gear": case["gear"],
        "load": case["load"],
        "load_kg": float(params.value("vehicle.mass")),
        "throttle": case["throttle"],
        "simulated": True,
        "seed": seed,
        "generator": "sample_data/generate.py",
    }


def _write_log(path: Path, channels, edges, frames, metadata: dict) -> None:
    from torsion.ingest.testlog import write_testlog
    from torsion.ingest.types import TestLog

    log = TestLog(
        source=str(path), channels=channels, edges=edges, can_frames=frames, metadata=metadata
    )
    write_testlog(path, log)


def _write_truth(out: Path, truck: HiddenTruck) -> None:
    """``truth.toml``: the hidden parameters the campaign was simulated with."""
    from torsion.fileio import write_atomic

    sections: dict[str, list[str]] = {}
    for key, value in truth_values(None, truck.truth, truck.halfshaft_factor).items():
        group, name = key.rsplit(".", 1)
        text = json.dumps(value) if isinstance(value, list) else f'"{value}"'
        sections.setdefault(group, []).append(f"{name} = {text}")
    header = [
        "# The hidden 'true' parameters the sample campaign was simulated with.",
        "# The demo's calibration does not read this file; it compares against it.",
        "[meta]",
        'base = "heavy_truck_6x4"',
        "",
    ]
    body = [f"[{group}]\n" + "\n".join(lines) + "\n" for group, lines in sections.items()]
    write_atomic(out / "truth.toml", "\n".join(header + body).encode())


def _other_formats(out: Path, case: dict, result, frames) -> None:
    """The same run as a Vector BLF (CAN) and a CSV of the speed channels."""
    import can

    from torsion.fileio import write_atomic

    folder = out / "other_formats"
    folder.mkdir(exist_ok=True)
    blf = folder / f"{case['name']}.blf"
    tmp = blf.with_suffix(".blf.tmp")
    with can.BLFWriter(str(tmp)) as writer:
        for row in frames.itertuples():
            writer.on_message_received(
                can.Message(
                    timestamp=row.time_s,
                    arbitration_id=row.arbitration_id,
                    is_extended_id=True,
                    dlc=8,
                    data=row.data,
                )
            )
    tmp.replace(blf)
    speeds = result.place_speeds()
    keep = slice(None, None, 2)  # 1024 Hz, as a logger's speed export
    header = ",".join(["time [s]", *[f"{p} [rpm]" for p in speeds]])
    data = np.column_stack([result.time_s[keep], *[v[keep] for v in speeds.values()]])
    import io

    buffer = io.StringIO()
    np.savetxt(buffer, data, delimiter=",", header=header, comments="", fmt="%.6f")
    write_atomic(folder / f"{case['name']}_speeds.csv", buffer.getvalue().encode())


def _write_manifest(out: Path, files) -> None:
    from torsion.model.sensors import DEFAULT_TEETH

    from torsion.fileio import write_atomic

    lines = [
        "# The sample campaign (SIMULATED data; see sample_data/README.md and generate.py).",
        "[campaign]",
        'name = "6x4 truck, 10th gear in four conditions, full-load WOT in gears 6-16, tip-ins"',
        'vehicle = "6x4 heavy-duty truck (simulated)"',
        'load = "full"',
        "speed_rate_hz = 2048",
        "",
    ]
    for place in PLACES:
        # a crankshaft-speed shaft carries the engine orders (multiples of 3 of its own speed);
        # behind the gearbox they are not locked to the wheel's revolution in every gear
        keep = "\nkeep_orders = [3]" if place in ("flywheel", "gearbox_input") else ""
        teeth = DEFAULT_TEETH[place]
        lines += ["[[sensors]]", f'channel = "{place}"', f"teeth = {teeth}{keep}", ""]
    for case, path in files:
        lines += [
            "[[files]]",
            f'path = "{path.relative_to(out).as_posix()}"',
            f'load = "{case["load"]}"',
            f"gear = {case['gear']}",
            f'throttle = "{case["throttle"]}"',
            "",
        ]
    # the simulated run-ups cross each clutch-mode resonance fast: the Vold-Kalman filter finds
    # every one (the order map's rpm bins smear the fastest), so this campaign states it
    lines += ["[tracking]", 'method = "vkf"', ""]
    write_atomic(out / "manifest.toml", "\n".join(lines).encode())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", default=str(HERE), help="output folder (default sample_data/)")
    parser.add_argument("--seed", type=int, default=2026)
    args = parser.parse_args(argv)
    generate(Path(args.out), args.seed)
    return 0


if __name__ == "__main__":
    sys.exit(main())
