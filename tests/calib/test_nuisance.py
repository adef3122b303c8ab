"""Nuisance parameters, the one-observation rule and the misfit diagnostics (issue 22), on
problems whose answer is known: a linear-Gaussian toy model, constructed residuals."""

from __future__ import annotations

import math

import numpy as np
import pytest
from torsion.calib.diagnostics import beyond_sigma, case_disagreement, explain, one_sided
from torsion.calib.nuisance import split_covariance
from torsion.calib.objective import FunctionObjective, uncertainty

RNG = np.random.default_rng(7)
A = RNG.normal(size=(12, 2)) * [3.0, 1.5]  # the free parameters' effects (12 targets)
B = RNG.normal(size=(12, 3))  # three nuisance parameters' effects per unit
SD = np.array([0.4, 0.8, 0.2])  # their prior sds
SIGMA = np.full(12, 0.3)  # the targets' own sigmas
THETA = np.array([2.0, -1.0])


def toy(noise=True):
    def predict(theta):
        return A @ theta

    y = A @ THETA
    objective = FunctionObjective(predict, y, SIGMA, [1.0, 1.0], [-10.0, -10.0], [10.0, 10.0])
    objective.set_noise(B * SD if noise else None)
    return objective


def gls(objective, y):
    """The objective's estimator on data ``y``, in closed form (the model is linear)."""
    w = objective._whiten if objective._whiten is not None else np.diag(1 / SIGMA)
    theta, *_ = np.linalg.lstsq(w @ A, w @ y, rcond=None)
    return theta


def test_whitening_is_the_inverse_data_covariance():
    obj = toy()
    c = np.diag(SIGMA**2) + (B * SD) @ (B * SD).T
    np.testing.assert_allclose(obj._whiten.T @ obj._whiten, np.linalg.inv(c), rtol=1e-10)
    np.testing.assert_allclose(obj.data_covariance(), c, rtol=1e-12)


def test_propagated_covariance_against_monte_carlo():
    obj = toy()
    z = THETA.copy()  # at the truth (reference 1): no misfit to inflate anything
    unc = uncertainty(obj, z)
    split = split_covariance(obj, unc["jacobian"])
    total = split["total"]
    np.testing.assert_allclose(
        total, split["measurement"] + split["model"] + split["prior"], rtol=1e-9, atol=1e-14
    )
    # Monte Carlo: the truck's nuisance values drawn from their priors, the measurement noise
    # from the sigmas; the generalised least-squares estimate scatters as the split says
    n = 20000
    rng = np.random.default_rng(11)
    nu = rng.normal(size=(n, 3)) * SD
    eps = rng.normal(size=(n, 12)) * SIGMA
    both = np.array([gls(obj, A @ THETA + B @ v + e) for v, e in zip(nu, eps, strict=True)])
    only_model = np.array([gls(obj, A @ THETA + B @ v) for v in nu[:5000]])
    only_meas = np.array([gls(obj, A @ THETA + e) for e in eps[:5000]])
    # relative standard error of a variance from n samples: sqrt(2 / n) (1 % / 2 %)
    np.testing.assert_allclose(np.cov(both.T), total, rtol=0.05)
    np.testing.assert_allclose(np.diag(np.cov(only_model.T)), np.diag(split["model"]), rtol=0.06)
    np.testing.assert_allclose(
        np.diag(np.cov(only_meas.T)), np.diag(split["measurement"]), rtol=0.06
    )
    # without the nuisance columns the reported covariance misses the model part: too small
    plain = uncertainty(toy(noise=False), z)
    assert np.all(np.diag(plain["cov"]) < 0.8 * np.diag(np.cov(both.T)))
    # and the 95 % interval of the honest one holds the truth in 95 % of the trucks
    sd = np.sqrt(np.diag(total))
    inside = np.mean(np.all(np.abs(both - THETA) <= 1.96 * sd, axis=1) * 1.0)
    assert inside == pytest.approx(0.95**2, abs=0.02)  # two parameters, nearly independent


def rows(residuals, derived=()):
    return [
        {
            "case": f"g{i:02d}",
            "label": "order 3 peak at flywheel",
            "quantity": "amplitude",
            "mode": "clutch",
            "location": "flywheel",
            "order": 3.0,
            "unit": "rpm",
            "target": 50.0,
            "after": 50.0 + z,
            "sigma_total": 1.0,
            "residual_total": z,
            "derived": i in derived,
        }
        for i, z in enumerate(residuals)
    ]


