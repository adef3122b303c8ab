"""Nuisance parameters: what the calibration does not free, and what their priors cost it.

A real truck differs from the preset in every parameter, not only in the ones a calibration
frees. Every parameter carries a prior (``sd`` and ``sd_basis`` in the parameter set; ``torsion
params`` shows them). Those the calibration does not free are *nuisance parameters*: their
uncertainty is propagated into the fitted parameters' uncertainty and into the predictions.

The propagation is linearised (a consider covariance, marginalised as in generalised least
squares):

- each nuisance parameter ``k`` moves every prediction by ``d_k`` when it moves by one standard
  deviation (a forward difference of one sd, so a parameter whose effect is not linear is read
  at the size it has; ``noise_columns``). The linear model gives ``d_k`` for everything it
  contains; the parameters it does not see (the clutch's friction, the damper's stage angles,
  backlash, the engine's full-load torque and charge lag, driving resistance) are simulated like
  the measurement (nonlinear like-for-like predictions, one task per parameter and case, on the
  calibration's executor);
- the data covariance is then ``C = diag(sigma²) + D Dᵀ``: targets of several cases that one
  unfreed parameter moves together are correlated, and the fit is a generalised least-squares
  fit with residuals whitened by ``C`` (:meth:`calib.objective.BaseObjective.set_noise`);
- the fitted parameters' covariance ``(Jᵀ C⁻¹ J)⁻¹`` splits exactly into a measurement part
  (the targets' sigmas) and a model part (the nuisance parameters), :func:`split_covariance`.

A nuisance parameter that moves no prediction by more than ``MIN_EFFECT`` of its target's sigma
is left out of ``D`` (it costs nothing) and listed as such.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from .errors import CalibrationError
from .free import FreeParameter

MIN_EFFECT = 0.02  # a nuisance column below this many target sigmas everywhere is dropped
LINEAR_ZERO = 1e-9  # a linear-model effect below this (relative) is "not seen by it"


@dataclass(frozen=True)
class Nuisance:
    """One unfreed parameter: its key, relative prior sd and basis, and how its effect is
    computed (``linear``: the linear model; ``nonlinear``: like-for-like simulations)."""

    key: str
    sd: float
    basis: str
    method: str = "linear"

    def as_free(self) -> FreeParameter:
        """The parameter as a common factor (1 at its value), to move it by one sd."""
        return FreeParameter(
            self.key, (self.key,), "scale", 1.0, "", "", 0.0, 10.0, meaning=f"nuisance {self.key}"
        )


@dataclass(frozen=True)
class Point:
    """Where the nuisance effects are read: the parameter set, the free parameters and their
    values (one per free parameter, in its own unit)."""

    base: object
    free: list
    values: tuple

    @classmethod
    def at(cls, base, free, values) -> Point:
        return cls(base, list(free), tuple(float(v) for v in values))


def sets_keys(free: list[FreeParameter]) -> set[str]:
    return {k for f in free for k in f.keys}


# set per case from the load (full_mass / empty_mass carry the mass's prior)
PER_CASE_KEYS = ("vehicle.mass",)


def nuisance_parameters(base, free: list[FreeParameter]) -> tuple[list[Nuisance], list[str]]:
    """Every parameter of ``base`` with a prior sd > 0 that no free parameter sets, and the
    keys without a stated prior (warned about: they are taken as exact)."""
    taken = sets_keys(free)
    out, unstated = [], []
    for p in base:
        if p.key in taken or p.key in PER_CASE_KEYS:
            continue
        if not math.isfinite(p.sd):
            unstated.append(p.key)
            continue
        if p.sd > 0:
            out.append(Nuisance(p.key, float(p.sd), p.sd_basis))
    return out, unstated


def with_prior_overrides(base, texts) -> tuple[object, list[str]]:
    """``--prior KEY=MEAN±SD [UNIT]`` for parameters that are not free: the value becomes MEAN
    and its sd SD (a percentage or a quantity). Returns the new base and the texts not about a
    parameter key (those name free parameters)."""
    from .free import _PRIOR

    rest, values = [], {}
    for text in texts or ():
        name, _, spec = (s.strip() for s in str(text).partition("="))
        key = name.split("[", 1)[0]
        if key not in base:
            rest.append(text)
            continue
        match = _PRIOR.match(spec)
        if not match:
            raise CalibrationError(
                f"--prior {text!r}: expected MEAN±SD [UNIT] (or MEAN+-SD), e.g. 379±20 Nm/deg"
            )
        p = base.parameter(key)
        unit = match.group("unit") or p.unit
        mean, sd = float(match.group("mean")), float(match.group("sd"))
        relative = sd / 100.0 if match.group("pct") else abs(sd / mean) if mean else math.inf
        if not (math.isfinite(relative) and relative >= 0):
            raise CalibrationError(f"--prior {text!r}: need a finite sd and a non-zero mean")
        raw = f"{mean!r} {unit}".strip() if unit else mean
        entry = {"value": raw, "sd": f"{100 * relative!r} %"}
        if isinstance(p.value, np.ndarray):
            raise CalibrationError(
                f"--prior {text!r}: {key} is a list; give its spread in a parameter file "
                '(sd = "5 %") or free it as a factor'
            )
        values[key] = entry
    if values:
        base = base.with_values(values, "option --prior")
    return base, rest


def _shift(nuisance: Nuisance) -> tuple[FreeParameter, float]:
    return nuisance.as_free(), 1.0 + nuisance.sd


def noise_columns(
    point: Point, models, nuisances, executor, *, nonlinear: bool, report=None, runs=None
):
    """Per case model, the one-sd effect of every nuisance parameter on its predictions
    (observations × nuisances), and the nuisances as used (the method of each decided: a
    parameter the fidelity's own predictions do not see is simulated when ``nonlinear``).

    ``point``: where the effects are read (:class:`Point`); ``runs``: the calibration's
    :class:`calib.schedule.CorrectionRuns` (see :func:`simulated_columns`)."""
    from .predict import evaluate_task

    base, free, values = point.base, point.free, list(point.values)
    # the fidelity's own predictions (the linear model's for the corrected surrogate: about a
    # millisecond a case, cheaper here than shipped to a worker; the nonlinear fidelity's on
    # the executor)
    if any(m.fidelity == "nonlinear" for m in models):
        reference = executor.map(evaluate_task, [(base, free, values, m) for m in models])
        shifted = []
        for nu in nuisances:
            f, factor = _shift(nu)
            calls = [(base, [*free, f], [*values, factor], m) for m in models]
            shifted.append(executor.map(evaluate_task, calls))
    else:
        # one task per parameter (all its cases: a few tens of milliseconds each, most of it
        # the engine's order torques when an engine parameter moves), spread over the workers
        spread = getattr(executor, "workers", 1) > 1 or getattr(executor, "kind", "") == "serial"
        run = executor.map if spread else _serial_map  # the serial executor times its tasks
        results = run(
            linear_columns_task,
            [(base, free, values, models, None)]
            + [(base, free, values, models, nu) for nu in nuisances],
        )
        reference, shifted = results[0], results[1:]
    columns = [
        np.column_stack([np.asarray(s[i]) - np.asarray(reference[i]) for s in shifted])
        if nuisances
        else np.zeros((len(m.observations), 0))
        for i, m in enumerate(models)
    ]
    used = list(nuisances)
    if nonlinear and nuisances:
        unseen = _unseen(columns, reference, len(nuisances))
        if unseen:
            simulated = simulated_columns(
                point, models, [nuisances[j] for j in unseen], executor, report, runs
            )
            for j, column in simulated.items():
                for i in range(len(models)):
                    columns[i][:, unseen[j]] = column[i]
                nu = nuisances[unseen[j]]
                used[unseen[j]] = Nuisance(nu.key, nu.sd, nu.basis, "nonlinear")
    for c in columns:
        c[~np.isfinite(c)] = 0.0
    return columns, used


def linear_columns_task(task) -> list[np.ndarray]:
    """Worker entry: every case's predictions with nuisance ``nu`` moved by one sd (``None``:
    at its value), ``(base, free, values, models, nu)``."""
    from .predict import evaluate_task

    base, free, values, models, nu = task
    if nu is None:
        return [evaluate_task((base, free, values, m)) for m in models]
    f, factor = _shift(nu)
    return [evaluate_task((base, [*free, f], [*values, factor], m)) for m in models]


def _serial_map(fn, items) -> list:
    return [fn(item) for item in items]


def _unseen(columns, reference, count: int) -> list[int]:
    """The nuisance columns the fidelity's own predictions leave at zero everywhere."""
    scale = [np.maximum(np.abs(np.asarray(r, dtype=float)), 1e-300) for r in reference]
    return [
        j
        for j in range(count)
        if all(
            np.all(~np.isfinite(c[:, j]) | (np.abs(c[:, j]) <= LINEAR_ZERO * s))
            for c, s in zip(columns, scale, strict=True)
        )
    ]


