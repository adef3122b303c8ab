"""Issue 22 acceptance: calibration that tells the truth about trucks that differ in everything.

    python benchmarks/calibrate_realistic_trucks.py [--trucks 12] [--control 3] [--seed 2026]
        [--out DIR] [--workers 2] [--posterior-trucks 1] [--speedup]

**Hidden trucks.** Each is the preset with *every* parameter that has a prior sd > 0 drawn from
its prior (``torsion params`` lists them: a Gaussian of that sd, truncated at ±2 sd, i.e. within
the spread of trucks of one type; the four half-shafts by one common factor, so that the free
``halfshafts`` factor has one true value), plus what the calibration's model does not have:

- cylinder-to-cylinder variation of the gas torque (one factor per cylinder, sd
  ``CYLINDER_SPREAD``, normalised to a mean of 1: half orders the model lacks), and
- a simulation step ``STEP_FACTOR`` times finer than the model's default,

so a pass does not rest on the inverse crime. Each truck is "measured" through the virtual test
chain (the sample-data generator: the nonlinear model, encoder edges of the pickup wheels with
pitch errors and jitter, the J1939 CAN bus, MCAP logs and a manifest; ``torsion ingest``): WOT
run-ups in 8th, 10th and 12th gear full load and 10th empty, WOT tip-ins in 10th and 12th gear
full load. It is calibrated twice with ``torsion calibrate``: the default free set, and the damper
main stiffness with its viscous damping.

**Control family** (``--control``): trucks that differ from the preset only in the default free
set's parameters (damper stiffness ±10 %, viscous damping ±30 %, half-shafts ±20 %, tyre
relaxation length ±20 %), measured at the finer step without cylinder variation.

Printed: per truck and fit, each free parameter's truth, value, reported sigma (its measurement
and model parts), error in sigma and whether its 95 % interval holds the truth; χ²/dof; the
misfit warnings; the wall time. Then the issue's figures: coverage (>= 90 % of (truck,
parameter) pairs inside their 95 % interval), every pair outside carrying a misfit warning, the
damper stiffness's median |error| (<= 2 %) and median reported sigma (<= 3 %), the control
family (stiffness within 1 %, damping within 5 %, χ²/dof <= 3), the time per truck (<= 120 s for
the default fit, <= 10 min with --posterior) and, with ``--speedup``, the added evaluations'
(nuisance sensitivities and posterior) speed-up on 2 workers against 1 (>= 1.7x).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import statistics
import sys
import time
from pathlib import Path

import numpy as np
from torsion.calib.design_fleet import HALFSHAFT_KEYS, draw_factors

RUN_UPS = ((8, "full"), (10, "full"), (12, "full"), (10, "empty"))
TIP_INS = ((10, "full"), (12, "full"))
FITS = {"default": [], "damper": ["--free", "damper.main_stiffness,damper.viscous_damping"]}
STEP_FACTOR = 2.0
CYLINDER_SPREAD = 0.02
CONTROL = {
    "damper.main_stiffness": 0.10,
    "damper.viscous_damping": 0.30,
    "halfshafts": 0.20,
    "tyre.relaxation_length": 0.20,
}
LIMITS = {
    "coverage": 0.90,
    "stiffness_error": 0.02,
    "stiffness_sigma": 0.03,
    "control_stiffness": 0.01,
    "control_damping": 0.05,
    "chi2": 3.0,
    "time_default_s": 120.0,
    "time_posterior_s": 600.0,
    "speedup": 1.7,
}


def _raw(p, value) -> object:
    if isinstance(value, np.ndarray):
        return [f"{float(v)!r} {p.si_unit}" if p.si_unit else float(v) for v in value]
    return f"{float(value)!r} {p.si_unit}" if p.si_unit else float(value)


def draw_truck(preset, rng) -> tuple[dict, dict]:
    """``(raw values, factors)`` of one hidden truck: every parameter with a prior sd > 0
    moved by a truncated-Gaussian factor of that sd (the half-shafts by one common factor;
    the rule of :func:`torsion.calib.design_fleet.draw_factors`, the design's fleet)."""
    factors = draw_factors(preset, rng)
    values = {
        key: _raw(preset.parameter(key), np.asarray(preset.value(key), dtype=float) * factor)
        for key, factor in factors.items()
    }
    factors["halfshafts"] = factors.get(HALFSHAFT_KEYS[0], 1.0)
    return values, factors


def control_truck(preset, rng) -> tuple[dict, dict]:
    values, factors = {}, {}
    for name, spread in CONTROL.items():
        factor = 1.0 + float(rng.uniform(-spread, spread))
        factors[name] = factor
        keys = HALFSHAFT_KEYS if name == "halfshafts" else (name,)
        for key in keys:
            p = preset.parameter(key)
            values[key] = _raw(p, np.asarray(p.value, dtype=float) * factor)
            factors[key] = factor
    return values, factors


def truth_of(name: str, preset, factors: dict) -> float:
    """The true value of a free parameter (SI; a factor for a common scale)."""
    if name == "halfshafts" or "+" in name:
        return factors.get("halfshafts", 1.0)
    key = name.split("[", 1)[0]
    return float(preset.value(key)) * factors.get(key, 1.0)


def campaign_cases():
    from torsion.sample_data.generate import tip_in_cases

    runs = [
        {"gear": g, "load": load, "throttle": "wot", "name": f"g{g:02d}_{load}_wot"}
        for g, load in RUN_UPS
    ]
    return runs + tip_in_cases(TIP_INS)


def measure(folder: Path, values: dict, seed: int, cylinders) -> float:
    """Simulate and ingest one truck's campaign into ``folder``; returns the wall time."""
    from torsion.ingest.manifest import load_manifest
    from torsion.ingest.pipeline import ingest_batch
    from torsion.sample_data.generate import HiddenTruck, generate

    started = time.perf_counter()
    generate(
        folder / "truck",
        seed=seed,
        quiet=True,
        truck=HiddenTruck(
            truth=values,
            halfshaft_factor=1.0,
            cases=campaign_cases(),
            step_factor=STEP_FACTOR,
            cylinder_gas_scale=cylinders,
        ),
    )
    ingest_batch(
        load_manifest(folder / "truck" / "manifest.toml"), folder / "ingest", progress=False
    )
    return time.perf_counter() - started


def calibrate(folder: Path, name: str, extra: list[str], workers: int) -> tuple[dict, float]:
    import torsion.cli.main

    out = folder / f"cal_{name}"
    args = ["calibrate", str(folder / "ingest"), "--out", str(out), "--quiet"]
    args += ["--workers", str(workers), *extra]
    started = time.perf_counter()
    out.mkdir(parents=True, exist_ok=True)
    # the command's console summary goes beside its results (console_<fit>.txt), not here
    with (folder / f"console_{name}.txt").open("w") as handle, contextlib.redirect_stdout(handle):
        code = torsion.cli.main.main(args)
    elapsed = time.perf_counter() - started
    if code != 0:
        return {"error": f"torsion calibrate exited {code}"}, elapsed
    return json.loads((out / "calibration.json").read_text()), elapsed


def assess(result: dict, preset, factors: dict) -> list[dict]:
    rows = []
    misfit = [w for w in result.get("warnings", []) if w.startswith(("misfit:", "fit quality:"))]
    for name in result.get("free", []):
        name = name.split(" (", 1)[0]
        p = result["parameters"][name]
        truth = truth_of(name, preset, factors)
        sd = p.get("stderr")
        value = p["value"]
        err_sigma = (value - truth) / sd if sd else math.inf
        rows.append(
            {
                "parameter": name,
                "truth": truth,
                "start": p["initial"],
                "value": value,
                "sd": sd,
                "sd_measurement": p.get("stderr_measurement"),
                "sd_model": p.get("stderr_model"),
                "relative_error": value / truth - 1.0,
                "relative_sd": sd / abs(truth) if sd else math.inf,
                "error_sigma": err_sigma,
                "inside_95": bool(sd) and abs(value - truth) <= 1.96 * sd,
                "warned": bool(misfit),
            }
        )
    return rows


def print_rows(label: str, rows: list[dict], result: dict, elapsed: float) -> None:
    chi2 = result.get("chi2_per_dof")
    print(
        f"  {label}: chi2/dof {chi2 if chi2 is None else f'{chi2:.3g}'}, "
        f"{len(result.get('misfit', []))} misfit warning(s), {elapsed:.1f} s"
    )
    for r in rows:
        print(
            f"    {r['parameter']:<28} truth {r['truth']:>11.5g}  value {r['value']:>11.5g}  "
            f"({100 * r['relative_error']:+6.2f} %)  sd {100 * r['relative_sd']:5.2f} %  "
            f"{r['error_sigma']:+5.2f} sigma  {'inside' if r['inside_95'] else 'OUTSIDE'}"
            + ("  (warned)" if not r["inside_95"] and r["warned"] else "")
        )


def run(args) -> int:
    from torsion.model.params import load_parameters

    preset = load_parameters()
    out = Path(args.out)
    rng = np.random.default_rng(args.seed)
    pairs, stiffness, times, posterior_times, trucks = [], [], [], [], []
    for k in range(args.trucks):
        values, factors = draw_truck(preset, rng)
        cylinders = 1.0 + CYLINDER_SPREAD * np.clip(rng.normal(size=6), -2, 2)
        folder = out / f"truck{k + 1:02d}"
        measured = measure(folder, values, args.seed + 101 * k, cylinders)
        print(f"truck {k + 1}: measured in {measured:.1f} s (cylinders {np.round(cylinders, 3)})")
        record = {"truck": k + 1, "factors": factors, "cylinders": cylinders.tolist(), "fits": {}}
        for fit, extra in FITS.items():
            if fit == "default" and k < args.posterior_trucks:
                extra = [*extra, "--posterior"]
            result, elapsed = calibrate(folder, fit, extra, args.workers)
            if "error" in result:
                print(f"  {fit}: FAILED ({result['error']})")
                continue
            rows = assess(result, preset, factors)
            print_rows(fit, rows, result, elapsed)
            pairs += rows
            stiffness += [r for r in rows if r["parameter"] == "damper.main_stiffness"]
            if "--posterior" in extra:
                posterior_times.append(elapsed)
            elif fit == "default":
                times.append(elapsed)
            record["fits"][fit] = {
                "rows": rows,
                "elapsed_s": elapsed,
                "chi2_per_dof": result.get("chi2_per_dof"),
            }
        trucks.append(record)
    controls = []
    for k in range(args.control):
        values, factors = control_truck(preset, rng)
        folder = out / f"control{k + 1:02d}"
        measure(folder, values, args.seed + 7001 * (k + 1), None)
        result, elapsed = calibrate(folder, "default", [], args.workers)
        if "error" in result:
            print(f"control {k + 1}: FAILED ({result['error']})")
            continue
        rows = assess(result, preset, factors)
        print(f"control {k + 1}:")
        print_rows("default", rows, result, elapsed)
        controls.append((rows, result.get("chi2_per_dof")))
    speedup = measure_speedup(out, args) if args.speedup else None
    return verdict(pairs, stiffness, times, posterior_times, controls, speedup, out, trucks)


def measure_speedup(out: Path, args) -> float | None:
    """The nuisance sensitivities' and the posterior's wall time on 1 worker against 2, on
    the first truck's default fit (the same evaluations: the figures of calibration.json)."""
    folder = out / "truck01"
    if not (folder / "ingest").is_dir():
        return None
    spent = {}
    for workers in (1, 2):
        result, _ = calibrate(folder, f"speed{workers}", ["--posterior"], workers)
        if "error" in result:
            return None
        spent[workers] = result["nuisance"]["elapsed_s"] + result["posterior"]["elapsed_s"]
        print(f"added evaluations on {workers} worker(s): {spent[workers]:.1f} s")
    return spent[1] / spent[2]


def verdict(pairs, stiffness, times, posterior_times, controls, speedup, out, trucks) -> int:
    checks = []
    inside = [r["inside_95"] for r in pairs]
    coverage = sum(inside) / len(inside) if inside else math.nan
    checks.append(("coverage of the 95 % intervals", coverage, LIMITS["coverage"], ">="))
    unwarned = [r for r in pairs if not r["inside_95"] and not r["warned"]]
    print(
        f"pairs outside their interval: {len(inside) - sum(inside)} of {len(inside)}; "
        f"without a misfit warning: {len(unwarned)}"
    )
    checks.append(("pairs outside without a warning", len(unwarned), 0, "<="))
    if stiffness:
        med_err = statistics.median(abs(r["relative_error"]) for r in stiffness)
        med_sd = statistics.median(r["relative_sd"] for r in stiffness)
        checks.append(("damper stiffness median |error|", med_err, LIMITS["stiffness_error"], "<="))
        checks.append(("damper stiffness median sigma", med_sd, LIMITS["stiffness_sigma"], "<="))
    control_limits = {
        "damper.main_stiffness": ("control stiffness |error|", LIMITS["control_stiffness"]),
        "damper.viscous_damping": ("control damping |error|", LIMITS["control_damping"]),
    }
    for rows, chi2 in controls:
        for r in rows:
            if r["parameter"] in control_limits:
                label, limit = control_limits[r["parameter"]]
                checks.append((label, abs(r["relative_error"]), limit, "<="))
        checks.append(
            ("control chi2/dof", chi2 if chi2 is not None else math.inf, LIMITS["chi2"], "<=")
        )
    if times:
        checks.append(
            ("default fit, max wall time [s]", max(times), LIMITS["time_default_s"], "<=")
        )
    if posterior_times:
        checks.append(
            (
                "with --posterior, max wall time [s]",
                max(posterior_times),
                LIMITS["time_posterior_s"],
                "<=",
            )
        )
    if speedup is not None:
        checks.append(("added evaluations, 2 workers vs 1", speedup, LIMITS["speedup"], ">="))
    failed = 0
    print("\nfigure                                    measured      limit  verdict")
    for label, value, limit, sense in checks:
        ok = value >= limit if sense == ">=" else value <= limit
        failed += not ok
        print(f"{label:<40} {value:>10.4g} {sense} {limit:<8g} {'ok' if ok else 'FAIL'}")
    summary = {"checks": [list(c) for c in checks], "trucks": trucks}
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=float))
    print(f"\n{len(checks) - failed} of {len(checks)} figures met; details in {out}/summary.json")
    return 1 if failed else 0


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--trucks", type=int, default=12)
    parser.add_argument("--control", type=int, default=3)
    parser.add_argument("--seed", type=int, default=2026)
    parser.add_argument("--out", default="realistic-trucks")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--posterior-trucks", type=int, default=1)
    parser.add_argument("--speedup", action="store_true")
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
