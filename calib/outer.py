"""The corrected surrogate's outer loop: output space mapping with a Broyden slope.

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
        results = runs.run([(free, values, m) for m in models])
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
    mask = _slope_mask(base, free, models, sigma)
    plain = _plain_rows(models, bounds, n_obs)
    install(x, nl, lin, slope)
    cost = nl_cost(nl)
    change = math.inf
    converged = False
    for k in range(1, max(1, settings.outer_iterations) + 1):
        x_new, change, small = _inner_fit(base, free, models, x, settings, executor)
        nl_new, lin_new = simulate(x_new)
        cost_new = nl_cost(nl_new)
        dz = (x_new - x) / reference
        mismatch = (nl_new - lin_new) - (nl - lin)
        ok = np.isfinite(mismatch)
        if cost_new > cost * (1 + 1e-6) and k > 1:
            slope[:] = 0.0  # the slope misled this step: back to the plain correction
        elif dz @ dz > 0:
            _broyden(slope, np.where(ok, mismatch, 0.0), dz, mask, plain)
        x, nl, lin, cost = x_new, nl_new, lin_new, cost_new
        install(x, nl, lin, slope)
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


def _slope_mask(base, free, models, sigma) -> np.ndarray:
    """Sparse Broyden: a target's slope may only involve parameters the linear model says it
    depends on (a 100 % change moves it by >= 0.1 sigma), so noise of a tracked prediction is
    never read as a sensitivity to a parameter it does not see."""
    linear = Objective(base, free, models)
    saved = [(m.corrections, m.slope) for m in models]
    for m in models:
        m.corrections, m.slope = None, None
    jac = linear.prediction_jacobian(linear.z0) / sigma[:, None]
    for m, (c, sl) in zip(models, saved, strict=True):
        m.corrections, m.slope = c, sl
    return np.abs(np.nan_to_num(jac)) >= 0.1


def _plain_rows(models, bounds, n_obs: int) -> np.ndarray:
    """A tip-in's shuffle keeps the plain correction: its nonlinear − linear difference hardly
    changes with the parameters, and rank-one slopes read from the matrix-pencil estimates'
    scatter misled the fit (the sample campaign drifted for six re-simulations, then the joint
    fit moved on; with plain corrections it converges in three)."""
    plain = np.zeros(n_obs, dtype=bool)
    for i, m in enumerate(models):
        if m.case.kind == "tip_in":
            plain[bounds[i] : bounds[i + 1]] = True
    return plain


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


def _broyden(slope, mismatch, dz, mask, plain) -> None:
    """Broyden's rank-one update of ``slope`` in place, each row with its own parameters'
    step only (``mask``), none for the ``plain`` rows."""
    update = mismatch - slope @ dz
    dzm = mask * dz[None, :]
    norms = np.sum(dzm**2, axis=1)
    rows = (norms > 0) & ~plain
    slope[rows] += update[rows, None] * dzm[rows] / norms[rows, None]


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
