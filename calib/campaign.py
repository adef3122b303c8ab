"""The campaign runner: per-case fits, the joint fit, results as they come, resume.

:func:`calibrate` takes a parameter set and a :class:`~calib.targets.TargetSet` and writes, in
``out_dir``:

- ``calibration.json`` — rewritten after every finished case and at the end (``"status"``
  ``running`` / ``done``): ``parameters`` ({name: initial, value, stderr, unit, bounds, …}; the
  keys a common factor sets are listed too, with ``derived_from``), ``cases`` (one entry per
  target: gear, load_kg, mode, target_hz, before_hz, after_hz …), ``method``, ``cost`` (χ² of the
  joint fit), the correlation matrix, the per-case fits and every warning;
- ``parameters.toml`` (the jointly calibrated set, loadable with ``--params``), ``cases.csv`` /
  ``cases.parquet`` and ``convergence.csv`` (see :mod:`calib.output`);
- ``state/`` — one JSON per finished per-case fit, the finished joint fit and the last
  iteration of a running swarm or population: ``resume=True`` skips what is finished (when the
  settings and targets are the same: a fingerprint is checked) and continues a swarm where it
  stopped.

Per-case fits free, of the joint free set, the parameters that case's targets determine
(:func:`calib.objective.identifiable`); the joint fit frees them all, shared by every case (one
truck, different gears and masses). When the free set is the default one, the joint fit keeps
only the parameters the targets determine too (a single clutch-mode frequency does not tell a
damper stiffness from a half-shaft factor); a user's ``--free`` is taken as given.
"""

from __future__ import annotations

import hashlib
import json
import math
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from .diagnostics import assess
from .errors import CalibrationError
from .free import (
    FreeParameter,
    apply_bounds,
    apply_priors,
    check_start,
    default_free_names,
    key_values,
    parse_free,
    pretty_unit,
)
from .nuisance import install as install_nuisance
from .nuisance import split_stderr, with_prior_overrides
from .objective import Objective, identifiable, uncertainty
from .optimizers import METHODS, optimise
from .predict import FIDELITIES, CaseModel, case_conditions, case_parameters, supports
from .result import CASE_KEYS, CalibrationResult
from .targets import TargetSet

CALIBRATION_METHODS = ("lsq", "de", "anneal", "pso")
CASE_COLUMNS = [
    *CASE_KEYS,
    "target",
    "sigma",
    "before",
    "after",
    "residual_before",
    "residual_after",
    "case_fit",
    "residual_case_fit",
    "case_free",
    "source",
]


@dataclass
class Settings:
    method: str = "lsq"
    fidelity: str = "corrected"
    seed: int = 0
    population: int = 30
    iterations: int | None = None
    tracking: str = "map"
    fits: str = "both"  # both | joint | cases
    case_method: str | None = None
    executor: str = "local"
    workers: int | None = None
    resume: bool = False
    quiet: bool = False
    outer_iterations: int = 6  # corrected: at most this many re-simulations
    outer_tolerance: float = 1e-3  # corrected: stop when no parameter moves by more (relative)
    nuisance: bool = True  # propagate the unfreed parameters' priors (calib.nuisance)
    posterior: bool = False  # sample the posterior after the joint fit (calib.posterior)
    posterior_steps: int = 3000
    posterior_walkers: int | None = None

    def options(self) -> dict:
        return {"population": self.population, "iterations": self.iterations}


class Reporter:
    """Progress lines on stderr, one per case and per iteration."""

    def __init__(self, quiet: bool = False, stream=None, prefix: str = "calibrate"):
        self.quiet = quiet
        self.prefix = prefix
        self.stream = stream or sys.stderr
        self.started = time.perf_counter()

    def __call__(self, text: str) -> None:
        if not self.quiet:
            elapsed = time.perf_counter() - self.started
            print(f"{self.prefix} [{elapsed:7.1f} s] {text}", file=self.stream, flush=True)


class StateFile:
    """A JSON checkpoint that only loads when its fingerprint matches."""

    def __init__(self, path: Path, fingerprint: str):
        self.path = Path(path)
        self.fingerprint = fingerprint

    def load(self):
        if not self.path.is_file():
            return None
        try:
            data = json.loads(self.path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError):
            return None
        if data.get("fingerprint") != self.fingerprint:
            return None
        return data.get("state")

    def save(self, state) -> None:
        from torsion.model.io import write_json

        write_json(self.path, {"fingerprint": self.fingerprint, "state": state})


def _fingerprint(base, targets: TargetSet, free, settings: Settings, models) -> str:
    payload = {
        "parameters": [(r["key"], r["si_value"]) for r in base.rows()],
        "observations": [asdict(o) for o in targets.observations],
        "cases": [asdict(m.case) for m in models],
        "free": [asdict(f) for f in free],
        "settings": {
            k: getattr(settings, k)
            for k in ("method", "fidelity", "seed", "population", "iterations", "tracking")
        },
        "case_method": settings.case_method,
    }
    text = json.dumps(payload, sort_keys=True, default=str)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:20]


