"""A light start of every simulation (issue 16): the statics without scipy, one compiled
signature per kernel entry point, the damper energy without scipy's quad, the kernel warm-up.

Truths: scipy's ``least_squares`` (the solver the statics used before) as the second method for
the numpy Levenberg-Marquardt; a textbook least-squares root (Rosenbrock's, at (1, 1)); scipy's
``quad`` and exact polynomial integrals for the Gauss-Kronrod quadrature.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from .test_initial_state_fallback import CALIBRATED


def _statics_both_ways(params, gear, rpm, monkeypatch):
    """(numpy LM result, scipy least_squares result, largest LM residual) for the statics of
    ``params`` in ``gear`` at ``rpm``; the residual is the one initial_state builds."""
    import torsion.model.nonlinear as nl

    seen = {}

    def capture(residual):
        def solve(guess):
            seen["lm"] = nl.damped_gauss_newton(residual, guess)
            seen["scipy"] = nl.scipy_statics(residual, guess)
            return seen["scipy"]

        return solve

    monkeypatch.setattr(nl, "solve_statics", capture)
    nl.Simulator(params, gear).initial_state(rpm * nl.RPM)
    return seen["lm"], seen["scipy"]


@pytest.mark.parametrize(
    ("load", "gear", "rpm", "values"),
    [
        ("full", 10, 900.0, None),
        ("empty", 14, 1200.0, None),
        ("full", 16, 1800.0, None),
        ("full", 3, 700.0, None),  # the linear start is 1.4e8 N m from equilibrium
        ("full", 6, 650.0, CALIBRATED),  # the case where trust-region reflective stalls
        # a soft damper: pure Levenberg-Marquardt creeps here (7700 evaluations)
        ("empty", 8, 1000.0, {"damper.main_stiffness": "15000 N*m/rad"}),
    ],
)
@pytest.mark.slow  # 10 s or more on 2 shared cores (issue 27's quick tier)
def test_statics_damped_gauss_newton_matches_least_squares(load, gear, rpm, values, monkeypatch):
    from torsion.model.params import load_parameters

    params = load_parameters()
    if values:
        params = params.with_values(values, "test")
    (x_lm, f_lm), (x_sp, f_sp) = _statics_both_ways(params.with_load(load), gear, rpm, monkeypatch)
    # both are equilibria to rounding (residuals in kN m): 1e-9 kN m = 1e-6 N m
    assert np.max(np.abs(f_lm)) < 1e-9
    assert np.max(np.abs(f_sp)) < 1e-9
    # and the same one: angles within 1e-9 rad (the twists are 1e-3 to 1e-1 rad)
    np.testing.assert_allclose(x_lm, x_sp, rtol=0, atol=1e-9)


def test_statics_fall_back_to_scipy_where_the_numpy_solver_stalls(monkeypatch):
    """When the numpy solver ends short of the tolerance (here: made to stall at its start),
    the statics are solved by scipy's least_squares from the same start, and the result is an
    equilibrium: the first step changes no speed (every free inertia's net torque is zero)."""
    import torsion.model.nonlinear as nl
    from torsion.model.params import ParameterSet

    calls = {}
    real_scipy = nl.scipy_statics

    def stalled(residual, guess, **kw):
        calls["numpy"] = (guess, residual(guess))
        return calls["numpy"]

    def fallback(residual, guess):
        calls["scipy"] = real_scipy(residual, guess)
        return calls["scipy"]

    monkeypatch.setattr(nl, "damped_gauss_newton", stalled)
    monkeypatch.setattr(nl, "scipy_statics", fallback)
    sim = nl.Simulator(ParameterSet.preset().with_load("full"), 3)
    y0, torque0 = sim.initial_state(700.0 * nl.RPM)
    assert np.max(np.abs(calls["numpy"][1])) > nl.STATICS_TOLERANCE  # the start is far off
    assert np.max(np.abs(calls["scipy"][1])) <= nl.STATICS_TOLERANCE
    assert np.all(np.isfinite(y0)) and torque0 > 0
    result = sim.run(nl.Scenario(kind="run_up", start_rpm=700.0, end_time_s=0.01))
    assert abs(result.place_speeds()["flywheel"][0] - 700.0) < 1.0


def test_damped_gauss_newton_on_rosenbrock():
    """Rosenbrock's function as least squares, r = (10 (x2 - x1^2), 1 - x1): the root (1, 1)
    from the textbook start (-1.2, 1) (More, Garbow, Hillstrom 1981, problem 1)."""
    from torsion.model.nonlinear import damped_gauss_newton

    x, r = damped_gauss_newton(
        lambda x: np.array([10.0 * (x[1] - x[0] ** 2), 1.0 - x[0]]), np.array([-1.2, 1.0])
    )
    np.testing.assert_allclose(x, [1.0, 1.0], atol=1e-10)
    assert np.max(np.abs(r)) < 1e-10


def test_gauss_kronrod_against_quad_and_exact_integrals():
    from scipy.integrate import quad
    from torsion.model.elements.damper import integrate_curve

    # a degree-9 polynomial: Gauss-Kronrod 15 is exact to degree 22 (one interval)
    assert integrate_curve(lambda x: x**9 - 3 * x**2, -1.0, 2.0) == pytest.approx(
        (2.0**10 - 1.0) / 10 - (8.0 + 1.0), rel=1e-14
    )
    # the damper's own curve (sharp tanh stage changes): as scipy's quad with the same
    # tolerances, within 1e-9 relative
    from torsion.model.elements import damper
    from torsion.model.nonlinear import Simulator
    from torsion.model.params import ParameterSet

    par = Simulator(ParameterSet.preset().with_load("full"), 10).compiled.damper_par
    for phi in (0.001, 0.05, 0.1, -0.05, -0.2):

        def curve(x):
            return damper.spring(x, par, 0)[0]

        ours = integrate_curve(curve, 0.0, phi)
        theirs = quad(curve, 0.0, phi, epsabs=1e-9, limit=200)[0]
        assert ours == pytest.approx(theirs, rel=1e-9, abs=1e-12)
    assert integrate_curve(math.sin, 0.0, 0.0) == 0.0


@pytest.mark.slow  # 10 s or more on 2 shared cores (issue 27's quick tier)
def test_one_signature_per_kernel_entry_point():
    """A run-up, a steady run, a tip-in and a run recording angles (pulses), in a fresh process:
    the integrator (the one specialised to the truck's topology, the same for every gear and
    load) is compiled for one signature only and the generic one not at all, the separately
    compiled helpers for one each, and the right-hand side and the element helpers inlined into
    the integrator are not compiled on their own (no duplicate specialisation)."""
    code = """
import json
from torsion.model import nonlinear_kernel as k
from torsion.model.elements import damper, mesh, shaft, smooth
from torsion.model.engine import kernel as ek
from torsion.model.nonlinear import Scenario, Simulator
from torsion.model.params import ParameterSet
from torsion.model.specialised_kernel import integrator

sim = Simulator(ParameterSet.preset().with_load("full"), 10)
sim.run(Scenario(kind="run_up", end_time_s=0.05))
sim.run(Scenario(kind="steady", start_rpm=1200.0, end_time_s=0.05))
sim.run(Scenario(kind="tip_in_out", tip_in_s=0.01, tip_out_s=0.03, ramp_s=0.01, end_time_s=0.05))
sim.run(Scenario(kind="run_up", end_time_s=0.02), record_angles=["flywheel"])
Simulator(ParameterSet.preset().with_load("empty"), 3).run(Scenario(end_time_s=0.02))
print(json.dumps({
    "integrate": len(integrator(sim.compiled.kernel_net()).signatures),
    "generic integrate": len(k.integrate.signatures),
    "spring": len(damper.spring.signatures),
    "bracket": len(ek._bracket.signatures),
    "table_point": len(ek._table_point.signatures),
    "rhs": len(k.rhs.signatures),
    "wave": len(mesh._wave.signatures),
    "cardan": len(shaft._cardan.signatures),
    "smooth": len(smooth.smooth_ramp_step.signatures),
    "tabulated wave": len(mesh.tabulated_wave.signatures),
    "tabulated cardan": len(shaft.tabulated_cardan.signatures),
    "tabulated ramp": len(smooth.tabulated_ramp_step.signatures),
}))
"""
    out = subprocess.run(
        [sys.executable, "-c", code], check=True, capture_output=True, text=True, timeout=600
    )
    counts = json.loads(out.stdout.strip().splitlines()[-1])
    assert counts.pop("integrate") == 1
    assert counts.pop("spring") == 1  # also called from Python, by the damper's energy
    # compiled with the integrator (0 when it was loaded from the cache, which holds them)
    assert counts.pop("bracket") <= 1 and counts.pop("table_point") <= 1
    assert counts == {
        "generic integrate": 0,
        "rhs": 0,
        "wave": 0,
        "cardan": 0,
        "smooth": 0,
        "tabulated wave": 0,
        "tabulated cardan": 0,
        "tabulated ramp": 0,
    }
