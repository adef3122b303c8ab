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
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .case_fits import finite_or_none, fit_case_task
from .errors import CalibrationError
from .free import (
    apply_bounds,
    apply_priors,
    check_start,
    default_free_names,
    parse_free,
)
from .nuisance import install as install_nuisance
from .nuisance import split_stderr, with_prior_overrides
from .objective import Objective, identifiable, uncertainty
from .optimizers import METHODS, optimise
from .outer import space_mapping
from .predict import FIDELITIES, CaseModel, case_parameters, supports
from .result import CalibrationResult
from .schedule import CorrectionRuns, surrogate_on_workers
from .targets import TargetSet
from .writing import (
    format_value,
    history_rows,
    write_convergence,
    write_outputs,
)

CALIBRATION_METHODS = ("lsq", "de", "anneal", "pso")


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
    posterior_steps: int = 5000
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
        from torsion.fileio import write_json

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
    if settings.fidelity == "corrected":  # the surrogate's evaluations (calib.schedule)
        parallel = surrogate_on_workers(models, executor)
    else:
        parallel = settings.fidelity in ("response", "nonlinear") or executor.kind == "dask"
    try:
        run = CalibrationRun(
            base=base,
            targets=targets,
            models=models,
            free=free,
            settings=settings,
            out_dir=out_dir,
            executor=executor,
            report=report,
            warnings=warnings,
            unused=unused,
            started=started,
            user_free=user_free,
            parallel=parallel,
        )
        return run.execute()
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