def _free_set(base, targets, free_texts, bounds, priors):
    """``(base, free, user's set?, warnings)``: a ``--prior`` naming a free parameter is its
    Gaussian prior; one naming another parameter key sets that nuisance parameter's value and
    sd (:func:`calib.nuisance.with_prior_overrides`)."""
    user = bool(free_texts)
    names = free_texts if user else [",".join(default_free_names(targets.observations, base))]
    if not user and not names[0]:
        raise CalibrationError("no default free parameter for these targets; name them with --free")
    free = parse_free(names, base)
    named = {f.name for f in free}
    own = [t for t in priors or () if str(t).split("=", 1)[0].strip() in named]
    base, rest = with_prior_overrides(base, [t for t in priors or () if t not in own])
    if rest:
        raise CalibrationError(
            f"--prior {rest[0]!r}: names neither a free parameter ({', '.join(sorted(named))}) "
            "nor a parameter key (`torsion params` lists them)"
        )
    free = apply_priors(apply_bounds(free, bounds), own)
    free, warnings = check_start(free)
    return base, free, user, warnings


def _no_target_reason(targets: TargetSet) -> str:
    """Why a campaign gave no target at all: the first reasons its runs gave, and the way out."""
    reasons = "; ".join(targets.warnings[:2]) or "no run gave one"
    return (
        f": no target in these runs ({reasons}). Order resonances need speeds sampled well "
        "above the order's frequency (pickup or encoder channels; ingest says per file which "
        "channel carries which order), or lower orders (--orders)"
    )


JOINT_MAX_RELATIVE_STDERR = 1.0  # the joint default set: determined to within its own size


def fit_case_task(task) -> dict:
    """One per-case fit (runs in a worker): the identifiable subset, fitted with ``method``."""
    base, free, model, method, seed, options, start = task
    started = time.perf_counter()
    probe = Objective(base, free, [model])
    before = probe.predictions(probe.z0)
    keep = identifiable(probe)
    result = {
        "case": model.case.name,
        "method": method,
        "before": before.tolist(),
        "cost_before": float(np.sum(probe.residuals_from(before, probe.z0) ** 2)),
    }
    if not keep:
        result.update(
            free={},
            after=before.tolist(),
            cost=result["cost_before"],
            evaluations=probe.evaluations,
            iterations=0,
            history=[],
            message="no free parameter is determined by this case's targets",
            elapsed_s=time.perf_counter() - started,
        )
        return result
    sub_free = [free[j] for j in keep]
    obj = Objective(base, sub_free, [model])
    if start:  # warm: from the joint solution of the corrected surrogate
        z = np.array([start.get(f.name, f.initial) for f in sub_free]) / obj.reference
        obj.z0 = np.clip(z, obj.lower, obj.upper)
    outcome = optimise(obj, method, seed, options)
    unc = uncertainty(obj, outcome.z)
    after = obj.predictions(outcome.z)
    values = obj.values(outcome.z)
    result.update(
        free={
            f.name: {
                "initial": f.initial,
                "value": float(values[j]),
                "stderr": _finite(unc["stderr"][j]),
                "unit": pretty_unit(f.si_unit) if f.kind == "value" else "factor",
                "at_bound": _at_bound(f, float(values[j])),
            }
            for j, f in enumerate(sub_free)
        },
        after=after.tolist(),
        cost=float(outcome.cost),
        evaluations=probe.evaluations + obj.evaluations,
        iterations=outcome.iterations,
        history=[
            {**h, "values": (np.array(h["z"]) * obj.reference).tolist()} for h in outcome.history
        ],
        message=outcome.message,
        elapsed_s=time.perf_counter() - started,
    )
    return result


def _at_bound(f, value: float) -> bool:
    return math.isclose(value, f.lower, rel_tol=1e-6) or math.isclose(value, f.upper, rel_tol=1e-6)


def _finite(value):
    value = float(value)
    return value if math.isfinite(value) else None


def calibrate(
    base,
    targets: TargetSet,
    out_dir,
    free_texts=(),
    bounds=(),
    priors=(),
    settings: Settings | None = None,
    report: Reporter | None = None,
) -> CalibrationResult:
    """Fit ``base`` to ``targets``; write the results to ``out_dir`` (``calibration.json``,
    ``parameters.toml``, …) and return them as a :class:`~calib.result.CalibrationResult`."""
    from .executor import make_executor

    settings = settings or Settings()
    report = report or Reporter(settings.quiet)
    if settings.method not in CALIBRATION_METHODS:
        raise CalibrationError(
            f"--method {settings.method!r}: expected one of {', '.join(CALIBRATION_METHODS)}"
        )
    if settings.case_method and settings.case_method not in METHODS:
        raise CalibrationError(f"--case-method {settings.case_method!r}: unknown method")
    if settings.fidelity not in FIDELITIES:
        raise CalibrationError(
            f"--fidelity {settings.fidelity!r}: expected one of {', '.join(FIDELITIES)}"
        )
    if settings.fits not in ("both", "joint", "cases"):
        raise CalibrationError(f"--fits {settings.fits!r}: expected both, joint or cases")
    started = time.perf_counter()
    out_dir = Path(out_dir)
    warnings = list(targets.warnings)
    unused = [o for o in targets.observations if not supports(settings.fidelity, o)]
    why = _unused_warnings(unused, settings.fidelity)
    warnings += why
    targets = targets.select(lambda o: supports(settings.fidelity, o))
    if not targets.observations:
        # say which targets there were and why none is usable (a CAN-only log: clutch RMS only)
        raise CalibrationError(
            f"{targets.source}: no target can be predicted at fidelity {settings.fidelity!r}"
            + (f" (the targets found: {'; '.join(why)})" if why else _no_target_reason(targets))
        )
    models = []
    for case in targets.cases:
        model = CaseModel(case, targets.of_case(case.name), settings.fidelity, settings.tracking)
        model.prepare(case_parameters(base, case))
        models.append(model)
    base, free, user_free, start_warnings = _free_set(base, targets, free_texts, bounds, priors)
    warnings += start_warnings
    executor = make_executor(settings.executor, settings.workers)
    parallel = settings.fidelity in ("response", "nonlinear") or executor.kind == "dask"
    try:
        return _run(
            base,
            targets,
            models,
            free,
            user_free,
            settings,
            out_dir,
            executor,
            parallel,
            report,
            warnings,
            unused,
            started,
        )
    finally:
        executor.close()


