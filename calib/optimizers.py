"""Optimisers behind one interface: ``optimise(objective, method, seed, options)``.

=========  ================================================================================
method     what runs
=========  ================================================================================
lsq        :func:`scipy.optimize.least_squares`, trust-region reflective (``trf``) within the
           bounds, on the residual vector; forward-difference Jacobian evaluated as one batch
           (parallel when the objective is), its columns started with the trial point on idle
           workers (:mod:`calib.objective`, speculation). One iteration = one Jacobian.
de         :func:`scipy.optimize.differential_evolution` on χ², the population evaluated as
           one batch per generation (``updating="deferred"``), no polishing.
anneal     :func:`scipy.optimize.dual_annealing` (generalised simulated annealing with local
           search) from the initial values. ``sa`` is the same without local search (plain
           annealing, as the study's SA), within an evaluation budget.
pso        particle swarm written here (below): constriction coefficients of Clerc & Kennedy
           (IEEE TEC 6 (2002) 58), w = 0.7298, c1 = c2 = 1.49618; particle 0 starts at the
           initial values (the study: "the initial point of SA and PSO is the original
           values"), the others uniformly in the bounds; a component leaving the bounds is put
           on the bound and its velocity reversed and halved. The swarm is one batch per
           iteration.
ga         a real-coded genetic algorithm written here: binary tournaments, blend crossover
           (BLX-0.3) with probability 0.9, Gaussian mutation (10 % of the range, probability
           1/n per gene), two elites; member 0 starts at the initial values.
=========  ================================================================================

Every method is reproducible with ``seed`` (a NumPy ``default_rng``). ``options``:
``population`` (pso, ga, de: members; default 30), ``iterations`` (pso, ga, de: generations;
anneal: annealing iterations; lsq: at most this many residual evaluations; default 20 for
populations, 50 for lsq), ``max_evaluations`` (anneal / sa budget). ``progress(iteration,
evaluations, best cost, z)`` is called once per iteration; ``checkpoint`` (pso, ga) has
``load() -> state | None`` and ``save(state)``: a killed swarm resumes at its last iteration.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from .errors import CalibrationError

METHODS = ("lsq", "de", "anneal", "pso", "ga", "sa")


@dataclass
class Outcome:
    z: np.ndarray
    cost: float
    evaluations: int
    iterations: int
    message: str
    history: list[dict] = field(default_factory=list)


def _record(history, iteration, objective, progress):
    row = {
        "iteration": iteration,
        "evaluations": objective.evaluations,
        "cost": objective.best_cost,
        "z": objective.best_z.tolist(),
    }
    history.append(row)
    if progress is not None:
        progress(iteration, objective.evaluations, objective.best_cost, objective.best_z)


def optimise(
    objective,
    method: str = "lsq",
    seed: int = 0,
    options: dict | None = None,
    progress: Callable | None = None,
    checkpoint=None,
) -> Outcome:
    options = dict(options or {})
    if method not in METHODS:
        raise CalibrationError(f"--method {method!r}: expected one of {', '.join(METHODS)}")
    n = len(objective.z0)
    history: list[dict] = []
    if n == 0:
        cost = objective.cost(objective.z0)
        return Outcome(objective.z0, cost, objective.evaluations, 0, "no free parameters")
    if method == "lsq":
        return _lsq(objective, options, progress, history)
    # the populations are batches already, and annealing's points are not followed by our
    # finite differences: no speculative evaluation of Jacobian points
    speculate = getattr(objective, "speculate", False)
    objective.speculate = False
    try:
        if method == "de":
            return _de(objective, seed, options, progress, history)
        if method in ("anneal", "sa"):
            return _anneal(objective, seed, options, progress, history, local=method == "anneal")
        if method == "pso":
            return particle_swarm(objective, seed, options, progress, checkpoint, history)
        return genetic(objective, seed, options, progress, checkpoint, history)
    finally:
        objective.speculate = speculate


def _lsq(objective, options, progress, history) -> Outcome:
    from scipy.optimize import least_squares

    iteration = [0]
    objective.residuals(objective.z0)
    _record(history, 0, objective, progress)

    def jac(z):
        j = objective.jacobian(z, objective.residuals(z))
        iteration[0] += 1
        _record(history, iteration[0], objective, progress)
        return j

    result = least_squares(
        objective.residuals,
        objective.z0,
        jac=jac,
        bounds=(objective.lower, objective.upper),
        method="trf",
        x_scale=1.0,
        xtol=getattr(objective, "tolerance", 1e-8),
        ftol=getattr(objective, "tolerance", 1e-8),
        max_nfev=int(options.get("iterations") or 50),
    )
    cost = float(result.fun @ result.fun)
    z = result.x
    if objective.best_cost < cost:  # a Jacobian column may have landed lower
        z, cost = objective.best_z.copy(), objective.best_cost
    return Outcome(z, cost, objective.evaluations, iteration[0], str(result.message), history)


def _de(objective, seed, options, progress, history) -> Outcome:
    from scipy.optimize import differential_evolution

    n = len(objective.z0)
    population = int(options.get("population") or 30)
    iterations = int(options.get("iterations") or 20)
    iteration = [0]

    def batch(func, points):
        return objective.cost_many(list(points))

    def callback(intermediate_result):
        iteration[0] += 1
        _record(history, iteration[0], objective, progress)

    result = differential_evolution(
        objective.cost,
        list(zip(objective.lower, objective.upper, strict=True)),
        rng=np.random.default_rng(seed),
        popsize=max(1, math.ceil(population / n)),
        maxiter=iterations,
        polish=False,
        x0=np.clip(objective.z0, objective.lower, objective.upper),
        updating="deferred",
        workers=batch,
        callback=callback,
        tol=float(options.get("tol", 0.0)),
    )
    return Outcome(
        objective.best_z.copy(),
        objective.best_cost,
        objective.evaluations,
        iteration[0],
        str(result.message),
        history,
    )


def _anneal(objective, seed, options, progress, history, local: bool) -> Outcome:
    from scipy.optimize import dual_annealing

    population = int(options.get("population") or 30)
    iterations = int(options.get("iterations") or 20)
    budget = int(options.get("max_evaluations") or population * (iterations + 1))
    counter = [0]

    def hook(evaluations, best):
        if evaluations % population == 0:
            counter[0] += 1
            _record(history, counter[0], objective, progress)

    previous = objective.on_evaluation
    objective.on_evaluation = hook
    try:
        result = dual_annealing(
            objective.cost,
            list(zip(objective.lower, objective.upper, strict=True)),
            rng=np.random.default_rng(seed),
            x0=np.clip(objective.z0, objective.lower, objective.upper),
            maxiter=int(options.get("anneal_iterations") or 1000),
            maxfun=budget,
            no_local_search=not local,
        )
    finally:
        objective.on_evaluation = previous
    if not history or history[-1]["evaluations"] != objective.evaluations:
        _record(history, counter[0] + 1, objective, progress)
    return Outcome(
        objective.best_z.copy(),
        objective.best_cost,
        objective.evaluations,
        len(history),
        " ".join(result.message) if isinstance(result.message, list) else str(result.message),
        history,
    )


def _initial_population(rng, objective, size):
    lo, hi = objective.lower, objective.upper
    pop = lo + rng.random((size, len(lo))) * (hi - lo)
    pop[0] = np.clip(objective.z0, lo, hi)
    return pop


def particle_swarm(
    objective, seed=0, options=None, progress=None, checkpoint=None, history=None
) -> Outcome:
    """Particle swarm optimisation (module doc); returns the best particle."""
    options = options or {}
    history = [] if history is None else history
    size = int(options.get("population") or 30)
    iterations = int(options.get("iterations") or 20)
    w, c1, c2 = 0.7298, 1.49618, 1.49618
    lo, hi = objective.lower, objective.upper
    span = hi - lo
    rng = np.random.default_rng(seed)
    state = _resume(checkpoint, "pso", rng, objective, history)
    if state is not None:
        pos, vel = np.array(state["pos"]), np.array(state["vel"])
        best_pos, best_f = np.array(state["best_pos"]), np.array(state["best_f"])
        start = int(state["iteration"]) + 1
        g = int(np.argmin(best_f))
        objective.best_cost, objective.best_z = float(best_f[g]), best_pos[g].copy()
    else:
        pos = _initial_population(rng, objective, size)
        vel = (rng.random(pos.shape) - 0.5) * 0.2 * span
        best_f = np.array(objective.cost_many(pos))
        best_pos = pos.copy()
        start = 1
        _record(history, 0, objective, progress)
        _save(
            checkpoint,
            "pso",
            rng,
            0,
            objective,
            history,
            pos=pos,
            vel=vel,
            best_pos=best_pos,
            best_f=best_f,
        )
    for iteration in range(start, iterations + 1):
        g = int(np.argmin(best_f))
        r1, r2 = rng.random(pos.shape), rng.random(pos.shape)
        vel = w * vel + c1 * r1 * (best_pos - pos) + c2 * r2 * (best_pos[g] - pos)
        vel = np.clip(vel, -0.5 * span, 0.5 * span)
        pos = pos + vel
        out = (pos < lo) | (pos > hi)
        pos = np.clip(pos, lo, hi)
        vel = np.where(out, -0.5 * vel, vel)
        f = np.array(objective.cost_many(pos))
        better = f < best_f
        best_f = np.where(better, f, best_f)
        best_pos = np.where(better[:, None], pos, best_pos)
        _record(history, iteration, objective, progress)
        _save(
            checkpoint,
            "pso",
            rng,
            iteration,
            objective,
            history,
            pos=pos,
            vel=vel,
            best_pos=best_pos,
            best_f=best_f,
        )
    g = int(np.argmin(best_f))
    return Outcome(
        best_pos[g].copy(),
        float(best_f[g]),
        objective.evaluations,
        iterations,
        f"{iterations} iterations of {size} particles",
        history,
    )


def genetic(objective, seed=0, options=None, progress=None, checkpoint=None, history=None):
    """Real-coded genetic algorithm (module doc); returns the best member."""
    options = options or {}
    history = [] if history is None else history
    size = max(4, int(options.get("population") or 30))
    iterations = int(options.get("iterations") or 20)
    elites, alpha, p_cross = 2, 0.3, 0.9
    lo, hi = objective.lower, objective.upper
    span = hi - lo
    n = len(lo)
    rng = np.random.default_rng(seed)
    state = _resume(checkpoint, "ga", rng, objective, history)
    if state is not None:
        pop, f = np.array(state["pop"]), np.array(state["f"])
        start = int(state["iteration"]) + 1
        g = int(np.argmin(f))
        objective.best_cost, objective.best_z = float(f[g]), pop[g].copy()
    else:
        pop = _initial_population(rng, objective, size)
        f = np.array(objective.cost_many(pop))
        start = 1
        _record(history, 0, objective, progress)
        _save(checkpoint, "ga", rng, 0, objective, history, pop=pop, f=f)

    def tournament():
        a, b = rng.integers(0, size, 2)
        return pop[a] if f[a] <= f[b] else pop[b]

    for iteration in range(start, iterations + 1):
        order = np.argsort(f)
        children = []
        while len(children) < size - elites:
            p1, p2 = tournament(), tournament()
            if rng.random() < p_cross:
                low, high = np.minimum(p1, p2), np.maximum(p1, p2)
                d = high - low
                child = low - alpha * d + rng.random(n) * (1 + 2 * alpha) * d
            else:
                child = p1.copy()
            mutate = rng.random(n) < 1.0 / n
            child = child + mutate * rng.normal(0.0, 0.1, n) * span
            children.append(np.clip(child, lo, hi))
        children = np.array(children)
        fc = np.array(objective.cost_many(children))
        pop = np.vstack([pop[order[:elites]], children])
        f = np.concatenate([f[order[:elites]], fc])
        _record(history, iteration, objective, progress)
        _save(checkpoint, "ga", rng, iteration, objective, history, pop=pop, f=f)
    g = int(np.argmin(f))
    return Outcome(
        pop[g].copy(),
        float(f[g]),
        objective.evaluations,
        iterations,
        f"{iterations} generations of {size}",
        history,
    )


def _resume(checkpoint, method: str, rng, objective, history) -> dict | None:
    """The saved state of a swarm or population of ``method`` (its random stream, history and
    evaluation count restored), or None to start afresh."""
    state = checkpoint.load() if checkpoint is not None else None
    if state is None or state.get("method") != method:
        return None
    rng.bit_generator.state = state["rng"]
    history[:] = state["history"]
    objective.evaluations = int(state["evaluations"])
    return state


def _save(checkpoint, method, rng, iteration, objective, history, **arrays):
    if checkpoint is None:
        return
    state = {
        "method": method,
        "rng": rng.bit_generator.state,
        "iteration": iteration,
        "evaluations": objective.evaluations,
        "history": history,
    }
    state.update({k: np.asarray(v).tolist() for k, v in arrays.items()})
    checkpoint.save(state)
