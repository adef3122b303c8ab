"""The corrected surrogate's outer loop: output space mapping with plain corrections.

At the iterate ``x_k`` every case is simulated like its measurement (one task per case on
the executor; a process pool keeps its workers, and their compiled kernel, across
iterations) and its correction ``c_k = nonlinear(x_k) − linear(x_k)`` stored with the case.
``x_{k+1}`` minimises the χ² of ``linear(x) + c_k``. At ``x_k`` the surrogate equals the
nonlinear prediction; its Jacobian is the linear model's (the correction taken as locally
constant: it is the nonlinear model's departure from the linear one, which changes slowly with
the parameters). It stops when no parameter moves by more than ``settings.outer_tolerance``
(relative) or by more than ``OUTER_SIGMA_FRACTION`` of its standard error (smaller steps are the
noise of tracked predictions), the corrections being those of the final point, or after
``settings.outer_iterations`` re-simulations.

Until 2026-12-24 a first-order term ``D (z − z_k)`` was added, ``D`` estimated by Broyden's
rank-one updates from successive iterates. Its secants mix every parameter's step, and for a
parameter the targets barely see they put a sensitivity the model does not have into ``D``: on
the sample campaign the half-shafts came back 12 % low, "determined to 1.2 %", 17 standard
errors from the truth, because ``D`` gave the part-throttle clutch frequencies a slope to them
six times the linear (and the nonlinear) model's. With plain corrections the same campaign
gives 0.85 ± 0.078 against the truth 0.90, and the hidden trucks of issue 11 stay within
0.8 %, 1.5 % and 2.5 % (``benchmarks/README.md``).
"""

from __future__ import annotations

import math
import time

import numpy as np

from .objective import Objective, uncertainty
from .optimizers import optimise
from .writing import format_value

OUTER_SIGMA_FRACTION = 0.5  # corrected: a step below this share of σ counts as converged


def space_mapping(base, free, models, settings, executor, report, runs=None) -> dict:
    """The corrected surrogate's outer loop (module doc): the final values, corrections
    installed in ``models``, and the iterations' history. ``runs``: the calibration's
    :class:`calib.schedule.CorrectionRuns` (the nuisance stage's runs at the start values are
    the first iterate's); the cases of an iterate go to the executor longest first."""
    from .schedule import CorrectionRuns

    runs = runs if runs is not None else CorrectionRuns(executor, base)
    probe = Objective(base, free, models)
    x = probe.values(probe.z0)
    sizes = [len(m.observations) for m in models]
    bounds = np.cumsum([0, *sizes])
    history, failed = [], set()
    started = time.perf_counter()

    def simulate(values):
        results = runs.run([(free, values, m) for m in models])
        nl = np.concatenate([r[0] for r in results]) if results else np.zeros(0)
        lin = np.concatenate([r[1] for r in results]) if results else np.zeros(0)
        return nl, lin

    def install(nl, lin):
        corr = nl - lin
        for i, model in enumerate(models):
            part = slice(bounds[i], bounds[i + 1])
            c = corr[part]
            bad = ~np.isfinite(c)
            if bad.any():
                failed.add(model.case.name)
            model.corrections = np.where(bad, 0.0, c)

    def nl_cost(nl):
        r = probe.data_residuals(nl)
        return float(r @ r)

    nl, lin = simulate(x)
    before = nl.copy()
    install(nl, lin)
    cost = nl_cost(nl)
    change = math.inf
    converged = False
    for k in range(1, max(1, settings.outer_iterations) + 1):
        x_new, change, small = _inner_fit(base, free, models, x, settings, executor)
        nl_new, lin_new = simulate(x_new)
        x, nl, lin, cost = x_new, nl_new, lin_new, nl_cost(nl_new)
        install(nl, lin)
        _log_iteration(history, report, free, k, x, change, cost, started)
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


def _inner_fit(base, free, models, x, settings, executor=None) -> tuple[np.ndarray, float, bool]:
    """The fit of the current surrogate from ``x``: the new values, the largest relative move,
    and whether every move is within the tolerance or a fraction of its standard error (the
    noise of tracked predictions). Its evaluations go to the executor's workers, one task per
    case, when they are worth shipping (:func:`calib.schedule.surrogate_on_workers`)."""
    from .schedule import surrogate_on_workers

    parallel = executor is not None and surrogate_on_workers(models, executor)
    obj = Objective(base, free, models, executor if parallel else None, parallel)
    obj.z0 = np.clip(x / obj.reference, obj.lower, obj.upper)
    outcome = optimise(obj, settings.method, settings.seed, settings.options())
    x_new = obj.values(outcome.z)
    step = np.abs(x_new - x)
    change = float(np.max(step / np.maximum(np.abs(x), 1e-12 * obj.reference)))
    sd = np.asarray(uncertainty(obj, outcome.z)["stderr"], dtype=float)
    within = step <= np.where(np.isfinite(sd), OUTER_SIGMA_FRACTION * sd, 0.0)
    small = bool(np.all(within | (step <= settings.outer_tolerance * np.abs(x))))
    return x_new, change, small


def _log_iteration(history, report, free, k: int, x, change: float, cost: float, started):
    """One outer iteration into ``history`` and the progress line."""
    elapsed = time.perf_counter() - started
    history.append(
        {
            "iteration": k,
            "values": x.tolist(),
            "relative_change": change,
            "cost_nonlinear": cost,
            "elapsed_s": elapsed,
        }
    )
    text = ", ".join(
        f"{f.name} {format_value(free, f.name, v)}" for f, v in zip(free, x, strict=True)
    )
    report(
        f"[outer {k}] corrected surrogate: {text}; change {change:.2e}; nonlinear cost "
        f"{cost:.4g} ({elapsed:.1f} s)"
    )