def _unused_warnings(unused, fidelity: str) -> list[str]:
    """One warning per kind of target the fidelity cannot predict, naming the cases."""
    groups: dict[tuple[str, str], list[str]] = {}
    for o in unused:
        if fidelity == "corrected" and o.quantity == "amplitude":
            why = "behind the gearbox the pickup's pitch compensation is not simulated"
        else:
            why = "use response or nonlinear for amplitudes, nonlinear for the clutch relative RMS"
        cases = groups.setdefault((o.label(), why), [])
        if o.case not in cases:
            cases.append(o.case)
    return [
        f"{label} cannot be predicted at fidelity {fidelity!r} ({why}); not used in "
        f"{len(cases)} case(s): {', '.join(cases)}"
        for (label, why), cases in groups.items()
    ]


def _run(
    base,
    targets,
    models,
    free,
    user_free,
    settings,
    out_dir,
    executor,
    parallel,
    report,
    warnings,
    unused,
    started,
):
    state_dir = out_dir / "state"
    joint = Objective(base, free, models, executor, parallel)
    dropped: list[str] = []
    if not user_free:
        jac0 = joint.jacobian(joint.z0)
        # the joint fit keeps what all the targets see, to within its own size: a set the
        # campaign determines only together (half-shafts and tyres beside the damper from a
        # run-up and a tip-in) is fitted together, its standard errors reported; a per-case
        # fit stays within MAX_RELATIVE_STDERR
        keep = identifiable(joint, jac=jac0, max_relative=JOINT_MAX_RELATIVE_STDERR)
        if len(keep) < len(free):
            dropped = [f.name for j, f in enumerate(free) if j not in keep]
            for name in dropped:
                warnings.append(
                    f"{name}: not determined by these targets (default free set); kept at its "
                    "initial value"
                )
            free = [free[j] for j in keep]
            if not free:
                raise CalibrationError(
                    "these targets determine none of the default free parameters; name them "
                    "with --free (and regularise with --prior)"
                )
            joint = Objective(base, free, models, executor, parallel)
    nuisance = None
    if settings.nuisance:
        nuisance = install_nuisance(base, free, models, settings.fidelity, executor, report)
        for key in nuisance["unstated"]:
            warnings.append(f"{key}: no prior sd in the parameter set; taken as exact")
        joint = Objective(base, free, models, executor, parallel)
    fingerprint = _fingerprint(base, targets, free, settings, models)
    if not settings.resume and state_dir.is_dir():
        for stale in state_dir.glob("*.json"):
            stale.unlink()
    report(
        f"{len(models)} case(s), {len(targets.observations)} target(s); fidelity "
        f"{settings.fidelity}, method {settings.method}; free: "
        f"{', '.join(f.describe() for f in free)}; evaluations on {executor.describe()}"
        + ("" if parallel else " (surrogate evaluations serial in this process)")
    )
    outer = None
    if settings.fidelity == "corrected":
        outer = space_mapping(base, free, models, settings, executor, report)
        joint = Objective(base, free, models, executor, parallel)
        # the outer loop's last inner fit is the joint fit of the final surrogate: start there
        # (and the per-case fits too), so that the fits below only confirm and polish it
        joint.z0 = np.clip(np.asarray(outer["values"]) / joint.reference, joint.lower, joint.upper)
        warm = {f.name: float(v) for f, v in zip(free, outer["values"], strict=True)}
        before = np.asarray(outer["before"], dtype=float)
        for name in outer["failed"]:
            warnings.append(
                f"{name}: the nonlinear like-for-like prediction failed; its targets use the "
                "linear model without a correction"
            )
    else:
        before = joint.predictions(joint.z0)
        warm = None
    context = {
        "base": base,
        "targets": targets,
        "models": models,
        "free": free,
        "settings": settings,
        "out_dir": out_dir,
        "warnings": warnings,
        "unused": unused,
        "dropped": dropped,
        "before": before,
        "started": started,
        "fingerprint": fingerprint,
        "case_fits": {},
        "joint": None,
        "executor": executor.describe(),
        "outer": outer,
        "nuisance": nuisance,
    }
    # ---- per-case fits ----------------------------------------------------------------------
    if settings.fits in ("both", "cases") and len(models) > 1:
        method = settings.case_method or settings.method
        todo = []
        for model in models:
            state = StateFile(state_dir / f"case_{model.case.name}.json", fingerprint)
            done = state.load() if settings.resume else None
            if done is not None:
                context["case_fits"][model.case.name] = done
                report(f"[case {model.case.name}] finished before; skipped (--resume)")
            else:
                todo.append(model)
        tasks = [(base, free, m, method, settings.seed, settings.options(), warm) for m in todo]
        # the case fits are independent: spread over the workers whenever there are several
        # (with the corrected surrogate each is cheap, but ten of them are seconds)
        spread = parallel or getattr(executor, "workers", 1) > 1
        runner = executor if spread and len(tasks) > 1 else None
        iterator = (
            runner.as_completed(fit_case_task, tasks)
            if runner is not None
            else ((i, fit_case_task(t)) for i, t in enumerate(tasks))
        )
        finished = len(context["case_fits"])
        for _, result in iterator:
            finished += 1
            name = result["case"]
            context["case_fits"][name] = result
            StateFile(state_dir / f"case_{name}.json", fingerprint).save(result)
            fitted = ", ".join(
                f"{k} {_fmt_value(free, k, v['value'])}" for k, v in result["free"].items()
            )
            report(
                f"[case {finished}/{len(models)} {name}] {method}: cost "
                f"{result['cost_before']:.4g} -> {result['cost']:.4g} in "
                f"{result['evaluations']} evaluations ({result['elapsed_s']:.2f} s)"
                + (f"; {fitted}" if fitted else f"; {result['message']}")
            )
            write_outputs(context, status="running")
        # in the cases' order, however the workers finished
        order = [m.case.name for m in models]
        context["case_fits"] = {
            n: context["case_fits"][n] for n in order if n in context["case_fits"]
        }
    # ---- joint fit --------------------------------------------------------------------------
    if settings.fits in ("both", "joint") or len(models) == 1:
        state = StateFile(state_dir / "joint.json", fingerprint)
        done = state.load() if settings.resume else None
        if done is not None:
            report("[joint] finished before; skipped (--resume)")
            context["joint"] = done
        else:
            context["joint"] = _joint_fit(joint, settings, state_dir, fingerprint, report, context)
            state.save(context["joint"])
        if settings.posterior:
            from .posterior import run_posterior

            context["posterior"] = run_posterior(
                joint, context["joint"], settings, executor, out_dir, report
            )
            warnings.extend(context["posterior"]["warnings"])
    result = write_outputs(context, status="done")
    added = [f"misfit: {text}" for text in result.get("misfit", [])]
    if result["quality"]["warning"]:
        added.append(f"fit quality: {result['quality']['warning']}")
    if added:
        warnings.extend(added)
        result = write_outputs(context, status="done")
        for text in added:
            report(f"WARNING {text}")
    report(
        f"done: cost {result.get('cost_before', math.nan):.4g} -> "
        f"{result.get('cost', math.nan):.4g}; wrote {out_dir}"
    )
    return CalibrationResult.from_json_dict(result, out_dir)


