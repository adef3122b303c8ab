"""Clutch design ranked by the verified run-up (the study's section "Optimization example").

**Objective.** The study judges a design by its WOT run-up: the gearbox-input 3rd-order peak
and the clutch relative-speed RMS. So does this: every design value reported is a tracked
nonlinear run-up (:mod:`calib.design_objective`), in every design case (gear, load, throttle;
``worst`` or ``weighted``) and for every truck (the nominal one, or a fleet drawn from the
priors, ``mean`` or ``p90``: :mod:`calib.design_fleet`). The linear model at a fixed mean torque
is no surrogate for it: a soft damper sits on its spacer-pin stop at 2000 N m, where the linear
clutch mode is 160 Hz and the order response 0.8 rpm while the run-up (whose torque rises
along the run) peaks at 58 rpm; and a tracked run-up of the preset costs about 0.8 s, the order
response about as much. The surrogate is therefore an emulator of the nonlinear runs
themselves: Gaussian processes (:mod:`calib.design_gp`) of log peak, log RMS and the stop and
slip margins over the design variables, fitted to the runs made so far.

**Search** (surrogate corrected by nonlinear runs). A Latin hypercube of ``initial`` designs and
the original are simulated. Each round the study's optimisers (``sa``, ``ga``, ``pso``, the
study's populations) minimise the emulated penalised objective: the peak where every margin
(emulated, plus one sd) is <= 0, else the largest simulated peak plus ``peak × (1 + 10 Σ
max(0, margin))`` (the capacity margin in closed form). Their best (the exploit candidate) and
the minimum of a lower confidence bound (exploration, ``exp(mean − 2 sd)`` of log peak) are
simulated, added and the emulators refitted. It stops when the exploit candidate's emulated
value agrees with its simulated one within ``tolerance`` (5 %) and improves on the best
simulated design by less than that, or after ``rounds`` rounds.

**Reported best.** The best *simulated* feasible design: its value is always the nonlinear one.
Its surrogate value is the final emulator's leave-one-out prediction there (fitted to every
other simulated design; the prediction made before it was simulated is kept beside it); if the
two differ by more than
``tolerance`` the result is marked unverified with a warning, as it is when no simulated design
is feasible.

**Trade-offs.** ``pareto`` more candidates minimise ``t · peak / peak₀ + (1 − t) · RMS / RMS₀``
on the emulators (t from 0 to 1); simulated, they and every other feasible simulated design give
the Pareto front of peak against RMS (with each point's damper twist).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from .design_defaults import (
    AGGREGATES,
    CONSTRAINT_KAPPA,
    CONSTRAINT_NUGGET,
    CONSTRAINTS,
    DEFAULT_FACTORS,
    DESIGN_KEYS,
    DESIGN_METHODS,
    END_RPM,
    EXPLORE_KAPPA,
    ITERATIONS,
    PARETO,
    PENALTY,
    PLAUSIBLE_MIN,
    PLAUSIBLE_SD,
    POPULATION,
    ROUNDS,
    STATISTICS,
    TOLERANCE,
)
from .design_objective import (
    PLACE,
    aggregate,
    capacity_margin,
    design_task,
    violation,
)
from .errors import CalibrationError
from .free import apply, apply_bounds, parse_free, pretty_unit


def default_bounds(p, key: str) -> tuple[float, float]:
    """A design variable's default range: the study's factors, else ± PLAUSIBLE_SD prior sd
    (at least ± PLAUSIBLE_MIN) about the initial value, never through zero."""
    value = float(np.mean(p.value))
    if key in DEFAULT_FACTORS:
        lo, hi = DEFAULT_FACTORS[key]
    else:
        sd = p.sd if math.isfinite(p.sd) else 0.0
        half = max(PLAUSIBLE_SD * sd, PLAUSIBLE_MIN)
        lo, hi = max(1.0 - half, 0.05), 1.0 + half
    a, b = value * lo, value * hi
    return (min(a, b), max(a, b)) if value else (-1.0, 1.0)


def design_free(base, vary=(), bounds=()):
    """The design variables: ``vary`` texts (``KEY`` or ``KEY=LO:HI UNIT``; default the study's
    two) with their default ranges, then every ``KEY=LO:HI UNIT`` of ``vary`` and ``bounds``."""
    names = [t.split("=", 1)[0].strip() for t in vary] or list(DESIGN_KEYS)
    free = parse_free([",".join(names)], base)
    out = []
    for f in free:
        if f.kind == "scale":
            out.append(f)
            continue
        lo, hi = default_bounds(base.parameter(f.keys[0]), f.keys[0])
        if f.index is not None:
            scale = f.initial / float(np.mean(base.value(f.keys[0])))
            lo, hi = lo * scale, hi * scale
        out.append(replace(f, lower=lo, upper=hi))
    texts = [t for t in (*vary, *bounds) if "=" in t]
    return apply_bounds(out, texts)


@dataclass(frozen=True)
class DesignSettings:
    """What ``torsion optimize clutch`` designs for and how (module doc). ``cases``: (gear,
    load, throttle, weight) of each run-up; ``vary``/``bounds``: the variables' texts;
    ``fleet``: trucks drawn from the priors (0: the nominal truck only)."""

    cases: tuple[tuple[int, str, float, float], ...] = ((10, "full", 1.0, 1.0),)
    aggregate: str = "worst"
    vary: tuple[str, ...] = ()
    bounds: tuple[str, ...] = ()
    constraints: tuple[str, ...] = CONSTRAINTS
    fleet: int = 0
    statistic: str = "mean"
    methods: tuple[str, ...] = DESIGN_METHODS
    seed: int = 0
    population: int = POPULATION
    iterations: int = ITERATIONS
    initial: int = 0  # Latin-hypercube designs (0: 4 per variable + 4)
    rounds: int = ROUNDS
    tolerance: float = TOLERANCE
    end_rpm: float = END_RPM
    pareto: int = PARETO

    def validate(self, base) -> None:
        for m in self.methods:
            if m not in DESIGN_METHODS:
                raise CalibrationError(f"--method {m!r}: expected sa, ga, pso or all")
        if self.aggregate not in AGGREGATES:
            raise CalibrationError(f"--aggregate {self.aggregate!r}: expected worst or weighted")
        if self.statistic not in STATISTICS:
            raise CalibrationError(f"--fleet-statistic {self.statistic!r}: expected mean or p90")
        for c in self.constraints:
            if c not in CONSTRAINTS:
                raise CalibrationError(
                    f"--constraints {c!r}: expected some of {', '.join(CONSTRAINTS)} or none"
                )
        if not self.cases:
            raise CalibrationError("--case: no design case")
        for gear, _, throttle, weight in self.cases:
            base.gear_index(gear)
            if not (0 < throttle <= 1) or not weight > 0:
                raise CalibrationError(f"--case {gear}: throttle in (0, 1], weight > 0")
        if self.end_rpm <= 800:
            raise CalibrationError(f"--end-rpm {self.end_rpm:g}: expected > 800 rpm")
        if not 0 < self.tolerance < 1:
            raise CalibrationError(f"--tolerance {self.tolerance:g}: expected in (0, 1)")


def design_cases(base, settings: DesignSettings) -> list:
    from torsion.model.params import load_mass_kg

    from .targets import Case, case_name

    out = []
    for gear, load, throttle, _ in settings.cases:
        kg = load_mass_kg(base, load)
        out.append(Case(case_name(gear, load, kg, throttle), gear, load, kg, throttle))
    return out


@dataclass
class DesignProblem:
    """The designs' evaluation: variables, cases, trucks, and the points simulated so far."""

    base: object
    free: list
    cases: list
    trucks: list  # truck factor dictionaries ({} = the nominal truck)
    settings: DesignSettings
    executor: object
    points: list = field(default_factory=list)
    runs: int = 0
    # the emulated margins' allowance in sd: doubled (to 8) whenever a candidate emulated
    # feasible is simulated infeasible, so that the search stops probing past the boundary
    constraint_kappa: float = CONSTRAINT_KAPPA

    @property
    def lower(self) -> np.ndarray:
        return np.array([f.lower for f in self.free])

    @property
    def upper(self) -> np.ndarray:
        return np.array([f.upper for f in self.free])

    def values(self, u) -> np.ndarray:
        return self.lower + np.clip(np.asarray(u, float), 0.0, 1.0) * (self.upper - self.lower)

    def unit(self, values) -> np.ndarray:
        span = np.where(self.upper > self.lower, self.upper - self.lower, 1.0)
        return np.clip((np.asarray(values, float) - self.lower) / span, 0.0, 1.0)

    def capacity(self, values) -> float:
        if "capacity" not in self.settings.constraints:
            return -1.0
        return capacity_margin(apply(self.base, self.free, values, "design"))

    def figures(self, values_list) -> list[dict]:
        """Simulate designs (one task per case and truck, all on the executor at once)."""
        s = self.settings
        tasks = [
            (self.base, self.free, list(v), truck, case, s.end_rpm)
            for v in values_list
            for case in self.cases
            for truck in self.trucks
        ]
        results = self.executor.map(design_task, tasks) if tasks else []
        self.runs += len(tasks)
        per = len(self.cases) * len(self.trucks)
        weights = [c[3] for c in s.cases]
        return [
            aggregate(
                results[i * per : (i + 1) * per],
                len(self.trucks),
                weights,
                s.aggregate,
                s.statistic,
                self.capacity(v),
            )
            for i, v in enumerate(values_list)
        ]

    def score(self, fig: dict, weight: float = 1.0, reference=None) -> float:
        """Penalised objective (module doc): the value where feasible; else worse than every
        simulated design, ``worst + value (1 + PENALTY violation)``, so that the search goes
        to the constraint's boundary however small the violation (a damper on its stop
        twists only 0.5 % past the stop angle)."""
        value = _blend(fig["peak"], fig["rms"], weight, reference)
        if not math.isfinite(value):
            return math.inf
        excess = violation(fig, self.settings.constraints)
        if excess <= 0:
            return value
        worst = _blend(self.worst[0], self.worst[1], weight, reference)
        return worst + value * (1.0 + PENALTY * excess)

    @property
    def worst(self) -> tuple[float, float]:
        """The largest simulated peak and RMS so far."""
        peaks = [p["figures"]["peak"] for p in self.points]
        rms = [p["figures"]["rms"] for p in self.points]
        peaks = [v for v in peaks if math.isfinite(v)] or [1.0]
        rms = [v for v in rms if math.isfinite(v)] or [1.0]
        return max(peaks), max(rms)

    def simulate(self, us, source: str, round_: int, predicted=None) -> list[dict]:
        values_list = [self.values(u) for u in us]
        figs = self.figures(values_list)
        new = []
        for j, (u, v, fig) in enumerate(zip(us, values_list, figs, strict=True)):
            point = {
                "u": np.asarray(u, float).tolist(),
                "values": v.tolist(),
                "figures": fig,
                "source": source,
                "round": round_,
                "predicted": None if predicted is None else predicted[j],
                "feasible": violation(fig, self.settings.constraints) == 0.0,
            }
            self.points.append(point)
            new.append(point)
        for p in self.points:  # the worst simulated design moves the infeasible scores
            p["score"] = self.score(p["figures"])
        return new