def representatives(models) -> list[int]:
    """The cases a screen of simulated nuisance effects runs on: the run-up with the most
    targets and the first tip-in (a parameter that moves neither is not simulated further)."""
    run_ups = [i for i, m in enumerate(models) if m.case.kind != "tip_in"]
    tip_ins = [i for i, m in enumerate(models) if m.case.kind == "tip_in"]
    out = []
    if run_ups:
        out.append(max(run_ups, key=lambda i: len(models[i].observations)))
    if tip_ins:
        out.append(tip_ins[0])
    return out


def simulated_columns(point: Point, models, nuisances, executor, report=None, memo=None) -> dict:
    """One-sd effects of ``nuisances`` by like-for-like nonlinear predictions at ``point``
    (:class:`Point`): ``{index in nuisances: [column per model]}``. Screened first on
    :func:`representatives` (half the ``MIN_EFFECT`` there, else the effect is taken as nil
    everywhere), then run on the other cases for those that pass; every batch of runs goes to
    the executor at once, longest first. ``memo``: the calibration's
    :class:`calib.schedule.CorrectionRuns`, shared with the corrected surrogate's outer loop:
    the first batch then holds every case's run at ``values`` (the outer loop's first iterate,
    simulated once for both)."""
    from .schedule import CorrectionRuns

    base, free, values = point.base, point.free, list(point.values)
    shared = memo is not None
    memo = memo if shared else CorrectionRuns(executor, base)

    def runs(pairs):
        calls = []
        for j, i in pairs:
            if j is None:
                calls.append((free, values, models[i]))
            else:
                f, factor = _shift(nuisances[j])
                calls.append(([*free, f], [*values, factor], models[i]))
        results = memo.run(calls)
        return {pair: np.asarray(r[0], dtype=float) for pair, r in zip(pairs, results, strict=True)}

    screen = representatives(models) if len(models) > 2 else list(range(len(models)))
    rest = [i for i in range(len(models)) if i not in screen]
    if report:
        names = ", ".join(n.key for n in nuisances)
        report(
            f"nuisance: {len(nuisances)} parameter(s) the linear model does not see ({names}): "
            f"screened on {len(screen)} case(s) by {len(nuisances) * len(screen)} simulation(s) "
            f"on {executor.describe()}"
            + (f" (with the {len(rest)} other cases' runs at the start)" if shared and rest else "")
        )
    first = runs(
        [(None, i) for i in (range(len(models)) if shared else screen)]
        + [(j, i) for j in range(len(nuisances)) for i in screen]
    )
    sigma = {i: np.array([o.sigma for o in models[i].observations]) for i in range(len(models))}
    effect = {
        (j, i): first[(j, i)] - first[(None, i)] for j in range(len(nuisances)) for i in screen
    }
    passed = [
        j
        for j in range(len(nuisances))
        if any(
            np.nanmax(np.abs(effect[(j, i)]) / sigma[i], initial=0.0) >= 0.5 * MIN_EFFECT
            for i in screen
        )
    ]
    if passed and rest:
        if report:
            report(
                f"nuisance: {', '.join(nuisances[j].key for j in passed)} move these targets; "
                f"{len(passed) * len(rest)} more simulation(s) for the other cases"
            )
        second = runs([(None, i) for i in rest] + [(j, i) for j in passed for i in rest])
        for j in passed:
            for i in rest:
                effect[(j, i)] = second[(j, i)] - second[(None, i)]
    out = {}
    for j in range(len(nuisances)):
        out[j] = [
            effect.get((j, i), np.zeros(len(models[i].observations)))
            if j in passed
            else np.zeros(len(models[i].observations))
            for i in range(len(models))
        ]
    return out