def space_mapping(base, free, models, settings: Settings, executor, report) -> dict:
    """The corrected surrogate's outer loop (output space mapping with a Broyden slope).

    At the iterate ``x_k`` every case is simulated like its measurement (one task per case on
    the executor; a process pool keeps its workers, and their compiled kernel, across
    iterations) and its correction ``c_k = nonlinear(x_k) − linear(x_k)`` stored with the case,
    with a first-order term ``D_k (z − z_k)``: ``D`` estimates how the mismatch changes with the
    parameters, by Broyden's rank-one update from successive iterates (``D_0 = 0``; reset when
    a step raises the nonlinear cost; none for a tip-in's shuffle targets, whose correction is
    all but constant). ``x_{k+1}`` minimises the χ² of ``linear(x) + c_k +
    D_k (z − z_k)``. At ``x_k`` the surrogate equals the nonlinear prediction, and its Jacobian
    ``J_linear + D`` approaches the nonlinear one, so the fixed point is the nonlinear
    least-squares solution. It stops when no parameter moves by more than
    ``settings.outer_tolerance`` (relative) or by more than ``OUTER_SIGMA_FRACTION`` of its
    standard error (smaller steps are the noise of tracked predictions), the corrections being
    those of the final point, or after ``settings.outer_iterations`` re-simulations.
    """
    from .predict import correction_task

    probe = Objective(base, free, models)
    reference = probe.reference
    x = probe.values(probe.z0)
    names = [f.name for f in free]
    sizes = [len(m.observations) for m in models]
    bounds = np.cumsum([0, *sizes])
    history, failed = [], set()
    started = time.perf_counter()
    n_obs = len(probe.y)
    sigma = probe.sigma

    def simulate(values):
        results = executor.map(correction_task, [(base, free, values, m) for m in models])
        nl = np.concatenate([r[0] for r in results]) if results else np.zeros(0)
        lin = np.concatenate([r[1] for r in results]) if results else np.zeros(0)
        return nl, lin

    def install(values, nl, lin, slope):
        z = values / reference
        corr = nl - lin
        for i, model in enumerate(models):
            part = slice(bounds[i], bounds[i + 1])
            c = corr[part]
            bad = ~np.isfinite(c)
            if bad.any():
                failed.add(model.case.name)
            model.corrections = np.where(bad, 0.0, c)
            model.slope = {n: slope[part, j].copy() for j, n in enumerate(names)}
            model.anchor = {n: float(z[j]) for j, n in enumerate(names)}

    def nl_cost(nl):
        r = probe.data_residuals(nl)
        return float(r @ r)

    nl, lin = simulate(x)
    before = nl.copy()
    slope = np.zeros((n_obs, len(free)))
    # sparse Broyden: a target's slope may only involve parameters the linear model says it
    # depends on (a 100 % change moves it by >= 0.1 sigma), so noise of a tracked prediction is
    # never read as a sensitivity to a parameter it does not see
    linear = Objective(base, free, models)
    saved = [(m.corrections, m.slope) for m in models]
    for m in models:
        m.corrections, m.slope = None, None
    jac = linear.prediction_jacobian(linear.z0) / sigma[:, None]
    for m, (c, sl) in zip(models, saved, strict=True):
        m.corrections, m.slope = c, sl
    mask = np.abs(np.nan_to_num(jac)) >= 0.1
    # a tip-in's shuffle keeps the plain correction: its nonlinear − linear difference hardly
    # changes with the parameters, and rank-one slopes read from the matrix-pencil estimates'
    # scatter misled the fit (the sample campaign drifted for six re-simulations, then the
    # joint fit moved on; with plain corrections it converges in three)
    plain = np.zeros(n_obs, dtype=bool)
    for i, m in enumerate(models):
        if m.case.kind == "tip_in":
            plain[bounds[i] : bounds[i + 1]] = True
    install(x, nl, lin, slope)
    cost = nl_cost(nl)
    change = math.inf
    converged = False
    for k in range(1, max(1, settings.outer_iterations) + 1):
        obj = Objective(base, free, models)
        obj.z0 = np.clip(x / reference, obj.lower, obj.upper)
        outcome = optimise(obj, settings.method, settings.seed, settings.options())
        x_new = obj.values(outcome.z)
        change = float(np.max(np.abs(x_new - x) / np.maximum(np.abs(x), 1e-12 * reference)))
        sd = np.asarray(uncertainty(obj, outcome.z)["stderr"], dtype=float)
        # a step within a fraction of the standard error is noise of the tracked predictions
        within = np.abs(x_new - x) <= np.where(np.isfinite(sd), OUTER_SIGMA_FRACTION * sd, 0.0)
        small = bool(np.all(within | (np.abs(x_new - x) <= settings.outer_tolerance * np.abs(x))))
        nl_new, lin_new = simulate(x_new)
        cost_new = nl_cost(nl_new)
        dz = (x_new - x) / reference
        mismatch = (nl_new - lin_new) - (nl - lin)
        ok = np.isfinite(mismatch)
        if cost_new > cost * (1 + 1e-6) and k > 1:
            slope[:] = 0.0  # the slope misled this step: back to the plain correction
        elif dz @ dz > 0:
            update = np.where(ok, mismatch, 0.0) - slope @ dz
            dzm = mask * dz[None, :]  # each row's own step (its parameters only)
            norms = np.sum(dzm**2, axis=1)
            rows = (norms > 0) & ~plain
            slope[rows] += update[rows, None] * dzm[rows] / norms[rows, None]
        x, nl, lin, cost = x_new, nl_new, lin_new, cost_new
        install(x, nl, lin, slope)
        history.append(
            {
                "iteration": k,
                "values": x.tolist(),
                "relative_change": change,
                "cost_nonlinear": cost,
                "elapsed_s": time.perf_counter() - started,
            }
        )
        text = ", ".join(
            f"{f.name} {_fmt_value(free, f.name, v)}" for f, v in zip(free, x, strict=True)
        )
        report(
            f"[outer {k}] corrected surrogate: {text}; change {change:.2e}; nonlinear cost "
            f"{cost:.4g} ({time.perf_counter() - started:.1f} s)"
        )
        if change < settings.outer_tolerance or small:
            converged = True
            break
    return {
        "iterations": len(history),
        "converged": converged,
        "history": history,
        "before": before.tolist(),
        "after_nonlinear": nl.tolist(),
        "values": x.tolist(),
        "failed": sorted(failed),
        "elapsed_s": time.perf_counter() - started,
    }