def _blend(peak, rms, weight, reference) -> float:
    if weight >= 1.0 or reference is None:
        return peak
    return weight * peak / reference[0] + (1.0 - weight) * rms / reference[1]


class Surrogate:
    """The emulators of a problem's simulated points (module doc)."""

    def __init__(self, problem: DesignProblem):
        from .design_gp import GaussianProcess

        self.problem = problem
        good = [p for p in problem.points if np.isfinite(p["figures"]["peak"])]
        good = [p for p in good if np.isfinite(p["figures"]["rms"])]
        self.points = good
        x = np.array([p["u"] for p in good])
        self.models = {}
        for name in ("peak", "rms"):
            y = np.log([p["figures"][name] for p in good])
            self.models[name] = GaussianProcess(problem.settings.seed).fit(x, y)
        for name in ("stop", "slip"):
            if name in problem.settings.constraints:
                y = np.array([p["figures"][name] for p in good])
                y = np.clip(y, -1.0, 1.0)
                gp = GaussianProcess(problem.settings.seed, nugget_max=CONSTRAINT_NUGGET)
                self.models[name] = gp.fit(x, y)

    def predict(self, u, kappa: float = 0.0) -> dict:
        out = {}
        for name, gp in self.models.items():
            mean, sd = gp.predict(u)
            if name in ("peak", "rms"):
                out[name] = float(np.exp(mean[0] - (kappa * sd[0] if name == "peak" else 0.0)))
                out[name + "_sd"] = float(sd[0])
            else:  # a margin, with a confidence allowance
                out[name] = float(mean[0] + self.problem.constraint_kappa * sd[0])
        out["capacity"] = self.problem.capacity(self.problem.values(u))
        return out

    def score(self, u, kappa=0.0, weight=1.0, reference=None) -> float:
        return self.problem.score(self.predict(u, kappa), weight, reference)

    def loo_peak(self, point) -> float:
        """The emulated peak at a simulated point, without that point (leave-one-out)."""
        for i, p in enumerate(self.points):
            if p is point:
                return float(np.exp(self.models["peak"].loo()[i]))
        return math.nan


