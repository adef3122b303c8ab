"""The posterior sampler against the analytic posterior of a linear-Gaussian toy model."""

from __future__ import annotations

import numpy as np
import pytest
from torsion.calib.objective import FunctionObjective
from torsion.calib.posterior import Chain, fit_emulator, sample

RNG = np.random.default_rng(5)
A = RNG.normal(size=(10, 2)) * [2.0, 1.0]
B = RNG.normal(size=(10, 2)) * 0.3  # two nuisance parameters' one-sd effects
SIGMA = np.full(10, 0.2)
TRUTH = np.array([1.3, 0.7])
Y = A @ TRUTH + RNG.normal(size=10) * SIGMA
PRIOR = (1, (0.6, 0.3))  # a Gaussian prior on the second parameter: mean 0.6, sd 0.3


def toy():
    objective = FunctionObjective(
        lambda x: A @ x, Y, SIGMA, [1.0, 1.0], [-5.0, -5.0], [5.0, 5.0], priors=[PRIOR]
    )
    objective.set_noise(B)
    return objective


def analytic():
    """Gaussian posterior of y = A x + e, e ~ N(0, diag(sigma²) + B Bᵀ), with the prior."""
    c_inv = np.linalg.inv(np.diag(SIGMA**2) + B @ B.T)
    info = A.T @ c_inv @ A
    rhs = A.T @ c_inv @ Y
    j, (mean, sd) = PRIOR
    info[j, j] += 1 / sd**2
    rhs[j] += mean / sd**2
    cov = np.linalg.inv(info)
    return cov @ rhs, cov


def test_emulator_of_a_quadratic_is_exact():
    rng = np.random.default_rng(1)
    zs = rng.uniform(-1, 1, size=(40, 2))
    y = np.column_stack([1 + zs[:, 0] - 2 * zs[:, 0] * zs[:, 1], zs[:, 1] ** 2])
    emulator = fit_emulator(zs, y)
    assert np.max(emulator.error) < 1e-10
    np.testing.assert_allclose(emulator(np.array([[0.3, -0.4]])), [[1.54, 0.16]], atol=1e-10)


def test_sampler_matches_the_analytic_posterior():
    mean, cov = analytic()
    post = sample(toy(), mean, cov, chain=Chain(steps=4000, walkers=24, seed=3))
    s = post.samples
    sd = np.sqrt(np.diag(cov))
    # Monte Carlo error of a mean from ~ effective samples: sd / sqrt(n_eff)
    tol = 4 * sd / np.sqrt(post.effective)
    np.testing.assert_allclose(s.mean(axis=0), mean, atol=float(np.max(tol)))
    np.testing.assert_allclose(s.std(axis=0, ddof=1), sd, rtol=0.06)
    corr = np.corrcoef(s.T)[0, 1]
    assert corr == pytest.approx(cov[0, 1] / (sd[0] * sd[1]), abs=0.05)
    assert post.effective > 1000 and not post.warnings
    summary = post.summary()
    lo, hi = summary["parameters"]["x0"]["interval_95"]
    assert lo == pytest.approx(mean[0] - 1.96 * sd[0], abs=0.1 * sd[0])
    assert hi == pytest.approx(mean[0] + 1.96 * sd[0], abs=0.1 * sd[0])


def test_short_chain_is_warned_about():
    mean, cov = analytic()
    post = sample(toy(), mean, cov, chain=Chain(steps=60, walkers=8, seed=1))
    assert any("autocorrelation" in w or "effective samples" in w for w in post.warnings)