def _fmt_value(free, name, value) -> str:
    for f in free:
        if f.name == name:
            if f.kind == "scale":
                return f"×{value:.4g}"
            return f"{f.to_display(value):.5g} {f.unit}"
    return f"{value:.5g}"


def _joint_fit(joint: Objective, settings, state_dir, fingerprint, report, context) -> dict:
    started = time.perf_counter()
    checkpoint = StateFile(state_dir / "joint_checkpoint.json", fingerprint)
    total = f"/{settings.iterations or 20}" if settings.method in ("pso", "de") else ""
    live: list[dict] = []

    def progress(iteration, evaluations, best, z):
        values = joint.values(z)
        live.append(
            {
                "iteration": iteration,
                "evaluations": evaluations,
                "cost": best,
                "values": values.tolist(),
            }
        )
        context["joint_history"] = live
        text = ", ".join(
            f"{f.name} {_fmt_value(joint.free, f.name, v)}"
            for f, v in zip(joint.free, values, strict=True)
        )
        report(
            f"[joint] iteration {iteration}{total}: best cost {best:.5g} ({evaluations} "
            f"evaluations, {time.perf_counter() - started:.1f} s); {text}"
        )
        write_convergence(context)

    outcome = optimise(
        joint,
        settings.method,
        settings.seed,
        settings.options(),
        progress=progress,
        checkpoint=checkpoint if settings.method == "pso" else None,
    )
    unc = uncertainty(joint, outcome.z)
    after = joint.predictions(outcome.z)
    parts = split_stderr(joint, unc)
    jac_raw = joint.prediction_jacobian(outcome.z) / joint.reference[None, :]
    return {
        **parts,
        "jacobian": np.where(np.isfinite(jac_raw), jac_raw, 0.0).tolist(),
        "covariance": np.where(np.isfinite(unc["cov"]), unc["cov"], 0.0).tolist()
        if "cov" in unc
        else [],
        "z": outcome.z.tolist(),
        "values": joint.values(outcome.z).tolist(),
        "cost": float(outcome.cost),
        "evaluations": joint.evaluations,
        "iterations": outcome.iterations,
        "message": outcome.message,
        "after": after.tolist(),
        "stderr": [_finite(s) for s in unc["stderr"]],
        "correlation": np.where(np.isfinite(unc["corr"]), unc["corr"], np.nan).tolist(),
        "chi2": unc["chi2"],
        "dof": unc["dof"],
        "stderr_scale": math.sqrt(unc["scale"]),
        "cov_z": np.where(np.isfinite(unc["cov"]), unc["cov"], 0.0).tolist()
        if "cov" in unc
        else [],
        "undetermined": unc["undetermined"],
        "history": history_rows(joint, outcome.history),
        "elapsed_s": time.perf_counter() - started,
    }