def _minimise(problem, surrogate, method, settings, kappa=0.0, weight=1.0, reference=None):
    """The surrogate's minimum by one of the study's optimisers (unit-cube coordinates)."""
    from .objective import FunctionObjective
    from .optimizers import optimise

    d = len(problem.free)
    start = problem.unit([f.initial for f in problem.free]) + 1.0  # keep z away from 0

    def predict(u):
        return np.array([surrogate.score(np.asarray(u) - 1.0, kappa, weight, reference)])

    obj = FunctionObjective(predict, [0.0], [1.0], start, np.ones(d), 2.0 * np.ones(d))
    options = {"population": settings.population, "iterations": settings.iterations}
    outcome = optimise(obj, method, settings.seed, options)
    u = obj.values(outcome.z) - 1.0
    return np.clip(u, 0.0, 1.0), float(predict(u + 1.0)[0])


def _fresh(problem, u, within=1e-3) -> bool:
    return all(np.max(np.abs(np.asarray(p["u"]) - u)) > within for p in problem.points)


def search(problem: DesignProblem, report) -> dict:
    """The surrogate-corrected search (module doc); returns its rounds."""
    from scipy.stats import qmc

    s = problem.settings
    d = len(problem.free)
    n0 = s.initial or 4 * d + 4
    start = problem.unit([f.initial for f in problem.free])
    lhs = qmc.LatinHypercube(d=d, seed=s.seed).random(n0)
    report(f"simulating the original and {n0} designs of a Latin hypercube")
    problem.simulate([start], "original", 0)
    problem.simulate(list(lhs), "initial", 0)
    rounds = []
    for k in range(1, s.rounds + 1):
        surrogate = Surrogate(problem)
        found = {m: _minimise(problem, surrogate, m, s) for m in s.methods}
        method = min(found, key=lambda m: found[m][1])
        exploit, predicted = found[method]
        explore, _ = _minimise(problem, surrogate, "pso", s, kappa=EXPLORE_KAPPA)
        best_before = min(p["score"] for p in problem.points)
        batch, preds = [], []
        if _fresh(problem, exploit):
            batch.append(exploit)
            preds.append(surrogate.predict(exploit))
        if _fresh(problem, explore, 0.02) and np.max(np.abs(explore - exploit)) > 0.02:
            batch.append(explore)
            preds.append(surrogate.predict(explore))
        new = problem.simulate(batch, "candidate", k, preds) if batch else []
        if batch and batch[0] is exploit:
            score = new[0]["score"]
            if not new[0]["feasible"] and violation(preds[0], s.constraints) == 0:
                problem.constraint_kappa = min(2.0 * problem.constraint_kappa, 8.0)
        else:  # the exploit candidate was simulated before: its emulated value is a fit value
            near = min(problem.points, key=lambda p: np.max(np.abs(np.asarray(p["u"]) - exploit)))
            score = near["score"]
        gap = abs(predicted - score) / score if math.isfinite(score) and score > 0 else math.inf
        rounds.append(
            {
                "round": k,
                "method": method,
                "surrogate": {m: found[m][1] for m in found},
                "candidate": problem.values(exploit).tolist(),
                "predicted": predicted,
                "simulated": score,
                "disagreement": gap,
                "simulations": len(batch),
            }
        )
        report(
            f"[round {k}] {method}: emulated {predicted:.2f}, simulated {score:.2f} "
            f"(differ {100 * gap:.1f} %); best simulated {min(best_before, score):.2f} rpm"
        )
        if gap <= s.tolerance and score >= best_before * (1 - s.tolerance):
            break
    converged = bool(rounds) and rounds[-1]["disagreement"] <= s.tolerance
    return {"rounds": rounds, "converged": converged}


