"""The one objective every optimiser works on.

Residuals, one per observation, ``r = (model − target) / sigma``, and one per Gaussian prior,
``(value − mean) / sd``; the cost is ``Σ r²`` (χ²). A prediction the model cannot make (no such
mode, a diverged simulation) gives a residual of ``PENALTY`` (100 σ).

The optimisers see normalised coordinates ``z = value / reference`` (the initial value, or 1 for
a common factor), so that every coordinate is of order one. Evaluations of several points (a
swarm, a population, the columns of a finite-difference Jacobian) go to the executor as one
task per point and case when the objective is ``parallel``, all submitted before the first is
awaited; modal evaluations stay in this process (a modal solve costs about a millisecond, less
than shipping it to a worker). The base parameters, free set and case models are shared with
the executor once per objective (scattered to every dask worker; the tasks carry only the
values and a case index).

Predictions are remembered per point (the simulations are deterministic), so the uncertainty
and the final predictions at a point the optimiser has evaluated, with its Jacobian, cost no
new simulation. An objective assumes its case models do not change: make a new one after
changing them (the corrected surrogate's outer loop does).

Speculation (``speculate``, on by default for a parallel objective): a single point asked for
(a least-squares trial step, the initial predictions) is submitted together with as many of its
forward-difference neighbours as there are otherwise idle workers (``workers // cases − 1``),
the Jacobian columns the optimiser asks for next when the step is accepted. With one free
parameter on two workers an iteration then costs one simulation's time instead of two. A
speculative result is only a remembered prediction: it is counted as an evaluation, and can be
the best point, only when the optimiser asks for it, in the same order as without speculation,
so a parallel fit takes the same steps, evaluations and result as a serial one.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable

import numpy as np

from .free import FreeParameter, apply, start_vector
from .predict import CaseModel, predict

PENALTY = 100.0
CACHE_POINTS = 4096  # predictions remembered per objective (oldest forgotten first)
MIN_SENSITIVITY = 1.0  # residual norm per 100 % change for a parameter to count as determined
# a kept parameter's standard error (with the others kept), relative to its value, at most this:
# the targets pin it to half its size or better, else a fit would roam towards a bound
MAX_RELATIVE_STDERR = 0.5
DIFF_STEP = {"modal": 1e-4, "response": 1e-3, "nonlinear": 2e-2, "corrected": 1e-3}
# least-squares termination (relative step and cost change): a simulated run-up tracked on a
# 5 rpm grid does not resolve changes below about 1e-3
TOLERANCE = {"modal": 1e-8, "response": 1e-6, "nonlinear": 1e-3, "corrected": 1e-6}


class BaseObjective:
    """Residual bookkeeping shared by every objective: normalised coordinates, bounds, priors,
    the evaluation counter and the best point so far. Subclasses give ``predictions_many``."""

    def _setup(self, names, initial, lower, upper, reference, y, sigma, priors):
        """The coordinates (``reference`` normalises them), bounds, targets and priors; the
        finite-difference step is ``diff_step`` (set after), the noise none until
        :meth:`set_noise`."""
        self.names = list(names)
        self.reference = np.asarray(reference, dtype=float)
        self.lower = np.asarray(lower, dtype=float) / self.reference
        self.upper = np.asarray(upper, dtype=float) / self.reference
        self.z0 = np.clip(np.asarray(initial, dtype=float), lower, upper) / self.reference
        self.y = np.asarray(y, dtype=float)
        self.sigma = np.asarray(sigma, dtype=float)
        self.priors = list(priors)  # (index, (mean, sd)) in values
        self.diff_step = 1e-6
        self.tolerance = 1e-8
        self.evaluations = 0
        self.best_cost = math.inf
        self.best_z = self.z0.copy()
        self.started = time.perf_counter()
        self.on_evaluation: Callable[[int, float], None] | None = None
        self._last: tuple[bytes, np.ndarray] | None = None
        self.counted = np.ones(len(self.y), dtype=bool)
        self.set_noise(None)

    def set_noise(self, noise, counted=None) -> None:
        """The data's covariance beyond the independent sigmas: ``noise`` (observations ×
        nuisance parameters) holds each unfreed parameter's one-sd effect on every prediction,
        so that ``C = diag(sigma²) + noise noiseᵀ`` (:mod:`calib.nuisance`). The residuals are
        then whitened, ``r = L⁻¹ (prediction − y)`` with ``C = L Lᵀ``: a generalised
        least-squares fit, with the nuisance parameters marginalised in the linearised Gaussian
        sense. ``counted``: the observations that count (a derived one, the critical speed of
        a resonance whose frequency is a target, is predicted and shown but not counted)."""
        if counted is not None:
            self.counted = np.asarray(counted, dtype=bool)
        self.noise = None if noise is None else np.asarray(noise, dtype=float)
        self._whiten = None
        if self.noise is not None and self.noise.size:
            c = self.counted
            d = self.noise[c]
            cov = np.diag(self.sigma[c] ** 2) + d @ d.T
            self._whiten = np.linalg.inv(np.linalg.cholesky(cov))

    def data_covariance(self) -> np.ndarray:
        """``C`` of the counted observations (see :meth:`set_noise`)."""
        c = self.counted
        cov = np.diag(self.sigma[c] ** 2)
        if self.noise is not None and self.noise.size:
            cov = cov + self.noise[c] @ self.noise[c].T
        return cov

    @property
    def n_data(self) -> int:
        """Residuals of observations (the counted ones), before the prior residuals."""
        return int(np.count_nonzero(self.counted))

    def values(self, z) -> np.ndarray:
        """Parameter values (SI, or factors) at the normalised coordinates ``z``."""
        return np.asarray(z, dtype=float) * self.reference

    def predictions_many(self, zs) -> list[np.ndarray]:
        raise NotImplementedError

    def data_residuals(self, prediction: np.ndarray) -> np.ndarray:
        """The counted observations' residuals, ``(prediction − y) / sigma`` or whitened by the
        data covariance; a prediction that could not be made counts ``PENALTY`` sigmas."""
        raw = np.asarray(prediction, dtype=float) - self.y
        raw = np.where(np.isfinite(raw), raw, PENALTY * self.sigma)[self.counted]
        if self._whiten is None:
            return raw / self.sigma[self.counted]
        return self._whiten @ raw

    def residuals_from(self, prediction: np.ndarray, z) -> np.ndarray:
        r = self.data_residuals(prediction)
        if self.priors:
            x = self.values(z)
            extra = [(x[j] - mean) / sd for j, (mean, sd) in self.priors]
            r = np.concatenate([r, extra])
        return r

    def residuals_many(self, zs) -> list[np.ndarray]:
        zs = [np.asarray(z, dtype=float) for z in zs]
        preds = self.predictions_many(zs)
        out = []
        for z, p in zip(zs, preds, strict=True):
            r = self.residuals_from(p, z)
            out.append(r)
            self.evaluations += 1
            cost = float(r @ r)
            if cost < self.best_cost:
                self.best_cost, self.best_z = cost, z.copy()
            if self.on_evaluation is not None:
                self.on_evaluation(self.evaluations, self.best_cost)
        if zs:
            self._last = (zs[-1].tobytes(), out[-1])
        return out

    def prefetch(self, zs) -> None:
        """Start evaluating ``zs`` where spare workers exist (a no-op in this process)."""

    def spare_points(self) -> int:
        """How many points beyond one can be evaluated at no extra wall time (idle workers)."""
        return 0

    def _speculate(self, z) -> None:
        spare = min(len(z), self.spare_points())
        if spare > 0:
            self.prefetch([z, *self.difference_points(z)[0][:spare]])

    def residuals(self, z) -> np.ndarray:
        z = np.asarray(z, dtype=float)
        if self._last is not None and self._last[0] == z.tobytes():
            return self._last[1]
        self._speculate(z)
        return self.residuals_many([z])[0]

    def cost(self, z) -> float:
        r = self.residuals(z)
        return float(r @ r)

    def cost_many(self, zs) -> list[float]:
        return [float(r @ r) for r in self.residuals_many(list(zs))]

    def predictions(self, z) -> np.ndarray:
        z = np.asarray(z, dtype=float)
        self._speculate(z)
        return self.predictions_many([z])[0]

    # ---- derivatives -----------------------------------------------------------------------
    def difference_points(self, z) -> tuple[list[np.ndarray], list[float]]:
        """The forward-difference points of the Jacobian at ``z`` and their steps (towards the
        inside of the bounds)."""
        z = np.asarray(z, dtype=float)
        steps, points = [], []
        for j in range(len(z)):
            h = self.diff_step * max(1.0, abs(z[j]))
            if z[j] + h > self.upper[j]:
                h = -h
            point = z.copy()
            point[j] += h
            steps.append(h)
            points.append(point)
        return points, steps

    def prediction_jacobian(self, z) -> np.ndarray:
        """d prediction / dz of every observation (counted or derived), by the forward
        differences of :meth:`jacobian` (remembered predictions cost nothing again)."""
        z = np.asarray(z, dtype=float)
        p0 = self.predictions_many([z])[0]
        points, steps = self.difference_points(z)
        ps = self.predictions_many(points)
        return np.column_stack([(p - p0) / h for p, h in zip(ps, steps, strict=True)])

    def jacobian(self, z, r0: np.ndarray | None = None) -> np.ndarray:
        """Forward differences in z (steps towards the inside of the bounds), the columns
        evaluated together (in parallel when the objective is parallel)."""
        z = np.asarray(z, dtype=float)
        if r0 is None:
            r0 = self.residuals(z)
        points, steps = self.difference_points(z)
        rs = self.residuals_many(points)
        return np.column_stack([(r - r0) / h for r, h in zip(rs, steps, strict=True)])


class FunctionObjective(BaseObjective):
    """An objective over a plain model ``predict(values) -> array`` (targets ``y``, ``sigma``).

    For closed-form problems and models outside the workbench; evaluated in this process.
    """

    def __init__(self, predict, y, sigma, initial, lower, upper, names=None, priors=()):
        initial = np.asarray(initial, dtype=float)
        reference = np.where(initial != 0, np.abs(initial), 1.0)
        names = names or [f"x{j}" for j in range(len(initial))]
        self._predict = predict
        self._setup(names, initial, lower, upper, reference, y, sigma, priors)

    def predictions_many(self, zs) -> list[np.ndarray]:
        return [np.asarray(self._predict(self.values(z)), dtype=float) for z in zs]


class Objective(BaseObjective):
    """Targets of a calibration against the model, one :class:`CaseModel` per case."""

    def __init__(
        self,
        base,
        free: list[FreeParameter],
        models: list[CaseModel],
        executor=None,
        parallel: bool = False,
    ):
        self.base = base
        self.free = list(free)
        self.models = list(models)
        self.executor = executor
        self.parallel = bool(parallel and executor is not None and executor.workers > 1)
        self.observations = [o for m in self.models for o in m.observations]
        fidelities = {m.fidelity for m in self.models}
        self.fidelity = fidelities.pop() if len(fidelities) == 1 else "nonlinear"
        self._setup(
            [f.name for f in self.free],
            start_vector(self.free),
            [f.lower for f in self.free],
            [f.upper for f in self.free],
            [f.reference for f in self.free],
            [o.value for o in self.observations],
            [o.sigma for o in self.observations],
            [(j, f.prior) for j, f in enumerate(self.free) if f.prior is not None],
        )
        self.diff_step = DIFF_STEP[self.fidelity]
        self.counted = np.array([not o.derived for o in self.observations], dtype=bool)
        blocks = [m.noise for m in self.models]
        if any(b is not None for b in blocks):
            q = max(b.shape[1] for b in blocks if b is not None)
            blocks = [
                np.zeros((len(m.observations), q)) if b is None else b
                for m, b in zip(self.models, blocks, strict=True)
            ]
            self.set_noise(np.vstack(blocks))
        else:
            self.set_noise(None)
        self.tolerance = TOLERANCE[self.fidelity]
        self.speculate = True
        # simulations run (tasks, or cases computed here) and rounds: how many of them follow
        # one another (a batch of tasks on the executor's workers costs ceil(tasks / workers))
        self.simulations = 0
        self.rounds = 0
        self._shared = None
        self._cache: dict[bytes, tuple[bool, list]] = {}

    def parameters(self, z, origin: str = "calibration"):
        return apply(self.base, self.free, self.values(z), origin)

    # ---- evaluation ------------------------------------------------------------------------
    def spare_points(self) -> int:
        if not (self.parallel and self.speculate):
            return 0
        return max(0, self.executor.workers // max(1, len(self.models)) - 1)

    def _task_data(self):
        if self._shared is None:
            self._shared = self.executor.share((self.base, self.free, self.models))
        return self._shared

    def _remember(self, key: bytes, entry) -> None:
        self._cache[key] = entry
        while len(self._cache) > CACHE_POINTS:
            self._cache.pop(next(iter(self._cache)))

    def prefetch(self, zs) -> None:
        """Submit the points of ``zs`` not evaluated or under way yet (one task per point and
        case) without waiting for them."""
        if not self.parallel:
            return
        new = []
        for z in zs:
            x = self.values(z)
            key = x.tobytes()
            if key not in self._cache and all(key != k for k, _ in new):
                new.append((key, x))
        if not new:
            return
        shared = self._task_data()
        k = len(self.models)
        calls = [(shared, x, i) for _, x in new for i in range(k)]
        handles = self.executor.submit(predict_shared, calls)
        self.simulations += len(calls)
        self.rounds += -(-len(calls) // max(1, self.executor.workers))
        for n, (key, _) in enumerate(new):
            self._remember(key, (False, handles[n * k : (n + 1) * k]))

    def _parts(self, x: np.ndarray) -> list[np.ndarray]:
        """Each case's predictions at ``x``: remembered, awaited or computed here."""
        key = x.tobytes()
        done, parts = self._cache.get(key, (False, None))
        if parts is None:
            params = apply(self.base, self.free, x)
            parts = [predict(params, m) for m in self.models]
            self.simulations += len(self.models)
            self.rounds += len(self.models)
        elif not done:
            parts = [np.asarray(h.result(), dtype=float) for h in parts]
        self._remember(key, (True, parts))
        return parts

    def predictions_many(self, zs) -> list[np.ndarray]:
        xs = [self.values(z) for z in zs]
        if self.parallel:
            self.prefetch(zs)  # every task under way before the first is awaited
        out = []
        for x in xs:
            parts = self._parts(x)
            out.append(np.concatenate(parts) if parts else np.zeros(0))
        return out