def history_rows(objective: Objective, history: list[dict]) -> list[dict]:
    return [
        {
            "iteration": h["iteration"],
            "evaluations": h["evaluations"],
            "cost": h["cost"],
            "values": (np.array(h["z"]) * objective.reference).tolist(),
        }
        for h in history
    ]


# ---- outputs ------------------------------------------------------------------------------------
def _observation_rows(context) -> list[dict]:
    models, before = context["models"], context["before"]
    joint = context["joint"]
    after = np.array(joint["after"]) if joint else np.full(len(before), np.nan)
    rows, k = [], 0
    for model in models:
        fit = context["case_fits"].get(model.case.name)
        case_after = fit["after"] if fit else [math.nan] * len(model.observations)
        spread = (
            np.sqrt(np.sum(model.noise**2, axis=1))
            if model.noise is not None
            else np.zeros(len(model.observations))
        )
        for i, o in enumerate(model.observations):
            c = model.case
            sigma_total = math.hypot(o.sigma, float(spread[i]))
            row = {
                "case": c.name,
                "gear": c.gear,
                "load": c.load,
                "load_kg": c.load_kg,
                "throttle": c.throttle,
                "quantity": o.quantity,
                "mode": o.mode,
                "location": o.location,
                "order": o.order,
                "unit": o.unit,
                "target": o.value,
                "sigma": o.sigma,
                "before": float(before[k]),
                "after": float(after[k]),
                "residual_before": (float(before[k]) - o.value) / o.sigma,
                "residual_after": (float(after[k]) - o.value) / o.sigma,
                "case_fit": float(case_after[i]),
                "residual_case_fit": (float(case_after[i]) - o.value) / o.sigma,
                "case_free": ";".join(fit["free"]) if fit else "",
                "source": o.source,
                "sigma_parts": o.sigma_parts,
                "derived": o.derived,
                "label": target_label(
                    {
                        "quantity": o.quantity,
                        "mode": o.mode,
                        "order": o.order,
                        "location": o.location,
                    }
                ),
                "sigma_total": sigma_total,
                "residual_total": (float(after[k]) - o.value) / sigma_total,
            }
            rows.append(row)
            k += 1
    return rows


def _json_cases(rows: list[dict]) -> list[dict]:
    out = []
    for r in rows:
        entry = {
            k: r[k]
            for k in ("case", "gear", "load", "load_kg", "throttle", "quantity", "mode", "order")
        }
        if r["location"]:
            entry["location"] = r["location"]
        suffix = {"Hz": "hz", "1": "ratio"}.get(r["unit"], "rpm")
        entry.update(
            {
                f"target_{suffix}": r["target"],
                f"sigma_{suffix}": r["sigma"],
                f"before_{suffix}": r["before"],
                f"after_{suffix}": r["after"],
                f"case_fit_{suffix}": r["case_fit"],
                "residual_before": r["residual_before"],
                "residual_after": r["residual_after"],
                "residual_case_fit": r["residual_case_fit"],
                "unit": r["unit"],
                "source": r["source"],
                "sigma_parts": dict(r["sigma_parts"]),
                "derived": r["derived"],
            }
        )
        out.append(entry)
    return out