def pareto_front(problem: DesignProblem, report) -> list[dict]:
    """Peak against clutch RMS (module doc): the non-dominated feasible simulated designs."""
    s = problem.settings
    original = problem.points[0]["figures"]
    reference = (original["peak"], original["rms"])
    if s.pareto > 0:
        surrogate = Surrogate(problem)
        batch = []
        for t in np.linspace(0.0, 1.0, s.pareto + 1)[:-1]:
            u, _ = _minimise(problem, surrogate, "pso", s, weight=float(t), reference=reference)
            if _fresh(problem, u) and all(np.max(np.abs(u - b)) > 1e-3 for b in batch):
                batch.append(u)
        known = s.pareto - len(batch)
        report(
            f"simulating {len(batch)} trade-off designs (peak against clutch RMS)"
            + (f"; {known} of the {s.pareto} fall on designs already simulated" if known else "")
        )
        problem.simulate(batch, "pareto", -1, [None] * len(batch))
    feasible = [p for p in problem.points if p["feasible"] and np.isfinite(p["figures"]["rms"])]
    front = []
    for p in feasible:
        f = p["figures"]
        dominated = any(
            q["figures"]["peak"] <= f["peak"]
            and q["figures"]["rms"] <= f["rms"]
            and (q["figures"]["peak"] < f["peak"] or q["figures"]["rms"] < f["rms"])
            for q in feasible
        )
        if not dominated:
            front.append(p)
    return sorted(front, key=lambda p: p["figures"]["peak"])