def predict_shared(shared, values, index: int) -> np.ndarray:
    """Worker entry: the predictions of case ``index`` at ``values``; ``shared`` is the
    objective's ``(base parameters, free parameters, case models)``, sent once per objective."""
    base, free, models = shared
    return predict(apply(base, free, values), models[index])


def uncertainty(objective: Objective, z, jac: np.ndarray | None = None) -> dict:
    """Standard errors and correlations from the Jacobian at ``z``.

    ``cov_z = (Jᵀ J)⁻¹`` of the σ-weighted residuals (the targets' sigmas, priors included) —
    the covariance if the sigmas are right — multiplied by ``max(1, χ² / (m − n))`` (the
    Birge ratio squared) when the fit is worse than the sigmas say, never shrunk below them.
    Directions the targets do not determine (singular values below 1e-8 of the largest) give an
    infinite standard error to every parameter they involve.
    """
    z = np.asarray(z, dtype=float)
    r = objective.residuals(z)
    if jac is None:
        jac = objective.jacobian(z, r)
    m, n = jac.shape
    chi2 = float(r @ r)
    dof = m - n
    scale = max(1.0, chi2 / dof) if dof > 0 else 1.0
    if n == 0:
        return {"cov": np.zeros((0, 0)), "stderr": np.zeros(0), "corr": np.zeros((0, 0))}
    _, s, vt = np.linalg.svd(jac, full_matrices=False)
    good = s > 1e-8 * (s.max() if s.size and s.max() > 0 else 1.0)
    inv = np.where(good, 1.0 / np.where(good, s, 1.0) ** 2, 0.0)
    cov_z = (vt.T * inv) @ vt * scale
    free_dirs = vt[~good]
    undetermined = np.any(np.abs(free_dirs) > 1e-6, axis=0) if len(free_dirs) else np.zeros(n, bool)
    ref = objective.reference
    cov = cov_z * np.outer(ref, ref)
    stderr = np.sqrt(np.maximum(np.diag(cov), 0.0))
    stderr = np.where(undetermined, np.inf, stderr)
    with np.errstate(invalid="ignore", divide="ignore"):
        sd = np.sqrt(np.maximum(np.diag(cov), 0.0))
        corr = cov / np.outer(sd, sd)
    corr = np.where(np.isfinite(corr), corr, np.nan)
    for j in range(n):
        corr[j, j] = 1.0
    return {
        "cov": cov,
        "stderr": stderr,
        "corr": corr,
        "chi2": chi2,
        "dof": dof,
        "scale": scale,
        "undetermined": [objective.names[j] for j in range(n) if undetermined[j]],
        "jacobian": jac,
    }


