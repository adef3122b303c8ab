"""Design optimisation of the clutch damper (the study's section "Optimization example").

The objective is the study's: the 3rd-order resonance peak of the gearbox driving part (the
gearbox input, J5) in a full-load WOT run-up, over the damper's main-stage stiffness and
main-stage hysteresis within bounds. It is an :class:`~calib.objective.Objective` with one
"target" of 0 rpm and sigma 1 rpm, so the cost is the peak squared and the same optimisers and
executors serve it: simulated annealing (``sa``), a genetic algorithm (``ga``) and a particle
swarm (``pso``), each with the same evaluation budget (the study: populations of 30; SA and
PSO start at the original values).

Default bounds (the study's Table 2 did not survive extraction): main stiffness 0.8-1.2 × the
initial value (the study's optimum, 42.1 → 38.13 Hz, is 0.80 × the 42.1 Hz stiffness:
reconstruction 3.1, so the lower bound is probably where it ended), main hysteresis 0.5-2.5 ×.

Before and after, the report gives the modal clutch-mode frequency, the order response's peak
(frequency, critical speed, amplitude at every place) and — unless ``check`` is off — a
nonlinear run-up of the study's range (650-2000 rpm) tracked like a measurement: the
gearbox-input peak and the RMS of the clutch relative speed fluctuation (study: 42.1 → 38.13 Hz,
71.9 → 33.6 rpm, RMS 42.32 → 27.61 rpm).
"""

from __future__ import annotations

import math
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from .errors import CalibrationError
from .free import apply, apply_bounds, parse_free, pretty_unit
from .objective import Objective
from .optimizers import optimise
from .predict import (
    MAX_SIMULATED_RPM,
    CaseModel,
    case_parameters,
    modal_frequencies,
    response_peaks,
    simulate_case,
)
from .targets import Case, Observation, case_name, parse_throttle

DESIGN_KEYS = ("damper.main_stiffness", "damper.main_hysteresis")
DEFAULT_FACTORS = {"damper.main_stiffness": (0.8, 1.2), "damper.main_hysteresis": (0.5, 2.5)}
DESIGN_METHODS = ("sa", "ga", "pso")
PLACE = "gearbox_input"


def design_free(base, bounds_texts=()):
    free = parse_free([",".join(DESIGN_KEYS)], base)
    free = [
        replace(
            f,
            lower=f.initial * DEFAULT_FACTORS[f.name][0],
            upper=f.initial * DEFAULT_FACTORS[f.name][1],
        )
        for f in free
    ]
    return apply_bounds(free, bounds_texts)


def evaluate_design(params, case: Case, check: bool, tracking: str = "map") -> dict:
    """Modal frequency, order-response peaks and (``check``) a tracked nonlinear run-up."""
    p = case_parameters(params, case)
    clutch_hz, shuffle_hz = modal_frequencies(p, case)
    peaks, _, _ = response_peaks(p, case, (3.0,))
    out = {
        "modal_clutch_hz": clutch_hz,
        "modal_shuffle_hz": shuffle_hz,
        "response": {
            place: {"critical_rpm": v[0], "frequency_hz": v[1], "peak_amplitude_rpm": v[2]}
            for (order, place), v in peaks.items()
            if order == 3.0
        },
    }
    if check:
        sim = simulate_case(p, case, MAX_SIMULATED_RPM, (3.0,), tracking)
        out["nonlinear"] = {
            "run_up_rpm": [case.start_rpm, MAX_SIMULATED_RPM],
            "peaks": {
                place: {"critical_rpm": v[0], "frequency_hz": v[1], "peak_amplitude_rpm": v[2]}
                for (order, place), v in sim["peaks"].items()
            },
            "clutch_relative_rms_rpm": sim["clutch_relative_rms_rpm"],
        }
    return out