def _verify(problem: DesignProblem, best: dict) -> dict:
    """The best design's surrogate value against its simulated one (module doc)."""
    s = problem.settings
    emulated = Surrogate(problem).loo_peak(best)
    simulated = best["figures"]["peak"]
    gap = abs(emulated - simulated) / simulated if simulated > 0 else math.inf
    before = best["predicted"]["peak"] if best["predicted"] is not None else None
    return {
        "surrogate_peak_rpm": emulated,
        "surrogate": "leave-one-out emulator (fitted to every other simulated design)",
        "predicted_before_simulation_rpm": before,
        "nonlinear_peak_rpm": simulated,
        "disagreement": gap,
        "tolerance": s.tolerance,
        "verified": bool(gap <= s.tolerance),
    }


def optimize_clutch(base, settings: DesignSettings | None = None, executor=None, report=None):
    """The clutch design (module doc): the report dictionary (``calibrated``: the best set)."""
    from .design_fleet import draw_fleet
    from .executor import SerialExecutor

    settings = settings or DesignSettings()
    report = report or (lambda text: None)
    executor = executor or SerialExecutor()
    settings.validate(base)
    started = time.perf_counter()
    free = design_free(base, settings.vary, settings.bounds)
    trucks = draw_fleet(base, settings.fleet, settings.seed) if settings.fleet else [{}]
    problem = DesignProblem(base, free, design_cases(base, settings), trucks, settings, executor)
    rounds = search(problem, report)
    front = pareto_front(problem, report)
    original = problem.points[0]
    feasible = [p for p in problem.points if p["feasible"]]
    warnings = []
    if not original["feasible"]:
        warnings.append("the original design violates a constraint (" + _violated(original) + ")")
    if feasible:
        best = min(feasible, key=lambda p: p["figures"]["peak"])
    else:
        best = min(problem.points, key=lambda p: p["score"])
        warnings.append("no simulated design meets the constraints; the least violating shown")
    verification = _verify(problem, best)
    if not verification["verified"]:
        warnings.append(
            f"unverified: the surrogate's peak {verification['surrogate_peak_rpm']:.2f} rpm and "
            f"the nonlinear run-up's {verification['nonlinear_peak_rpm']:.2f} rpm differ by "
            f"{100 * verification['disagreement']:.1f} % (> {100 * settings.tolerance:g} %)"
        )
    calibrated = apply(base, free, best["values"], "torsion optimize clutch")
    return {
        "cases": [
            {
                "name": c.name,
                "gear": c.gear,
                "load": c.load,
                "load_kg": c.load_kg,
                "throttle": c.throttle,
                "weight": w[3],
            }
            for c, w in zip(problem.cases, settings.cases, strict=True)
        ],
        "objective": f"3rd-order peak at {PLACE} of the tracked nonlinear run-up"
        + (f" ({settings.aggregate} case)" if len(settings.cases) > 1 else "")
        + (f", {settings.statistic} of {settings.fleet} trucks" if settings.fleet else ""),
        "run_up_rpm": [problem.cases[0].start_rpm, settings.end_rpm],
        "constraints": list(settings.constraints),
        "parameters": _design_parameters(free, best["values"]),
        "before": _summary(base, problem, original),
        "after": _summary(calibrated, problem, best),
        "verification": verification,
        "warnings": warnings,
        "search": rounds,
        "pareto": [_front_row(problem, p) for p in front],
        "points": [_point_row(problem, p) for p in problem.points],
        "fleet": (
            {"trucks": settings.fleet, "statistic": settings.statistic} if settings.fleet else None
        ),
        "simulations": problem.runs,
        "elapsed_s": time.perf_counter() - started,
        "seed": settings.seed,
        "calibrated": calibrated,
        "problem": problem,
    }