def test_three_sigma_rule_names_the_case():
    found = beyond_sigma(rows([0.5, 5.5, -2.9]))
    assert len(found) == 1 and found[0].startswith("g01: order 3 peak at flywheel +5.5 sigma")
    assert beyond_sigma(rows([0.5, 5.5], derived=(1,))) == []  # a derived row does not count


def test_sign_rule():
    # the case: the flywheel peaks at +2.0 ... +2.4 sigma in three gears
    found = one_sided(rows([2.0, 2.2, 2.4]))
    assert len(found) == 1 and "all 3 cases" in found[0] and "g00 +2.0" in found[0]
    # mean (6.6 / sqrt 3 = 3.8 sigma) is what decides: one sign at +1 sigma is chance
    assert one_sided(rows([1.0, 1.0, 1.0])) == []
    assert one_sided(rows([2.5, 2.5, -0.1])) == []  # not one-sided
    assert one_sided(rows([3.0, 3.0])) == []  # two cases are not a pattern


def test_case_fits_that_disagree():
    fits = {
        "a": {"free": {"k": {"value": 100.0, "stderr": 1.0}}},
        "b": {"free": {"k": {"value": 101.0, "stderr": 1.0}}},
    }
    assert case_disagreement(fits) == []
    fits["c"] = {"free": {"k": {"value": 110.0, "stderr": 1.0}}}
    (text,) = case_disagreement(fits)
    assert text.startswith("k: the per-case fits disagree") and "c +" in text
    # chi2 on 2 dof has the survival function exp(-x / 2) in closed form
    z = np.array([100.0, 101.0, 110.0]) - 311.0 / 3.0
    assert f"p = {np.exp(-0.5 * np.sum(z**2)):.2g};" in text


def test_explain_ranks_the_parameter_behind_the_misfit():
    rng = np.random.default_rng(3)
    jac = rng.normal(size=(10, 1))
    effects = rng.normal(size=(10, 3))
    # the misfit is nuisance parameter 1 off by 2.5 sd (and a little noise)
    residual = 2.5 * effects[:, 1] + 0.01 * rng.normal(size=10)
    residual -= jac[:, 0] * (jac[:, 0] @ residual) / (jac[:, 0] @ jac[:, 0])  # after the fit
    ranked = explain(residual, jac, effects, ["p0", "p1", "p2"], dof=9)
    assert ranked[0]["parameter"] == "p1"
    assert ranked[0]["chi2_per_dof_after"] < 0.01 * ranked[0]["chi2_per_dof_before"]
    assert ranked[0]["shift_sd"] == pytest.approx(-2.5, rel=0.02) or ranked[0][
        "shift_sd"
    ] == pytest.approx(2.5, rel=0.02)
    assert math.isclose(
        ranked[0]["chi2_per_dof_before"], float(residual @ residual) / 9, rel_tol=1e-12
    )


def test_a_weak_sensor_is_named_as_the_likelier_cause():
    from torsion.calib.run_targets import RunTargets
    from torsion.calib.target_types import Observation
    from torsion.calib.targets import _flag_weak_sensors

    why = "gearbox_input: the 36-1 wheel's gap was found on 68.0% of 215 revolutions"
    runs = [RunTargets("r1", "r1.csv", weak={"gearbox_input": why})]
    obs = [
        Observation("c", "frequency", 45.0, 0.2, "clutch"),
        Observation("c", "amplitude", 60.0, 2.0, "clutch", "gearbox_input"),
        Observation("c", "amplitude", 30.0, 1.0, "clutch", "flywheel"),
    ]
    warnings: list[str] = []
    flagged = _flag_weak_sensors("c", obs, runs, warnings)
    assert [bool(o.sensor_note) for o in flagged] == [True, True, False]
    assert warnings == [f"case c: run r1: {why}; its targets are suspect"]
    table = rows([0.2, 5.0])
    table[1]["sensor_note"] = flagged[1].sensor_note
    (text,) = beyond_sigma(table)
    assert "the sensor is the likelier cause: run r1: gearbox_input: the 36-1 wheel" in text
