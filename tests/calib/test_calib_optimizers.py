"""Optimisers and standard errors on problems whose answer is known in closed form."""

from __future__ import annotations

import itertools
import json

import numpy as np
import pytest
from torsion.calib.objective import FunctionObjective, uncertainty
from torsion.calib.optimizers import optimise, particle_swarm


def linear_problem(noise: float = 0.0, seed: int = 0):
    """y = A x + e with sigma 0.5: the least-squares solution and its covariance are closed
    forms, x̂ = (AᵀWA)⁻¹AᵀWy and cov = (AᵀWA)⁻¹ with W = 1/σ²."""
    rng = np.random.default_rng(seed)
    a = np.column_stack([np.ones(12), np.linspace(0.0, 2.0, 12), np.linspace(0.0, 2.0, 12) ** 2])
    truth = np.array([2.0, -1.0, 0.5])
    sigma = np.full(12, 0.5)
    y = a @ truth + noise * rng.normal(0.0, 0.5, 12)
    objective = FunctionObjective(
        lambda x: a @ x, y, sigma, [1.0, -0.5, 1.0], [-10, -10, -10], [10, 10, 10]
    )
    w = np.diag(1.0 / sigma**2)
    cov = np.linalg.inv(a.T @ w @ a)
    solution = cov @ a.T @ w @ y
    return objective, solution, cov


def test_lsq_reaches_the_closed_form_solution_and_covariance():
    objective, solution, cov = linear_problem(noise=1.0)
    outcome = optimise(objective, "lsq")
    x = objective.values(outcome.z)
    np.testing.assert_allclose(x, solution, rtol=0, atol=1e-6)
    unc = uncertainty(objective, outcome.z)
    chi2 = unc["chi2"]
    scale = max(1.0, chi2 / (12 - 3))
    np.testing.assert_allclose(unc["stderr"], np.sqrt(np.diag(cov) * scale), rtol=1e-4)
    corr = cov / np.sqrt(np.outer(np.diag(cov), np.diag(cov)))
    np.testing.assert_allclose(unc["corr"], corr, atol=1e-4)


def test_undetermined_direction_gives_infinite_stderr():
    # x0 and x1 enter only as their sum: their difference is not determined by the data
    a = np.array([[1.0, 1.0, 0.0], [2.0, 2.0, 1.0], [3.0, 3.0, -1.0], [1.0, 1.0, 2.0]])
    y = a @ np.array([1.0, 2.0, 3.0])
    objective = FunctionObjective(
        lambda x: a @ x, y, np.ones(4), [1.0, 1.0, 1.0], [-9] * 3, [9] * 3
    )
    outcome = optimise(objective, "lsq")
    unc = uncertainty(objective, outcome.z)
    assert np.isinf(unc["stderr"][0]) and np.isinf(unc["stderr"][1])
    assert np.isfinite(unc["stderr"][2])
    assert objective.values(outcome.z)[0] + objective.values(outcome.z)[1] == pytest.approx(3.0)
    assert unc["undetermined"] == ["x0", "x1"]


def bowl(centre=(0.3, -1.2), calls=None):
    """Rosenbrock-like curved valley with its minimum (cost 0) at ``centre``."""
    cx, cy = centre

    def predict(x):
        if calls is not None:
            calls.append(1)
        return np.array([10.0 * ((x[1] - cy) - (x[0] - cx) ** 2), x[0] - cx])

    return FunctionObjective(predict, [0.0, 0.0], [1.0, 1.0], [1.5, 1.0], [-2, -3], [2, 3])


@pytest.mark.parametrize("method", ["pso", "ga", "de", "anneal", "sa"])
def test_global_methods_find_the_minimum(method):
    objective = bowl()
    outcome = optimise(objective, method, seed=3, options={"population": 30, "iterations": 60})
    x = objective.values(outcome.z)
    tolerance = 0.05 if method in ("pso", "de", "anneal") else 0.15
    assert x[0] == pytest.approx(0.3, abs=tolerance)
    assert x[1] == pytest.approx(-1.2, abs=2 * tolerance)
    assert outcome.cost == pytest.approx(objective.cost(outcome.z))
    costs = [h["cost"] for h in outcome.history]
    assert all(b <= a for a, b in itertools.pairwise(costs))  # best-so-far history


@pytest.mark.parametrize("method", ["pso", "ga", "de", "sa"])
def test_same_seed_same_result_other_seed_other_path(method):
    options = {"population": 12, "iterations": 8}
    a = optimise(bowl(), method, seed=7, options=options)
    b = optimise(bowl(), method, seed=7, options=options)
    c = optimise(bowl(), method, seed=8, options=options)
    np.testing.assert_array_equal(a.z, b.z)
    assert [h["cost"] for h in a.history] == [h["cost"] for h in b.history]
    assert not np.array_equal(a.z, c.z)


class MemoryCheckpoint:
    def __init__(self):
        self.state = None

    def load(self):
        return None if self.state is None else json.loads(self.state)

    def save(self, state):
        self.state = json.dumps(state)  # what a checkpoint file holds


def test_particle_swarm_resumes_where_it_stopped():
    options = {"population": 10, "iterations": 12}
    straight = particle_swarm(bowl(), seed=5, options=options)
    checkpoint = MemoryCheckpoint()
    particle_swarm(bowl(), seed=5, options={**options, "iterations": 5}, checkpoint=checkpoint)
    assert json.loads(checkpoint.state)["iteration"] == 5
    calls = []
    resumed_objective = bowl(calls=calls)
    resumed = particle_swarm(resumed_objective, seed=5, options=options, checkpoint=checkpoint)
    np.testing.assert_array_equal(resumed.z, straight.z)
    assert resumed.cost == straight.cost
    # the resumed swarm evaluated only the 7 missing iterations of 10 particles
    assert len(calls) == 7 * 10
    assert resumed_objective.evaluations == straight.evaluations
    assert len(resumed.history) == len(straight.history)