def _parameter_entries(context) -> dict:
    free: list[FreeParameter] = context["free"]
    base = context["base"]
    joint = context["joint"]
    out = {}
    values = joint["values"] if joint else [f.initial for f in free]
    stderr = joint["stderr"] if joint else [None] * len(free)
    for j, f in enumerate(free):
        v, s = float(values[j]), stderr[j]
        at_bound = bool(joint) and (
            math.isclose(v, f.lower, rel_tol=1e-6) or math.isclose(v, f.upper, rel_tol=1e-6)
        )
        entry = {
            "initial": f.initial,
            "value": v,
            "stderr": s,
            "stderr_measurement": _part(joint, "stderr_measurement", j),
            "stderr_model": _part(joint, "stderr_model", j),
            "model_sources": _model_sources(context, j),
            "unit": pretty_unit(f.si_unit) if f.kind == "value" else "factor",
            "bounds": [f.lower, f.upper],
            "prior": {"mean": f.prior[0], "sd": f.prior[1]} if f.prior else None,
            "kind": f.kind,
            "keys": list(f.keys),
            "at_bound": at_bound,
            "meaning": f.meaning,
        }
        if f.kind == "value" and f.unit:
            entry["display"] = {
                "unit": f.unit,
                "initial": f.to_display(f.initial),
                "value": f.to_display(v),
                "stderr": None if s is None else f.to_display(s),
                "stderr_measurement": _display_or_none(f, entry["stderr_measurement"]),
                "stderr_model": _display_or_none(f, entry["stderr_model"]),
                "bounds": [f.to_display(f.lower), f.to_display(f.upper)],
            }
        else:
            entry["display"] = {
                "unit": entry["unit"],
                "initial": f.initial,
                "value": v,
                "stderr": s,
                "stderr_measurement": entry["stderr_measurement"],
                "stderr_model": entry["stderr_model"],
            }
        out[f.name] = entry
    for key, item in key_values(base, free, values).items():
        if key in out or item["factor"] is None:
            continue
        f = next(f for f in free if f.name == item["free"])
        j = free.index(f)
        p = base.parameter(key)
        factor_sd = stderr[j]
        scale_of = np.asarray(item["initial"], dtype=float)
        out[key] = {
            "initial": item["initial"],
            "value": item["value"],
            "stderr": None if factor_sd is None else (np.abs(scale_of) * factor_sd).tolist(),
            "unit": pretty_unit(p.si_unit),
            "bounds": [(scale_of * f.lower).tolist(), (scale_of * f.upper).tolist()],
            "derived_from": f.name,
        }
    return out


def _model_sources(context, j: int, top: int = 5) -> list[dict]:
    """The unfreed parameters that make most of free parameter ``j``'s model uncertainty:
    each one's one-sd shift of the estimate (values units), largest first."""
    shifts = (context["joint"] or {}).get("nuisance_shifts")
    used = (context.get("nuisance") or {}).get("used") or []
    if not shifts or not used:
        return []
    row = np.asarray(shifts[j], dtype=float)
    order = np.argsort(-np.abs(row))[:top]
    return [{"parameter": used[k].key, "shift": float(row[k])} for k in order if row[k] != 0]


def _display_or_none(f, value):
    return None if value is None else f.to_display(value)


def _part(joint, key: str, j: int):
    values = (joint or {}).get(key)
    return None if not values else values[j]


def write_convergence(context) -> None:
    from .output import write_table

    free = context["free"]
    columns = ["fit", "method", "iteration", "evaluations", "cost"]
    labels = {
        f.name: f"{f.name} [{'factor' if f.kind == 'scale' else (f.unit or '1')}]" for f in free
    }
    columns += list(labels.values())
    rows = []
    settings = context["settings"]
    for name, fit in context["case_fits"].items():
        names = list(fit["free"])
        for h in fit["history"]:
            row = {
                "fit": name,
                "method": fit["method"],
                **{k: h[k] for k in ("iteration", "evaluations", "cost")},
            }
            for n, v in zip(names, h["values"], strict=True):
                row[labels[n]] = _display_value(free, n, v)
            rows.append(row)
    joint_history = (context["joint"] or {}).get("history") or context.get("joint_history", [])
    for h in joint_history:
        row = {
            "fit": "joint",
            "method": settings.method,
            **{k: h[k] for k in ("iteration", "evaluations", "cost")},
        }
        for f, v in zip(free, h["values"], strict=True):
            row[labels[f.name]] = _display_value(free, f.name, v)
        rows.append(row)
    write_table(context["out_dir"], "convergence", rows, columns, parquet=False)


def _display_value(free, name, value):
    for f in free:
        if f.name == name:
            return f.to_display(value)
    return value


