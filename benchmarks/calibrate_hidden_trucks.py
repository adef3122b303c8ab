"""Issue 11 acceptance: three hidden trucks through the virtual test chain, calibrated by default.

    python benchmarks/calibrate_hidden_trucks.py [--out DIR] [--trucks T1,T2,T3] [--workers 2]

Each hidden truck is the preset with the damper main stiffness, the damper's viscous damping and
the half-shaft stiffnesses moved (within ±10 %, ±30 %, ±20 %). Its campaign is made by the
sample-data generator (nonlinear model -> edge timestamps of the pickup wheels with tooth-pitch
errors and jitter + the J1939 CAN bus -> MCAP test logs + manifest): WOT run-ups in 8th, 10th and
12th gear, full and empty, and WOT tip-ins in 8th, 10th, 12th gear full and 10th, 12th empty.
Then ``torsion ingest MANIFEST --out DIR/ingest`` and the default ``torsion calibrate DIR/ingest
--free damper.main_stiffness,damper.viscous_damping,halfshafts``. Prints per truck: truth,
recovered value, σ, error in σ, χ²/dof and the wall time of the calibration; the issue's limits
(1 %, 5 %, 5 %, |error| < 3σ, χ²/dof ≤ 3) are checked and the verdict printed.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

TRUCKS = {
    "T1": {"damper.main_stiffness": 1.10, "damper.viscous_damping": 0.70, "halfshafts": 1.20},
    "T2": {"damper.main_stiffness": 0.92, "damper.viscous_damping": 1.30, "halfshafts": 0.80},
    "T3": {"damper.main_stiffness": 1.05, "damper.viscous_damping": 1.15, "halfshafts": 0.88},
}
LIMITS = {"damper.main_stiffness": 0.01, "damper.viscous_damping": 0.05, "halfshafts": 0.05}
FREE = "damper.main_stiffness,damper.viscous_damping,halfshafts"
RUN_UPS = [(g, load) for load in ("full", "empty") for g in (8, 10, 12)]
TIP_INS = ((8, "full"), (10, "full"), (12, "full"), (10, "empty"), (12, "empty"))


def campaign_cases():
    from torsion.sample_data.generate import tip_in_cases

    runs = [
        {"gear": g, "load": load, "throttle": "wot", "name": f"g{g:02d}_{load}_wot"}
        for g, load in RUN_UPS
    ]
    return runs + tip_in_cases(TIP_INS)


def truth_of(factors: dict, preset) -> tuple[dict, float]:
    values = {}
    for key in ("damper.main_stiffness", "damper.viscous_damping"):
        p = preset.parameter(key)
        values[key] = f"{factors[key] * float(preset.value(key))!r} {p.si_unit}"
    return values, factors["halfshafts"]


def run_truck(name: str, factors: dict, out: Path, seed: int, workers: int | None) -> dict:
    from torsion.ingest.manifest import load_manifest
    from torsion.ingest.pipeline import ingest_batch
    from torsion.model.params import load_parameters
    from torsion.sample_data.generate import HiddenTruck, generate

    import torsion.cli.main

    preset = load_parameters()
    truth, halfshafts = truth_of(factors, preset)
    folder = out / name
    t0 = time.perf_counter()
    generate(
        folder,
        seed=seed,
        quiet=True,
        truck=HiddenTruck(truth=truth, halfshaft_factor=halfshafts, cases=campaign_cases()),
    )
    t_generate = time.perf_counter() - t0
    ingest_batch(load_manifest(folder / "manifest.toml"), folder / "ingest", progress=False)
    args = ["calibrate", str(folder / "ingest"), "--free", FREE, "--out", str(folder / "cal")]
    args += ["--quiet"] + (["--workers", str(workers)] if workers else [])
    t0 = time.perf_counter()
    assert torsion.cli.main.main(args) == 0
    wall = time.perf_counter() - t0
    result = json.loads((folder / "cal" / "calibration.json").read_text())
    rows = {}
    for key, factor in factors.items():
        entry = result["parameters"][key]
        true_value = factor if key == "halfshafts" else factor * float(preset.value(key))
        value, sd = entry["value"], entry["stderr"]
        rows[key] = {
            "truth": true_value,
            "value": value,
            "stderr": sd,
            "error": value / true_value - 1.0,
            "sigmas": abs(value - true_value) / sd if sd else float("inf"),
        }
    return {
        "truck": name,
        "parameters": rows,
        "chi2_per_dof": result.get("chi2_per_dof"),
        "outer_iterations": (result.get("outer") or {}).get("iterations"),
        "calibrate_s": wall,
        "generate_s": t_generate,
        "warnings": result["warnings"],
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--out", default="/tmp/torsion-hidden-trucks")
    parser.add_argument("--trucks", default=",".join(TRUCKS))
    parser.add_argument("--workers", type=int, default=None)
    parser.add_argument("--seed", type=int, default=7)
    args = parser.parse_args(argv)
    out = Path(args.out)
    results, ok = [], True
    for i, name in enumerate(args.trucks.split(",")):
        r = run_truck(name, TRUCKS[name], out, args.seed + 100 * i, args.workers)
        results.append(r)
        print(
            f"\n{name}: calibrate {r['calibrate_s']:.1f} s ({r['outer_iterations']} outer "
            f"iterations), chi2/dof {r['chi2_per_dof']:.3g}"
        )
        print(
            f"  {'parameter':<26} {'truth':>12} {'recovered':>12} {'sigma':>10} {'error':>8} "
            f"{'|e|/sigma':>9}"
        )
        for key, p in r["parameters"].items():
            passed = abs(p["error"]) <= LIMITS[key] and p["sigmas"] < 3.0
            ok &= passed
            print(
                f"  {key:<26} {p['truth']:>12.5g} {p['value']:>12.5g} {p['stderr'] or 0:>10.3g} "
                f"{100 * p['error']:>+7.2f}% {p['sigmas']:>9.2f}  {'ok' if passed else 'FAIL'}"
            )
        ok &= r["chi2_per_dof"] is not None and r["chi2_per_dof"] <= 3.0
    (out / "results.json").write_text(json.dumps(results, indent=2))
    print(f"\nverdict: {'all within the issue 11 limits' if ok else 'OUTSIDE the limits'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