@dataclass
class CalibrationRun:
    """One calibration under way: what it fits, what it has found so far (the per-case fits,
    the joint fit, the corrected surrogate's outer loop, the nuisance parameters, the
    posterior) and where it writes (:mod:`calib.writing` reads it). :meth:`execute` runs it."""

    base: Any
    targets: TargetSet
    models: list
    free: list
    settings: Settings
    out_dir: Path
    executor: Any
    report: Reporter
    warnings: list[str]
    unused: list
    started: float
    user_free: bool = False
    parallel: bool = False
    dropped: list[str] = field(default_factory=list)
    before: np.ndarray | None = None
    fingerprint: str = ""
    case_fits: dict = field(default_factory=dict)
    joint: dict | None = None
    joint_history: list = field(default_factory=list)
    outer: dict | None = None
    nuisance: dict | None = None
    posterior: dict | None = None
    warm: dict | None = None
    runs: CorrectionRuns | None = None  # the like-for-like runs, each simulated once

    def __post_init__(self) -> None:
        if self.runs is None:
            self.runs = CorrectionRuns(self.executor, self.base)

    @property
    def state_dir(self) -> Path:
        return self.out_dir / "state"

    @property
    def executor_text(self) -> str:
        return self.executor.describe()

    def objective(self) -> Objective:
        return Objective(self.base, self.free, self.models, self.executor, self.parallel)

    def execute(self) -> CalibrationResult:
        self.choose_free()
        if self.settings.nuisance:
            self.nuisance = install_nuisance(
                self.base,
                self.free,
                self.models,
                self.settings.fidelity,
                self.executor,
                self.report,
                self.runs if self.settings.fidelity == "corrected" else None,
            )
            for key in self.nuisance["unstated"]:
                self.warnings.append(f"{key}: no prior sd in the parameter set; taken as exact")
        self.fingerprint = _fingerprint(
            self.base, self.targets, self.free, self.settings, self.models
        )
        if not self.settings.resume and self.state_dir.is_dir():
            for stale in self.state_dir.glob("*.json"):
                stale.unlink()
        self.report(
            f"{len(self.models)} case(s), {len(self.targets.observations)} target(s); fidelity "
            f"{self.settings.fidelity}, method {self.settings.method}; free: "
            f"{', '.join(f.describe() for f in self.free)}; evaluations on {self.executor_text}"
            + ("" if self.parallel else " (surrogate evaluations serial in this process)")
        )
        joint = self.start()
        if self.settings.fits in ("both", "cases") and len(self.models) > 1:
            self.fit_cases()
        if self.settings.fits in ("both", "joint") or len(self.models) == 1:
            self.fit_joint(joint)
        return self.finish()

    def choose_free(self) -> None:
        """The default free set keeps what all the targets determine (to within its own size:
        a set the campaign determines only together, half-shafts and tyres beside the damper
        from a run-up and a tip-in, is fitted together); a user's ``--free`` is taken as
        given."""
        if self.user_free:
            return
        joint = self.objective()
        keep = identifiable(
            joint, jac=joint.jacobian(joint.z0), max_relative=JOINT_MAX_RELATIVE_STDERR
        )
        if len(keep) == len(self.free):
            return
        self.dropped = [f.name for j, f in enumerate(self.free) if j not in keep]
        for name in self.dropped:
            self.warnings.append(
                f"{name}: not determined by these targets (default free set); kept at its "
                "initial value"
            )
        self.free = [self.free[j] for j in keep]
        if not self.free:
            raise CalibrationError(
                "these targets determine none of the default free parameters; name them "
                "with --free (and regularise with --prior)"
            )

    def start(self) -> Objective:
        """The joint objective to polish: after the corrected surrogate's outer loop (its last
        inner fit is the final surrogate's joint fit: start there, the per-case fits too)."""
        joint = self.objective()
        if self.settings.fidelity != "corrected":
            self.before = joint.predictions(joint.z0)
            return joint
        self.outer = space_mapping(
            self.base, self.free, self.models, self.settings, self.executor, self.report, self.runs
        )
        joint = self.objective()
        values = np.asarray(self.outer["values"])
        joint.z0 = np.clip(values / joint.reference, joint.lower, joint.upper)
        self.warm = {f.name: float(v) for f, v in zip(self.free, values, strict=True)}
        self.before = np.asarray(self.outer["before"], dtype=float)
        for name in self.outer["failed"]:
            self.warnings.append(
                f"{name}: the nonlinear like-for-like prediction failed; its targets use the "
                "linear model without a correction"
            )
        return joint

    def fit_cases(self) -> None:
        """Every case alone (resumed from ``state/`` where finished), spread over the workers
        whenever there are several, results written as they come."""
        settings = self.settings
        method = settings.case_method or settings.method
        todo = []
        for model in self.models:
            state = StateFile(self.state_dir / f"case_{model.case.name}.json", self.fingerprint)
            done = state.load() if settings.resume else None
            if done is not None:
                self.case_fits[model.case.name] = done
                self.report(f"[case {model.case.name}] finished before; skipped (--resume)")
            else:
                todo.append(model)
        tasks = [
            (self.base, self.free, m, method, settings.seed, settings.options(), self.warm)
            for m in todo
        ]
        spread = (
            self.parallel
            or getattr(self.executor, "workers", 1) > 1
            or getattr(self.executor, "kind", "") == "serial"  # the serial executor times tasks
        )
        runner = self.executor if spread and len(tasks) > 1 else None
        iterator = (
            runner.as_completed(fit_case_task, tasks)
            if runner is not None
            else ((i, fit_case_task(t)) for i, t in enumerate(tasks))
        )
        finished = len(self.case_fits)
        for _, result in iterator:
            finished += 1
            name = result["case"]
            self.case_fits[name] = result
            StateFile(self.state_dir / f"case_{name}.json", self.fingerprint).save(result)
            fitted = ", ".join(
                f"{k} {format_value(self.free, k, v['value'])}" for k, v in result["free"].items()
            )
            self.report(
                f"[case {finished}/{len(self.models)} {name}] {method}: cost "
                f"{result['cost_before']:.4g} -> {result['cost']:.4g} in "
                f"{result['evaluations']} evaluations ({result['elapsed_s']:.2f} s)"
                + (f"; {fitted}" if fitted else f"; {result['message']}")
            )
            write_outputs(self, status="running")
        order = [m.case.name for m in self.models]  # the cases' order, however they finished
        self.case_fits = {n: self.case_fits[n] for n in order if n in self.case_fits}

    def fit_joint(self, joint: Objective) -> None:
        state = StateFile(self.state_dir / "joint.json", self.fingerprint)
        done = state.load() if self.settings.resume else None
        if done is not None:
            self.report("[joint] finished before; skipped (--resume)")
            self.joint = done
        else:
            self.joint = _joint_fit(joint, self)
            state.save(self.joint)
        if self.settings.posterior:
            from .posterior import run_posterior

            self.posterior = run_posterior(
                joint, self.joint, self.settings, self.executor, self.out_dir, self.report
            )
            self.warnings.extend(self.posterior["warnings"])

    def finish(self) -> CalibrationResult:
        result = write_outputs(self, status="done")
        added = [f"misfit: {text}" for text in result.misfit]
        if result.quality.warning:
            added.append(f"fit quality: {result.quality.warning}")
        if added:
            self.warnings.extend(added)
            result = write_outputs(self, status="done")
            for text in added:
                self.report(f"WARNING {text}")
        self.report(
            f"done: cost {result.cost_before:.4g} -> {result.cost:.4g}; wrote {self.out_dir}"
        )
        return result


def _joint_fit(joint: Objective, run: CalibrationRun) -> dict:
    settings, report = run.settings, run.report
    started = time.perf_counter()
    checkpoint = StateFile(run.state_dir / "joint_checkpoint.json", run.fingerprint)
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
        run.joint_history = live
        text = ", ".join(
            f"{f.name} {format_value(joint.free, f.name, v)}"
            for f, v in zip(joint.free, values, strict=True)
        )
        report(
            f"[joint] iteration {iteration}{total}: best cost {best:.5g} ({evaluations} "
            f"evaluations, {time.perf_counter() - started:.1f} s); {text}"
        )
        write_convergence(run)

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
        "stderr": [finite_or_none(s) for s in unc["stderr"]],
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
