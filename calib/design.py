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
from dataclasses import dataclass, replace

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
from .targets import Case, Observation, case_name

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


@dataclass(frozen=True)
class DesignSettings:
    """What ``torsion optimize clutch`` designs for and how: the run-up's gear, load and
    throttle; the optimisers (``sa``, ``ga``, ``pso``) and their budget; the fidelity of the
    objective (``response``: the order response; ``nonlinear``: tracked run-ups); ``--bounds``
    texts; ``check``: verify the original and the optimum by nonlinear run-ups."""

    gear: int = 10
    load: str = "full"
    throttle: float = 1.0
    methods: tuple[str, ...] = DESIGN_METHODS
    fidelity: str = "response"
    bounds: tuple[str, ...] = ()
    seed: int = 0
    population: int = 30
    iterations: int = 20
    check: bool = True

    def validate(self, base) -> None:
        for m in self.methods:
            if m not in DESIGN_METHODS:
                raise CalibrationError(f"--method {m!r}: expected sa, ga, pso or all")
        if self.fidelity not in ("response", "nonlinear"):
            raise CalibrationError(f"--fidelity {self.fidelity!r}: expected response or nonlinear")
        base.gear_index(self.gear)


def optimize_clutch(base, settings: DesignSettings | None = None, executor=None, report=None):
    """Run each method on the clutch design objective; return the report (module doc)."""
    from torsion.model.params import load_mass_kg

    settings = settings or DesignSettings()
    report = report or (lambda text: None)
    settings.validate(base)
    load_kg = load_mass_kg(base, settings.load)
    gear, load, throttle = settings.gear, settings.load, settings.throttle
    case = Case(case_name(gear, load, load_kg, throttle), gear, load, load_kg, throttle)
    peak = Observation(case.name, "amplitude", 0.0, 1.0, "clutch", PLACE, 3.0, "design")
    free = design_free(base, settings.bounds)
    model = CaseModel(case, [peak], settings.fidelity)
    model.prepare(case_parameters(base, case))
    parallel = executor is not None and executor.workers > 1
    runs = {
        method: _optimise_one(base, free, model, method, settings, executor, parallel, report)
        for method in settings.methods
    }
    best_method = min(runs, key=lambda m: runs[m]["peak_rpm"])
    best = apply(
        base, free, runs[best_method]["values"], f"torsion optimize clutch ({best_method})"
    )
    report(
        "evaluating the original and the optimised clutch"
        + (" (nonlinear run-ups)" if settings.check else "")
    )
    return {
        "case": {"gear": gear, "load": load, "load_kg": load_kg, "throttle": throttle},
        "objective": f"3rd-order resonance peak at {PLACE} ({settings.fidelity})",
        "fidelity": settings.fidelity,
        "best_method": best_method,
        "parameters": _design_parameters(free, runs[best_method]["values"]),
        "before": evaluate_design(base, case, settings.check),
        "after": evaluate_design(best, case, settings.check),
        "methods": runs,
        "seed": settings.seed,
        "population": settings.population,
        "iterations": settings.iterations,
        "calibrated": best,
    }


def _optimise_one(base, free, model, method, settings, executor, parallel, report) -> dict:
    """One optimiser on the design objective: its best peak, values and convergence."""
    objective = Objective(base, free, [model], executor, parallel)
    started = time.perf_counter()

    def progress(iteration, evaluations, best, z):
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
        settings.seed,
        {"population": settings.population, "iterations": settings.iterations},
        progress=progress,
    )
    run = {
        "peak_rpm": math.sqrt(outcome.cost),
        "values": objective.values(outcome.z).tolist(),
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
        f"[{method}] done: peak {run['peak_rpm']:.2f} rpm in "
        f"{objective.evaluations} evaluations ({run['elapsed_s']:.1f} s)"
    )
    return run


def _design_parameters(free, values) -> dict:
    out = {}
    for f, v in zip(free, values, strict=True):
        out[f.name] = {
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
    return out
