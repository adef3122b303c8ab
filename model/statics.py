"""The solvers of the simulation's initial statics: a damped Gauss-Newton solver (numpy only) and
scipy's least squares as its fallback; :func:`torsion.model.nonlinear.solve_statics` chains
them for :meth:`torsion.model.nonlinear.Simulator.initial_state`."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

STATICS_TOLERANCE = 1e-6  # largest residual of the statics [kN m] (1 N m)


def damped_gauss_newton(
    fun: Callable[[np.ndarray], np.ndarray], x0: np.ndarray, max_iter: int = 60
) -> tuple[np.ndarray, np.ndarray]:
    """Least-squares root of ``fun`` near ``x0`` (numpy only): damped Gauss-Newton, with
    Levenberg-Marquardt steps where the Gauss-Newton direction does not descend.

    Each iteration takes a forward-difference Jacobian (step sqrt(eps) max(1, |x|), as scipy's
    ``2-point``) and the Gauss-Newton step (least squares, so also for a singular Jacobian: a
    mesh inside its backlash), halved until the sum of squares falls. Where 20 halvings do not,
    it takes Levenberg-Marquardt steps with Marquardt's scaling (the damping scaled by the
    Jacobian's column norms), solved as the least-squares problem [J; sqrt(λ) D] dx = [-r; 0]
    (no squared condition number), λ rising tenfold until the sum of squares falls. (Pure LM
    creeps on the statics of a soft damper: 7700 evaluations where this needs 140.) Ends when
    the residual is zero, the step is below 1e-15 relative (machine precision), or nothing
    lowers the sum of squares (λ past 1e12: stalled). Returns (x, fun(x)) of the best point.
    """
    x = np.array(x0, dtype=float)
    r = np.asarray(fun(x), dtype=float)
    cost = float(r @ r)
    lam = 1e-3
    m = x.size
    eps = np.sqrt(np.finfo(float).eps)

    def trial(dx):
        r_new = np.asarray(fun(x + dx), dtype=float)
        cost_new = float(r_new @ r_new)
        return (r_new, cost_new) if np.isfinite(cost_new) and cost_new < cost else None

    for _ in range(max_iter):
        if cost == 0.0 or not np.isfinite(cost):
            break
        jac = np.empty((r.size, m))
        for j in range(m):
            h = eps * max(1.0, abs(x[j]))
            xj = x.copy()
            xj[j] += h
            jac[:, j] = (np.asarray(fun(xj), dtype=float) - r) / h
        newton = np.linalg.lstsq(jac, -r, rcond=None)[0]
        step, better = newton, None
        for _halving in range(20):
            better = trial(step)
            if better is not None:
                break
            step = 0.5 * step
        if better is None:
            scale = np.sqrt(np.sum(jac * jac, axis=0))
            scale[scale == 0.0] = 1.0
            rhs = np.concatenate([-r, np.zeros(m)])
            while better is None and lam <= 1e12:
                system = np.vstack([jac, np.diag(np.sqrt(lam) * scale)])
                step = np.linalg.lstsq(system, rhs, rcond=None)[0]
                better = trial(step)
                lam = max(lam / 10.0, 1e-12) if better is not None else 10.0 * lam
            if better is None:
                break
        x = x + step
        r, cost = better
        if np.max(np.abs(step)) <= 1e-15 * (1.0 + np.max(np.abs(x))):
            break
    return x, r


def scipy_statics(
    residual: Callable[[np.ndarray], np.ndarray], guess: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The fallback of :func:`solve_statics`: scipy's trf, lm, dogbox in turn."""
    from scipy.optimize import least_squares

    for options in (
        {"method": "trf", "x_scale": "jac"},
        {"method": "lm"},
        {"method": "dogbox"},
    ):
        solution = least_squares(residual, guess, xtol=1e-15, ftol=1e-15, gtol=1e-15, **options)
        if np.max(np.abs(solution.fun)) <= STATICS_TOLERANCE:
            break
    return solution.x, solution.fun
