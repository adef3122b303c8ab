"""The design's Gaussian-process emulator against closed forms and a refit."""

from __future__ import annotations

import numpy as np
import pytest
from torsion.calib.design_gp import GaussianProcess


def branin_like(x):
    return np.sin(3.0 * x[:, 0]) + 0.5 * np.cos(4.0 * x[:, 1]) + x[:, 0] * x[:, 1]


def test_emulator_interpolates_a_smooth_function():
    rng = np.random.default_rng(1)
    x = rng.uniform(size=(30, 2))
    gp = GaussianProcess().fit(x, branin_like(x))
    test = rng.uniform(size=(50, 2))
    mean, sd = gp.predict(test)
    truth = branin_like(test)
    assert np.max(np.abs(mean - truth)) < 0.05
    # the standard deviation covers the error (a calibrated emulator, 3 sd)
    assert np.all(np.abs(mean - truth) <= 3.0 * sd + 1e-3)
    # at a training point the prediction is the datum (tiny nugget)
    assert gp.predict(x[:1])[0][0] == pytest.approx(branin_like(x[:1])[0], abs=1e-3)


def test_leave_one_out_equals_a_refit_without_the_point():
    rng = np.random.default_rng(2)
    x = rng.uniform(size=(12, 2))
    y = branin_like(x)
    gp = GaussianProcess().fit(x, y)
    loo = gp.loo()
    theta = np.concatenate([np.log(gp.lengths), [np.log(gp.signal), np.log(gp.nugget)]])
    for i in (0, 5, 11):
        keep = np.arange(len(y)) != i
        other = GaussianProcess()
        other.x, other.y = x[keep], (y[keep] - gp.mean) / gp.scale
        other.mean, other.scale = gp.mean, gp.scale
        other._set(theta)
        assert loo[i] == pytest.approx(other.predict(x[i : i + 1])[0][0], rel=1e-6, abs=1e-9)