def keep_effective(columns, models, nuisances) -> tuple[list[np.ndarray], list[Nuisance], list]:
    """Drop the nuisance columns that move no prediction by ``MIN_EFFECT`` of its sigma."""
    if not nuisances:
        return columns, [], []
    sigma = [np.array([o.sigma for o in m.observations]) for m in models]
    size = np.max(
        np.vstack([np.abs(c) / s[:, None] for c, s in zip(columns, sigma, strict=True)]), axis=0
    )
    keep = [j for j in range(len(nuisances)) if size[j] >= MIN_EFFECT]
    dropped = [nuisances[j].key for j in range(len(nuisances)) if size[j] < MIN_EFFECT]
    return [c[:, keep] for c in columns], [nuisances[j] for j in keep], dropped


def split_covariance(objective, jac: np.ndarray) -> dict[str, np.ndarray]:
    """The fitted parameters' covariance (values units) split into what the targets' sigmas,
    the nuisance parameters and the priors contribute: ``total = measurement + model + prior``
    exactly, before the Birge scale of :func:`calib.objective.uncertainty`.

    ``jac``: the Jacobian of the objective's residuals (whitened data rows, then prior rows) in
    the normalised coordinates."""
    n_data = objective.n_data
    jw = jac[:n_data]
    info = jac.T @ jac
    inverse = np.linalg.pinv(info)
    # the GLS estimator's map from raw residuals to dz: inverse · Jwᵀ · W
    whiten = objective._whiten
    sigma = objective.sigma[objective.counted]
    w = whiten if whiten is not None else np.diag(1.0 / sigma)
    gain = inverse @ jw.T @ w
    measurement = gain @ np.diag(sigma**2) @ gain.T
    model = np.zeros_like(measurement)
    by_nuisance = np.zeros((len(objective.reference), 0))
    if objective.noise is not None and objective.noise.size:
        d = objective.noise[objective.counted]
        model = gain @ d @ d.T @ gain.T
        # each nuisance parameter's one-sd shift of the estimate (free × nuisance), z units
        by_nuisance = gain @ d
    prior_rows = jac[n_data:]
    prior = inverse @ prior_rows.T @ prior_rows @ inverse
    ref = np.outer(objective.reference, objective.reference)
    return {
        "total": inverse * ref,
        "measurement": measurement * ref,
        "model": model * ref,
        "prior": prior * ref,
        "by_nuisance": by_nuisance * objective.reference[:, None],
    }