def evaluate_designs(problem: DesignProblem, values_list) -> list[dict]:
    """Figures of more designs in the problem's cases and trucks (not added to its points)."""
    return problem.figures([np.asarray(v, float) for v in values_list])


def _violated(point) -> str:
    fig = point["figures"]
    return ", ".join(f"{c} {fig[c]:+.3f}" for c in CONSTRAINTS if fig.get(c, 0) > 0) or "-"


def _summary(params, problem, point) -> dict:
    from .predict import case_parameters, modal_frequencies

    case = problem.cases[0]
    try:
        clutch_hz, _ = modal_frequencies(case_parameters(params, case), case)
    except (ValueError, np.linalg.LinAlgError):
        clutch_hz = math.nan
    fig = point["figures"]
    return {
        "modal_clutch_hz": clutch_hz,
        "peak_rpm": fig["peak"],
        "frequency_hz": fig["frequency"],
        "critical_rpm": fig["critical"],
        "clutch_relative_rms_rpm": fig["rms"],
        "damper_twist_deg": fig["twist"],
        "margins": {c: fig[c] for c in CONSTRAINTS},
        "feasible": point["feasible"],
        "fleet_peaks_rpm": fig["fleet_peaks"],
    }


def _display(problem, values) -> list[float]:
    return [f.to_display(v) for f, v in zip(problem.free, values, strict=True)]


def _point_row(problem, p) -> dict:
    f = p["figures"]
    return {
        "source": p["source"],
        "round": p["round"],
        "values": p["values"],
        "display": _display(problem, p["values"]),
        "peak_rpm": f["peak"],
        "clutch_relative_rms_rpm": f["rms"],
        "damper_twist_deg": f["twist"],
        "margins": {c: f[c] for c in CONSTRAINTS},
        "feasible": p["feasible"],
        "predicted_peak_rpm": None if p["predicted"] is None else p["predicted"]["peak"],
    }


def _front_row(problem, p) -> dict:
    f = p["figures"]
    return {
        "display": _display(problem, p["values"]),
        "peak_rpm": f["peak"],
        "clutch_relative_rms_rpm": f["rms"],
        "damper_twist_deg": f["twist"],
    }


def _design_parameters(free, values) -> dict:
    out = {}
    for f, v in zip(free, values, strict=True):
        span = f.upper - f.lower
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
            "at_bound": bool(min(v - f.lower, f.upper - v) <= 0.01 * span),
        }
    return out


def peak_map(problem: DesignProblem, n: int = 7) -> dict:
    """The simulated peak (and margins) on an n × n grid of the first two design variables
    (the others at their best), to show whether a bound or the mechanism limits the cut."""
    if len(problem.free) < 2:
        raise CalibrationError("--map: needs two design variables")
    best = min(problem.points, key=lambda p: p["score"])["values"]
    axes = [np.linspace(f.lower, f.upper, n) for f in problem.free[:2]]
    values = []
    for b in axes[1]:
        for a in axes[0]:
            v = np.array(best, dtype=float)
            v[0], v[1] = a, b
            values.append(v)
    figs = problem.figures(values)

    def grid(name):
        return np.array([f[name] for f in figs], dtype=float).reshape(n, n).tolist()

    return {
        "names": [f.name for f in problem.free[:2]],
        "units": [f.unit for f in problem.free[:2]],
        "x": [problem.free[0].to_display(v) for v in axes[0]],
        "y": [problem.free[1].to_display(v) for v in axes[1]],
        **{name: grid(name) for name in ("peak", "rms", "twist", *CONSTRAINTS)},
    }
