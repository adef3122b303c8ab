"""Acceptance figures of issue 24: pickups and trigger wheels as they are fitted on trucks.

Prints, each against an independent truth:

* **Wheels**: a 60−2 flywheel wheel and a 36−1 gearbox-input wheel with 5× the sample data's
  tooth-spacing error and noise (``sample_data.generate``: 0.01° RMS, 0.01 V), in 8th, 10th and
  12th gear, full load, WOT, simulated by the nonlinear model (the pickups by
  ``model.sensors.SensorPickup``, the speeds by ingest's own ``pulses_to_speed`` with the
  options the ingest pipeline gives; ``tests/ingest/wheel_runs.py``, shared with the tests): the
  share of revolutions whose gap was found (truth: the revolutions of the simulated shaft
  angle), and the 3rd-order resonance (Vold-Kalman) of the pulse speeds against that of the same
  simulation's speed output (targets: gaps >= 99.9 %, peak within 2 %, frequency within 0.5 %).
  ``--seeds N`` repeats the wheels (their pitch errors and noise) with N seeds.
* **Duplicates**: a ``torsion simulate --pulses`` log (pickup and ``*_speed`` channel of every
  place) ingested and tracked: the places tracked (target 5).
* **Noisy slow shafts**: the three 128-tooth shafts behind the gearbox with 0.15 V of noise
  (``tests/workflow/noisy_shafts.py``) lose pulses for spans; the campaign (one 10th-gear WOT
  log, its damper at 400 Nm/deg) is ingested and calibrated with the defaults: the NaN rows per
  channel and the damper stiffness against its truth (target within 3 %).
* **CAN-only run-up**: a run-up through a 3rd-order resonance seen by J1939's engine speed
  (100 Hz) and output-shaft speed (10 Hz, the resonance's vibration aliased): the runs found
  (target one, covering the resonance).

Run: ``python benchmarks/wheels.py [--gears 8 10 12] [--seeds 1]``.
"""

from __future__ import annotations

import argparse
import math
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from torsion.ingest.tracking import track_run
from torsion.model.nonlinear import Scenario, Simulator
from torsion.model.params import ParameterSet
from torsion.sample_data.generate import NOISE_RMS_V, TOOTH_SPACING_RMS_DEG

from tests.ingest.can_signals import can_only_run_up
from tests.ingest.wheel_runs import run_up, third_order, wheel_sensors, wheel_speeds

FACTOR = 5.0  # the sample data's tooth-spacing error and noise, times this


def wheel_figures(
    gear: int, seeds: list[int], pitch: float | None = None, measured: bool = False
) -> list[dict]:
    """One row per wheel and seed (``pitch`` x the sample data's tooth-spacing error, default
    ``FACTOR``; ``FACTOR`` x its noise; ``measured``: the wheels' tooth spacing given)."""
    pitch = FACTOR if pitch is None else pitch
    result, inertias = run_up(gear)
    rows = []
    for seed in seeds:
        speeds = wheel_speeds(result, inertias, wheel_sensors(FACTOR, pitch, seed), measured)
        resonances = third_order(speeds, result)
        for place, speed in speeds.items():
            angle = result.angles_rad[inertias[place]]
            d = speed.diagnostics
            got, want = resonances[place]
            rows.append(
                {
                    "gear": gear,
                    "seed": seed,
                    "place": place,
                    "wheel": d.wheel,
                    "revolutions": (angle[-1] - angle[0]) / (2 * math.pi),
                    "found": d.gaps_found,
                    "expected": d.gaps_expected,
                    "dropouts": len(speed.dropouts_s),
                    "peak": got.peak_amplitude_rpm / want.peak_amplitude_rpm - 1,
                    "frequency": got.frequency_hz / want.frequency_hz - 1,
                    "peak_rpm": (got.peak_amplitude_rpm, want.peak_amplitude_rpm),
                    "snr_db": d.timing_snr_db,
                }
            )
    return rows


def print_wheels(rows: list[dict], pitch: float = FACTOR, how: str = "") -> bool:
    print(
        f"Wheels ({pitch:g}x the sample data's tooth-spacing error "
        f"{TOOTH_SPACING_RMS_DEG:g} deg, {FACTOR:g}x its noise {NOISE_RMS_V:g} V), full load, WOT"
        f"{how}:"
    )
    print(
        f"{'gear':>4} {'seed':>4} {'place':<14} {'wheel':<5} {'gaps found':>16} {'of revs':>8} "
        f"{'dropouts':>8} {'3rd peak [rpm]':>16} {'peak':>7} {'frequency':>9} {'SNR':>6}"
    )
    ok = True
    for r in rows:
        share = r["found"] / r["expected"]
        good = share >= 0.999 and abs(r["peak"]) <= 0.02 and abs(r["frequency"]) <= 0.005
        ok &= good
        print(
            f"{r['gear']:>4} {r['seed']:>4} {r['place']:<14} {r['wheel']:<5} "
            f"{r['found']:>4}/{r['expected']:<4} {share:6.1%} {r['revolutions']:>8.1f} "
            f"{r['dropouts']:>8} {r['peak_rpm'][0]:>7.2f}/{r['peak_rpm'][1]:<7.2f} "
            f"{r['peak']:>+7.2%} {r['frequency']:>+9.3%} {r['snr_db']:>5.1f}"
            f"{'' if good else '  <- outside the target'}"
        )
    worst = max(rows, key=lambda r: abs(r["frequency"]))
    print(
        f"  gaps found on {min(r['found'] / r['expected'] for r in rows):.2%} of revolutions or "
        f"more (target >= 99.9 %); worst peak {max(abs(r['peak']) for r in rows):.2%} "
        f"(target 2 %), worst frequency {abs(worst['frequency']):.3%} (target 0.5 %)"
    )
    return ok