def optimize_clutch(
    base,
    gear: int = 10,
    load: str = "full",
    throttle: float = 1.0,
    methods=DESIGN_METHODS,
    fidelity: str = "response",
    bounds_texts=(),
    seed: int = 0,
    population: int = 30,
    iterations: int = 20,
    executor=None,
    check: bool = True,
    report=None,
) -> dict:
    """Run each method on the clutch design objective; return the report (module doc)."""
    from torsion.model.params import load_mass_kg

    report = report or (lambda text: None)
    for m in methods:
        if m not in DESIGN_METHODS:
            raise CalibrationError(f"--method {m!r}: expected sa, ga, pso or all")
    if fidelity not in ("response", "nonlinear"):
        raise CalibrationError(f"--fidelity {fidelity!r}: expected response or nonlinear")
    base.gear_index(gear)
    load_kg = load_mass_kg(base, load)
    case = Case(case_name(gear, load, load_kg, throttle), gear, load, load_kg, throttle)
    peak = Observation(case.name, "amplitude", 0.0, 1.0, "clutch", PLACE, 3.0, "design")
    free = design_free(base, bounds_texts)
    model = CaseModel(case, [peak], fidelity)
    model.prepare(case_parameters(base, case))
    parallel = executor is not None and executor.workers > 1
    runs = {}
    for method in methods:
        objective = Objective(base, free, [model], executor, parallel)
        started = time.perf_counter()

        def progress(iteration, evaluations, best, z, method=method, objective=objective):
            values = objective.values(z)
            report(
                f"[{method}] iteration {iteration}: best peak {math.sqrt(best):.2f} rpm "
                f"({evaluations} evaluations); main stiffness "
                f"{free[0].to_display(values[0]):.1f} {free[0].unit}, main hysteresis "
                f"{free[1].to_display(values[1]):.1f} {free[1].unit}"
            )

        outcome = optimise(
            objective,
            method,
            seed,
            {"population": population, "iterations": iterations},
            progress=progress,
        )
        values = objective.values(outcome.z)
        runs[method] = {
            "peak_rpm": math.sqrt(outcome.cost),
            "values": values.tolist(),
            "evaluations": objective.evaluations,
            "elapsed_s": time.perf_counter() - started,
            "message": outcome.message,
            "history": [
                {
                    "iteration": h["iteration"],
                    "evaluations": h["evaluations"],
                    "peak_rpm": math.sqrt(h["cost"]),
                    "values": (np.array(h["z"]) * objective.reference).tolist(),
                }
                for h in outcome.history
            ],
        }
        report(
            f"[{method}] done: peak {runs[method]['peak_rpm']:.2f} rpm in "
            f"{objective.evaluations} evaluations ({runs[method]['elapsed_s']:.1f} s)"
        )
    best_method = min(runs, key=lambda m: runs[m]["peak_rpm"])
    best = apply(
        base, free, runs[best_method]["values"], f"torsion optimize clutch ({best_method})"
    )
    report(
        "evaluating the original and the optimised clutch"
        + (" (nonlinear run-ups)" if check else "")
    )
    before = evaluate_design(base, case, check)
    after = evaluate_design(best, case, check)
    parameters = {}
    for j, f in enumerate(free):
        v = runs[best_method]["values"][j]
        parameters[f.name] = {
            "initial": f.initial,
            "value": v,
            "unit": pretty_unit(f.si_unit),
            "bounds": [f.lower, f.upper],
            "display": {
                "unit": f.unit,
                "initial": f.to_display(f.initial),
                "value": f.to_display(v),
                "bounds": [f.to_display(f.lower), f.to_display(f.upper)],
            },
            "at_bound": math.isclose(v, f.lower, rel_tol=1e-6)
            or math.isclose(v, f.upper, rel_tol=1e-6),
        }
    return {
        "case": {"gear": gear, "load": load, "load_kg": load_kg, "throttle": throttle},
        "objective": f"3rd-order resonance peak at {PLACE} ({fidelity})",
        "fidelity": fidelity,
        "best_method": best_method,
        "parameters": parameters,
        "before": before,
        "after": after,
        "methods": runs,
        "seed": seed,
        "population": population,
        "iterations": iterations,
        "calibrated": best,
    }


