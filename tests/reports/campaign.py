"""A synthetic campaign results folder (docs/results.md layout) whose answers are known.

Measured and simulated runs are analytic run-ups (ingest.tracking.synthetic): the gearbox input
carries a 3rd-order resonance; in 10th gear the measured one is the study's experiment (69.3 rpm
at 800 rpm, 40 Hz) and the simulated one the study's simulation (71.9 rpm at 850 rpm, 42.5 Hz),
so the report must find the study's validation deviations, +6.25 % in frequency and +3.75 % in
amplitude (Figures 9 and 15). Other gears shift the critical speed by 2 % per gear. The
calibration folder is written by hand in the layout of issue 6.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

from torsion.ingest.sampled import write_sampled_csv
from torsion.ingest.tracking import synthetic as sy
from torsion.ingest.tracking.track import track_run

from torsion.fileio import write_json

HOSTILE = "<script>alert(1)</script>"
MEASURED = {"peak_rpm": 69.3, "critical_rpm": 800.0}
SIMULATED = {"peak_rpm": 71.9, "critical_rpm": 850.0}
STUDY_FREQUENCY_DEVIATION_PCT = 6.25
STUDY_AMPLITUDE_DEVIATION_PCT = 3.75
INGEST_WARNINGS = [
    "logs/run_a.blf: truncated file: header says 120000 objects, 80512 read (last good 33.2 s)",
    "logs/run_a.blf: channel 'gearbox_input': 3 dropouts (missing pulses) at 12.1 s, 12.4 s, "
    "18.0 s",
    "logs/run_a.blf: SPN 91 accelerator pedal: 14 not-available values (0xFF) treated as missing",
]


def _run(name: str, peak: float, critical: float, duration_s: float, rate_hz: float, extra=()):
    def resonant(scale: float, ratio: float, phase: float) -> sy.SyntheticChannel:
        return sy.SyntheticChannel(
            [
                sy.OrderComponent(3.0, scale * peak, critical, 120.0, phase),
                sy.OrderComponent(6.0, 0.05 * scale * peak),
            ],
            noise_rms_rpm=0.2,
            ratio=ratio,
        )

    channels = {
        "flywheel": sy.SyntheticChannel([sy.OrderComponent(3.0, 6.0)], 0.1),
        "gearbox_input": resonant(1.0, 1.0, 30.0),
        "gearbox_output": resonant(0.335, 1.0 / 3.0, 40.0),
        "middle_axle": resonant(0.348, 1.0 / 3.0, 45.0),
        "rear_axle": resonant(0.36, 1.0 / 3.0, 50.0),
    }
    for extra_name in extra:
        channels[extra_name] = resonant(0.2, 1.0 / 3.0, 10.0)
    return sy.swept_run(channels, 650.0, 2000.0, duration_s, rate_hz, "flywheel", 1, name)


def _write_run(path: Path, run) -> None:
    columns = {f"{k} [rpm]": v for k, v in run.speeds_rpm.items()}
    write_sampled_csv(path, run.time_s, columns)


def write_case(
    root: Path,
    gear: int,
    load: str,
    throttle: str,
    duration_s: float = 6.0,
    rate_hz: float = 2048.0,
    hostile: bool = False,
    simulate: bool = True,
    track: bool = True,
) -> dict:
    """Measured (and simulated) run CSVs and tracking JSONs of one case; its runs.csv row."""
    root = Path(root)
    name = f"run_g{gear:02d}_{load}_{throttle}"
    shift = 1.0 + 0.02 * (10 - gear)
    extra = (HOSTILE,) if hostile else ()
    m = _run(
        name, MEASURED["peak_rpm"], MEASURED["critical_rpm"] * shift, duration_s, rate_hz, extra
    )
    _write_run(root / "ingest" / "runs" / f"{name}.csv", m)
    if track:
        write_json(root / "tracking" / f"{name}.json", track_run(m).to_json_dict())
    if simulate:
        s = _run(
            name, SIMULATED["peak_rpm"], SIMULATED["critical_rpm"] * shift, duration_s, rate_hz
        )
        _write_run(root / "simulation" / f"{name}.csv", s)
        write_json(root / "simulation" / f"{name}.json", track_run(s).to_json_dict())
    return {
        "run": name,
        "file": f"logs/{HOSTILE}.blf" if hostile else "logs/run_a.blf",
        "start_s": 10.0,
        "end_s": 10.0 + duration_s,
        "gear": gear,
        "load": load,
        "throttle": throttle,
        "start_rpm": 650.0,
        "end_rpm": 2000.0,
        "pedal_mean_pct": 98.0 if throttle == "wot" else 50.0,
    }


def write_index(root: Path, rows: list[dict], hostile: bool = False) -> None:
    """``ingest/runs.csv`` and ``ingest/summary.json`` (with dropout, truncation and
    not-available warnings, and a failed file)."""
    root = Path(root)
    (root / "ingest").mkdir(parents=True, exist_ok=True)
    with open(root / "ingest" / "runs.csv", "w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    warnings = list(INGEST_WARNINGS) + ([f"channel {HOSTILE!r}: 2 dropouts"] if hostile else [])
    summary = {
        "campaign": "synthetic validation campaign",
        "files": [
            {
                "file": "logs/run_a.blf",
                "runs": [r["run"] for r in rows],
                "metadata": {"vehicle": f"test truck {HOSTILE}" if hostile else "6x4 test truck"},
                "warnings": warnings,
            }
        ],
        "failures": [{"file": "logs/broken.asc", "error": "IngestError: line 7: bad hex ID 'zz'"}],
        "warnings": [*warnings, "logs/broken.asc: not ingested: line 7: bad hex ID 'zz'"],
    }
    write_json(root / "ingest" / "summary.json", summary)


def make_campaign(
    root: Path,
    gears=(10,),
    loads=("full",),
    throttles=("wot",),
    duration_s: float = 6.0,
    rate_hz: float = 2048.0,
    calibration: bool = True,
    hostile: bool = False,
    simulate_missing: tuple[str, ...] = (),
    track_missing: tuple[str, ...] = (),
) -> Path:
    """Write a results folder; returns ``root``. ``hostile`` adds a channel, a warning, a file
    name and vehicle metadata holding ``HOSTILE``; runs named in ``simulate_missing`` /
    ``track_missing`` get no simulation / no measured tracking JSON."""
    root = Path(root)
    rows = []
    for load in loads:
        for throttle in throttles:
            for gear in gears:
                name = f"run_g{gear:02d}_{load}_{throttle}"
                rows.append(
                    write_case(
                        root,
                        gear,
                        load,
                        throttle,
                        duration_s,
                        rate_hz,
                        hostile,
                        simulate=name not in simulate_missing,
                        track=name not in track_missing,
                    )
                )
    write_index(root, rows, hostile)
    if calibration:
        write_calibration(root / "calibration", gears, loads)
    return root


def write_calibration(folder: Path, gears=(10,), loads=("full",)) -> Path:
    """A calibration folder in the layout of issue 6 (with an extra key the report must show)."""
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "parameters.toml").write_text(
        '[meta]\nbase = "heavy_truck_6x4"\n\n[damper]\nmain_stiffness = "331.5 Nm/deg"\n',
        encoding="utf-8",
    )
    cases = [
        {
            "gear": g,
            "load_kg": 48400.0 if load == "full" else 9000.0,
            "mode": "clutch",
            "target_hz": 40.0 * (1.0 + 0.02 * (10 - g)),
            "before_hz": 44.7,
            "after_hz": 40.3 * (1.0 + 0.02 * (10 - g)),
        }
        for load in loads
        for g in gears
    ]
    calibration = {
        "parameters": {
            "damper.main_stiffness": {
                "initial": 21715.0,
                "value": 18994.0,
                "stderr": 310.0,
                "unit": "Nm/rad",
                "bounds": [10000.0, 40000.0],
            },
            "tyre.relaxation_length": {
                "initial": 0.5,
                "value": 0.2,
                "stderr": None,
                "unit": "m",
                "bounds": [0.2, 1.0],
            },
        },
        "cases": cases,
        "method": "least_squares (trust region reflective)",
        "cost": 0.0123,
        "iterations": 7,
        "converged": True,
    }
    (folder / "calibration.json").write_text(json.dumps(calibration, indent=1), encoding="utf-8")
    with open(folder / "cases.csv", "w", newline="", encoding="utf-8") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(cases[0]))
        writer.writeheader()
        writer.writerows(cases)
    with open(folder / "convergence.csv", "w", newline="", encoding="utf-8") as handle:
        handle.write("iteration,cost,damper.main_stiffness\n")
        for i, cost in enumerate((4.1, 1.3, 0.41, 0.09, 0.031, 0.0125, 0.0123)):
            handle.write(f"{i},{cost},{21715.0 - i * 388.7}\n")
    return folder
