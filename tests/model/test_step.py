"""The default RK4 step is chosen for accuracy: step halving against what tracking sees.

Truth: the same run at half the step (RK4's error falls 16-fold per halving, so the half-step run
is the converged reference to well within the tolerance). Tolerance 0.5 % (issue 16's acceptance)
on the tracked peak and critical speed of orders 3, 6 and 9 and on the gear-mesh order's peak at
the gearbox input, for the 10th-gear full-load WOT run-up; the clutch slips the same.
"""

from __future__ import annotations

import pytest
from torsion.model.nonlinear import Scenario, Simulator, stability_step
from torsion.model.params import ParameterSet
from torsion.model.powertrain import Powertrain

from torsion.workflow.step_check import step_convergence


@pytest.fixture(scope="module")
def check():
    preset = ParameterSet.preset().with_load("full")
    return step_convergence(preset, 10, Scenario(kind="run_up", throttle=1.0))


def test_the_default_step_is_well_above_the_former_one_and_stable():
    preset = ParameterSet.preset().with_load("full")
    step = Simulator(preset, 10).step_s
    h_stable = stability_step(Powertrain(preset), 10)
    assert step == pytest.approx(1 / 25600)  # twice the former 1/51200 s
    assert step <= h_stable / 4  # |h λ| <= 0.7 at the highest mode: far from RK4's 2.785


def test_tracked_orders_agree_with_a_half_step_run(check):
    for order in (3, 6, 9):
        for what in ("peak", "critical speed"):
            name = f"order {order} {what}"
            assert check.differences[name] <= 0.005, (name, check.figures[name])
    mesh = [name for name in check.figures if name.startswith("mesh order")]
    assert mesh, "the gear-mesh order is tracked"
    assert check.differences[mesh[0]] <= 0.005
    assert check.figures["clutch slip events"] == check.half_step_figures["clutch slip events"]
    assert check.converged(0.005)
    # and the acceptance figure itself: the 3rd-order resonance at the gearbox input, read by
    # the resonance-curve fit of ingest/tracking/resonance.py (the 3-point parabola on the 5 rpm
    # lattice gave 70.2 rpm at 879 rpm); the study's simulation: 71.9 rpm at 850 rpm
    assert check.figures["order 3 peak"] == pytest.approx(70.4, abs=0.3)
    assert check.figures["order 3 critical speed"] == pytest.approx(884.0, abs=5.0)