SUBSET_SEARCH_MAX = 12  # free parameters up to which every subset is tried (2^12 small SVDs)
SUBSET_TOLERANCE = 1.5  # sets within this factor of the best worst stderr count as equally good


def identifiable(
    objective: Objective,
    order: list[int] | None = None,
    jac=None,
    max_relative: float = MAX_RELATIVE_STDERR,
) -> list[int]:
    """Indices of the free parameters the data residuals determine.

    A set of parameters is determined when a 100 % change of each moves the σ-weighted
    residuals by at least ``MIN_SENSITIVITY`` (norm; 1: the targets determine it to better than
    its own size, so a case does not drive a parameter it hardly sees to a bound), their
    (normalised) Jacobian columns keep the smallest singular value above 1e-3 of the largest,
    and every one's linearised standard error stays within ``max_relative`` of its value
    (a tip-in's shuffle frequency and damping see the damper stiffness a little: beside the
    half-shafts they would "determine" it to ±220 % and send it to a bound).

    The largest such set is taken, and of equally large ones the best determined (smallest
    worst relative standard error; within ``SUBSET_TOLERANCE`` of the best, the first in the
    free set's order): every subset is tried up to ``SUBSET_SEARCH_MAX`` parameters. A greedy
    choice, best-seen parameter first, could keep two parameters one pair of targets barely
    separates (half-shafts and tyre relaxation length from one shuffle) and drop the one
    another target pins (the viscous damping from a peak amplitude). With ``order`` (or more
    parameters) the greedy choice in that order. Used for per-case fits and the default free
    set (one clutch-mode frequency cannot tell a damper stiffness from a half-shaft factor).
    """
    from itertools import combinations

    z = objective.z0
    if jac is None:
        jac = objective.jacobian(z)
    jac = jac[: objective.n_data]
    n = jac.shape[1]
    norms = np.linalg.norm(jac, axis=0)
    # relative to the value, or to half the bounds' span for a value near zero
    half_span = 0.5 * (objective.upper - objective.lower)
    size = np.maximum(np.where(np.abs(z) > 1e-6, np.abs(z), half_span), 1e-12)

    def worst_stderr(cols: list[int]) -> float:
        """The largest relative standard error of ``cols``, inf when they are not determined."""
        if len(cols) > jac.shape[0] or any(norms[j] < MIN_SENSITIVITY for j in cols):
            return math.inf
        a = jac[:, cols] / norms[cols]
        s = np.linalg.svd(a, compute_uv=False)
        if not s.min() > 1e-3 * s.max():
            return math.inf
        cov = np.linalg.pinv(jac[:, cols].T @ jac[:, cols])
        relative = np.sqrt(np.clip(np.diag(cov), 0.0, None)) / size[cols]
        worst = float(np.max(relative))
        return worst if worst <= max_relative else math.inf

    if order is None and n <= SUBSET_SEARCH_MAX:
        candidates = [j for j in range(n) if norms[j] >= MIN_SENSITIVITY]
        for k in range(min(len(candidates), jac.shape[0]), 0, -1):
            scored = [(worst_stderr(list(cols)), cols) for cols in combinations(candidates, k)]
            scored = [(w, cols) for w, cols in scored if math.isfinite(w)]
            if scored:
                # of sets determined about as well as the best, the first in the free set's
                # order (the default set lists half-shafts before the tyre: README)
                best = min(w for w, _ in scored)
                return sorted(min(c for w, c in scored if w <= SUBSET_TOLERANCE * best))
        return []
    if order is None:  # the best-seen parameter first: it is the one these targets are about
        order = sorted(range(n), key=lambda j: -float(norms[j]))
    kept: list[int] = []
    for j in order:
        if math.isfinite(worst_stderr([*kept, j])):
            kept.append(j)
    return sorted(kept)  # in the free set's order