def optimize_clutch_command(args) -> int:
    from torsion.model.params import load_parameters

    from torsion.fileio import write_json

    from .campaign import Reporter
    from .executor import make_executor
    from .output import write_parameters, write_table

    base = load_parameters(args.preset, args.params, args.overrides)
    try:
        gear = int(args.gear)
    except ValueError:
        raise CalibrationError(f"--gear {args.gear!r}: expected one gear number") from None
    throttle = parse_throttle(args.throttle, "--throttle")
    methods = DESIGN_METHODS if args.method == "all" else (args.method,)
    report = Reporter(args.quiet, prefix="optimize clutch")
    executor = make_executor(args.executor, args.workers)
    try:
        result = optimize_clutch(
            base,
            gear,
            args.load,
            throttle,
            methods,
            args.fidelity,
            args.bounds,
            args.seed,
            args.population,
            args.iterations or 20,
            executor,
            not args.no_check,
            report,
        )
    finally:
        executor.close()
    calibrated = result.pop("calibrated")
    print_design(result)
    if args.out:
        out = Path(args.out)
        write_json(out / "optimization.json", result)
        rows = []
        for method, run in result["methods"].items():
            for h in run["history"]:
                rows.append(
                    {
                        "method": method,
                        "iteration": h["iteration"],
                        "evaluations": h["evaluations"],
                        "peak_rpm": h["peak_rpm"],
                        "main_stiffness [Nm/deg]": h["values"][0] * math.pi / 180.0,
                        "main_hysteresis [Nm]": h["values"][1],
                    }
                )
        write_table(
            out,
            "convergence",
            rows,
            [
                "method",
                "iteration",
                "evaluations",
                "peak_rpm",
                "main_stiffness [Nm/deg]",
                "main_hysteresis [Nm]",
            ],
            parquet=False,
        )
        write_parameters(
            out / "parameters.toml",
            calibrated,
            [f"Clutch damper optimised by torsion optimize clutch ({result['best_method']})."],
            base,
        )
        print(f"wrote {out / 'optimization.json'}, convergence.csv, parameters.toml")
    return 0


def _row(label, before, after, unit, digits=2):
    def fmt(v):
        return "-" if v is None or not math.isfinite(v) else f"{v:.{digits}f}"

    change = ""
    if before and after and math.isfinite(before) and math.isfinite(after) and before:
        change = f"{100.0 * (after - before) / before:+.1f} %"
    print(f"{label:<46} {fmt(before):>10} {fmt(after):>10} {unit:<4} {change}")


def print_design(result: dict) -> None:
    b, a = result["before"], result["after"]
    print(
        f"clutch damper optimisation, gear {result['case']['gear']}, {result['case']['load']}, "
        f"throttle {result['case']['throttle']:g}: best {result['best_method']}"
    )
    for name, p in result["parameters"].items():
        d = p["display"]
        print(
            f"  {name}: {d['initial']:.1f} -> {d['value']:.1f} {d['unit']} "
            f"(bounds {d['bounds'][0]:.1f}-{d['bounds'][1]:.1f})"
            + (" at a bound" if p["at_bound"] else "")
        )
    print(f"{'':<46} {'before':>10} {'after':>10}")
    _row("clutch-mode frequency (modal)", b["modal_clutch_hz"], a["modal_clutch_hz"], "Hz")
    rb, ra = b["response"][PLACE], a["response"][PLACE]
    _row(
        "3rd-order resonance at gearbox_input (response)",
        rb["frequency_hz"],
        ra["frequency_hz"],
        "Hz",
    )
    _row("  peak amplitude", rb["peak_amplitude_rpm"], ra["peak_amplitude_rpm"], "rpm")
    if "nonlinear" in b:
        nb, na = b["nonlinear"]["peaks"][PLACE], a["nonlinear"]["peaks"][PLACE]
        _row(
            "3rd-order resonance at gearbox_input (run-up)",
            nb["frequency_hz"],
            na["frequency_hz"],
            "Hz",
        )
        _row("  peak amplitude", nb["peak_amplitude_rpm"], na["peak_amplitude_rpm"], "rpm")
        _row(
            "clutch relative speed RMS (run-up)",
            b["nonlinear"]["clutch_relative_rms_rpm"],
            a["nonlinear"]["clutch_relative_rms_rpm"],
            "rpm",
        )
    print("convergence (best peak [rpm] by evaluations):")
    for method, run in result["methods"].items():
        marks = run["history"][:: max(1, len(run["history"]) // 6)] + run["history"][-1:]
        text = ", ".join(f"{h['evaluations']}: {h['peak_rpm']:.2f}" for h in marks)
        print(f"  {method}: {text}")