def duplicates() -> int:
    """Places tracked from an ingested `simulate --pulses` log (pickups and *_speed channels)."""
    from torsion.ingest.manifest import manifest_from_files
    from torsion.ingest.pipeline import ingest_batch
    from torsion.ingest.tracking.io import load_run

    from torsion.workflow.virtual_test import write_simulation_testlog

    params = ParameterSet.preset().with_load("full")
    sim = Simulator(params, 10)
    names = [sim.net.inertias[sim.net.places[p]].name for p in sim.net.places]
    scenario = Scenario(kind="run_up", throttle=1.0, start_rpm=650.0, end_time_s=3.0, delay_s=0.5)
    result = sim.run(scenario, rate_hz=5120.0, record_angles=names)
    with tempfile.TemporaryDirectory() as tmp:
        log = Path(tmp) / "sim.mcap"
        write_simulation_testlog(log, result, params, pulses=True)
        summary = ingest_batch(manifest_from_files([log]), Path(tmp) / "out", progress=False)
        run = load_run(Path(tmp) / "out" / "runs" / f"{summary['files'][0]['runs'][0]}.csv")
        tracked = track_run(run, orders=(3,), maps=False, method="vkf")
        places = summary["files"][0]["places"]
    count = sum(1 + len(c["alternates"]) for c in places.values())
    print(
        f"Duplicates: a simulate --pulses log has {count} "
        f"speed channels; tracked: {len(tracked.channels)} places ({', '.join(tracked.channels)}); "
        "alternates: "
        + ", ".join(
            f"{p}: {', '.join(c['alternates'])}" for p, c in places.items() if c["alternates"]
        )
    )
    return len(tracked.channels)


def noisy_slow_shafts() -> float:
    """The noisy-slow-shaft campaign ingested and calibrated: the damper's relative error."""
    import contextlib
    import io
    import json

    import pandas as pd

    from tests.workflow.noisy_shafts import SLOW, noisy_slow_shaft_campaign
    from torsion.cli.main import main as torsion

    truth = 400.0
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        manifest = noisy_slow_shaft_campaign(folder, truth)
        torsion(["ingest", str(manifest), "--out", str(folder / "ingest"), "--quiet"])
        (run,) = (folder / "ingest" / "runs").glob("*_r01.csv")
        table = pd.read_csv(run, comment="#")
        lost = ", ".join(f"{p} {int(table[f'{p} [rpm]'].isna().sum())}" for p in SLOW)
        args = ["calibrate", str(folder / "ingest"), "--free", "damper.main_stiffness"]
        with contextlib.redirect_stdout(io.StringIO()):  # its table: the figure below
            torsion([*args, "--out", str(folder / "cal"), "--quiet"])
        result = json.loads((folder / "cal" / "calibration.json").read_text())
    p = result["parameters"]["damper.main_stiffness"]["display"]
    error = p["value"] / truth - 1
    print(
        f"Noisy slow shafts: NaN rows of {len(table)} ({lost}); damper stiffness "
        f"{p['value']:.1f} +- {p['stderr']:.1f} Nm/deg against the truth {truth:.0f}: "
        f"{error:+.2%} (target 3 %)"
    )
    return error


def can_runs() -> int:
    from torsion.ingest.runs import find_runs

    runs = find_runs(can_only_run_up(), {})
    listed = "; ".join(
        f"{r.name} {r.metadata['start_rpm']:.0f}-{r.metadata['end_rpm']:.0f} rpm" for r in runs
    )
    print(f"CAN-only run-up through the 820 rpm resonance: {len(runs)} run(s): {listed}")
    return len(runs)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gears", type=int, nargs="+", default=[8, 10, 12])
    parser.add_argument("--seeds", type=int, default=1, help="wheel realisations per gear")
    args = parser.parse_args()
    started = time.perf_counter()
    seeds = list(range(3, 3 + args.seeds))
    rows, plain, given = [], [], []
    for gear in args.gears:
        rows += wheel_figures(gear, seeds)
        plain += wheel_figures(gear, seeds, pitch=1.0)
        given += wheel_figures(gear, seeds, measured=True)
    own_ok = print_wheels(rows, how=", tooth spacing estimated from the run")
    print(
        "  (the wheels' pitch error at the engine orders' harmonics stays in the speed: a run "
        "cannot tell it from vibration locked to the angle; below, the wheels' measured spacing "
        "given, then the sample data's pitch error)"
    )
    wheels_ok = print_wheels(
        given, how=", the wheels' measured tooth spacing ([[sensors]] tooth_spacing)"
    )
    print_wheels(plain, pitch=1.0, how=", tooth spacing estimated from the run")
    places = duplicates()
    slow = noisy_slow_shafts()
    runs = can_runs()
    print(f"({time.perf_counter() - started:.0f} s)")
    print(f"  the run's own estimate met both targets: {'yes' if own_ok else 'no'}")
    return 0 if wheels_ok and places == 5 and abs(slow) <= 0.03 and runs == 1 else 1


if __name__ == "__main__":
    sys.exit(main())