def write_outputs(context, status: str) -> dict:
    from torsion.model.io import write_json

    from .free import apply
    from .output import write_parameters, write_table

    out_dir: Path = context["out_dir"]
    rows = _observation_rows(context)
    write_table(out_dir, "cases", rows, CASE_COLUMNS)
    write_convergence(context)
    joint = context["joint"]
    settings: Settings = context["settings"]
    free = context["free"]
    result = {
        "status": status,
        "method": settings.method,
        "fidelity": settings.fidelity,
        "seed": settings.seed,
        "parameters": _parameter_entries(context),
        "cases": _json_cases(rows),
        "cost_before": float(sum(r["residual_before"] ** 2 for r in rows))
        + _prior_cost(free, [f.initial for f in free]),
    }
    if joint:
        result.update(
            {
                "cost": joint["cost"],
                "chi2_per_dof": joint["chi2"] / joint["dof"] if joint["dof"] > 0 else None,
                "dof": joint["dof"],
                "stderr_scale": joint["stderr_scale"],
                "evaluations": joint["evaluations"],
                "iterations": joint["iterations"],
                "message": joint["message"],
                "correlation": {
                    "parameters": [f.name for f in free],
                    "matrix": joint["correlation"],
                },
                "undetermined": joint["undetermined"],
            }
        )
    result["case_fits"] = [
        {k: v for k, v in fit.items() if k not in ("history", "before", "after")}
        for fit in context["case_fits"].values()
    ]
    result["conditions"] = {m.case.name: case_conditions(m) for m in context["models"]}
    if context.get("posterior"):
        result["posterior"] = context["posterior"]
    nuisance = context.get("nuisance")
    if nuisance:
        result["nuisance"] = {k: v for k, v in nuisance.items() if k not in ("columns", "used")}
    if joint:
        result.update(assess(context, rows, result["parameters"]))
    result["quality"] = fit_quality(rows, result.get("chi2_per_dof"), result["parameters"])
    result["quality"]["misfit"] = result.get("misfit", [])
    result["quality"]["case_fits_at_bound"] = [
        f"{fit['case']}: {name}"
        for fit in context["case_fits"].values()
        for name, entry in fit.get("free", {}).items()
        if entry.get("at_bound")
    ]
    if context.get("outer"):
        outer = context["outer"]
        result["outer"] = {k: v for k, v in outer.items() if k not in ("before",)}
    result.update(
        {
            "free": [f.describe() for f in free],
            "free_dropped": context["dropped"],
            "targets": {
                "source": context["targets"].source,
                "cases": len(context["models"]),
                "observations": len(rows),
                "unused": [f"{o.case}: {o.label()}" for o in context["unused"]],
            },
            "options": {
                "population": settings.population,
                "iterations": settings.iterations,
                "tracking": settings.tracking,
                "fits": settings.fits,
                "case_method": settings.case_method or settings.method,
                "executor": context["executor"],
            },
            "stderr_note": "Jacobian-based: (J^T J)^-1 of the sigma-weighted residuals, "
            "scaled by max(1, chi2/dof)"
            + (
                "; J of the converged corrected surrogate (linear Jacobian + Broyden slope of "
                "the nonlinear correction)"
                if settings.fidelity == "corrected"
                else ""
            ),
            "warnings": context["warnings"],
            "elapsed_s": time.perf_counter() - context["started"],
            "fingerprint": context["fingerprint"],
            "outputs": {
                "parameters": "parameters.toml",
                "cases": ["cases.csv", "cases.parquet"],
                "convergence": "convergence.csv",
            },
        }
    )
    if joint:
        calibrated = apply(context["base"], free, joint["values"], "torsion calibrate")
        write_parameters(
            out_dir / "parameters.toml",
            calibrated,
            [
                f"Calibrated by torsion calibrate: method {settings.method}, fidelity "
                f"{settings.fidelity}, {len(context['models'])} case(s), cost "
                f"{result['cost_before']:.4g} -> {joint['cost']:.4g}.",
                "Free: " + ", ".join(f.describe() for f in free) + ".",
                "Load with --params FILE (layered over the preset named in [meta] base).",
            ],
            context["base"],
        )
    write_json(out_dir / "calibration.json", result)
    return result


QUALITY_LIMIT = 3.0  # χ²/dof above which a fit is flagged
OUTER_SIGMA_FRACTION = 0.5  # corrected: a step below this share of σ counts as converged


def fit_quality(rows, chi2_per_dof, parameters) -> dict:
    """``{"chi2_per_dof", "warning", "worst", "at_bound"}``: the fit's honesty block (the report
    shows a badge from it). ``worst``: the three targets with the largest |residual| after."""
    ranked = sorted(
        (r for r in rows if math.isfinite(r["residual_after"])),
        key=lambda r: -abs(r["residual_after"]),
    )
    worst = [
        {
            "case": r["case"],
            "target": target_label(r),
            "measured": r["target"],
            "predicted": r["after"],
            "unit": r["unit"],
            "residual_sigma": r["residual_after"],
        }
        for r in ranked[:3]
    ]
    at_bound = [n for n, p in parameters.items() if p.get("at_bound")]
    problems = []
    if chi2_per_dof is not None and chi2_per_dof > QUALITY_LIMIT:
        problems.append(
            f"chi2/dof {chi2_per_dof:.3g} > {QUALITY_LIMIT:g}: the model does not explain the "
            "targets within their sigmas (worst: "
            + "; ".join(
                f"{w['case']} {w['target']} {w['residual_sigma']:+.1f} sigma" for w in worst
            )
            + ")"
        )
    if at_bound:
        problems.append(f"at a bound: {', '.join(at_bound)} (widen --bounds or check the data)")
    return {
        "chi2_per_dof": chi2_per_dof,
        "limit": QUALITY_LIMIT,
        "warning": "; ".join(problems) or None,
        "worst": worst,
        "at_bound": at_bound,
    }


def target_label(row) -> str:
    """What a target row (:data:`CASE_KEYS`) measures, e.g. ``clutch frequency``, ``order 3
    critical speed``; a clutch frequency read from another order than the firing order says
    which (``clutch frequency (order 1.5)``)."""
    if row["quantity"] == "frequency":
        order = row.get("order")
        if row["mode"] == "clutch" and order and float(order) != 3.0:
            return f"clutch frequency (order {float(order):g})"
        return f"{row['mode']} frequency"
    if row["quantity"] == "damping":
        return f"{row['mode']} damping ratio"
    if row["quantity"] == "amplitude":
        return f"order {row['order']:g} peak at {row['location']}"
    if row["quantity"] == "critical_speed":
        return f"order {row['order']:g} critical speed"
    return row["quantity"]


def _prior_cost(free, values) -> float:
    return float(
        sum(
            ((v - f.prior[0]) / f.prior[1]) ** 2
            for f, v in zip(free, values, strict=True)
            if f.prior
        )
    )