def install(base, free, models, fidelity: str, executor, report=None, runs=None) -> dict:
    """Compute the nuisance columns at the free parameters' start and give each case model its
    block (``CaseModel.noise``): every objective built from them is then whitened by ``C``.
    Returns what was done (for ``calibration.json``). ``runs``: the calibration's
    :class:`calib.schedule.CorrectionRuns`, its simulations shared with the outer loop."""
    import time

    from .free import start_vector

    started = time.perf_counter()
    nuisances, unstated = nuisance_parameters(base, free)
    columns, used = noise_columns(
        Point.at(base, free, start_vector(free)),
        models,
        nuisances,
        executor,
        nonlinear=fidelity in ("corrected", "nonlinear"),
        report=report,
        runs=runs,
    )
    columns, used, negligible = keep_effective(columns, models, used)
    sigma_all = np.concatenate([[o.sigma for o in m.observations] for m in models])
    for m, c in zip(models, columns, strict=True):
        m.noise = c if c.shape[1] else None
    elapsed = time.perf_counter() - started
    if report:
        report(
            f"nuisance: {len(used)} unfreed parameter(s) propagated "
            f"({sum(n.method == 'nonlinear' for n in used)} simulated), {len(negligible)} "
            f"without effect on these targets ({elapsed:.1f} s)"
        )
    return {
        "parameters": [
            {"key": n.key, "sd": n.sd, "basis": n.basis, "method": n.method} for n in used
        ],
        "negligible": negligible,
        "effects": {
            n.key: float(np.max(np.abs(np.vstack(columns)[:, j]) / sigma_all))
            for j, n in enumerate(used)
        },
        "unstated": unstated,
        "elapsed_s": elapsed,
        "columns": columns,
        "used": used,
    }


def split_stderr(objective, unc: dict) -> dict:
    """The standard errors of :func:`calib.objective.uncertainty` split into a measurement and
    a model (nuisance) part, each scaled like the total (Birge ratio), plus the predictions'
    one-sd uncertainty (the fitted parameters' covariance and the nuisance spread)."""
    if not len(objective.names) or unc.get("jacobian") is None:
        return {}
    split = split_covariance(objective, unc["jacobian"])
    scale = float(unc.get("scale", 1.0))

    def sd(cov):
        out = np.sqrt(np.maximum(np.diag(cov), 0.0) * scale)
        undetermined = set(unc.get("undetermined", ()))
        return [
            None if (name in undetermined or not math.isfinite(v)) else float(v)
            for name, v in zip(objective.names, out, strict=True)
        ]

    shifts = split["by_nuisance"] * math.sqrt(scale)
    return {
        "stderr_measurement": sd(split["measurement"] + split["prior"]),
        "stderr_model": sd(split["model"]),
        "nuisance_shifts": shifts.tolist(),  # free × nuisance: one sd of each, values units
    }
