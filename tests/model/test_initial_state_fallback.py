"""The statics of a simulation's start find the equilibrium where the first solver stalls.

Found in the demo: the calibrated truck (damper 411.1 Nm/deg, half-shafts x 0.877, tyre
relaxation 0.396 m) in 6th gear at full load and 650 rpm. Trust-region reflective with Jacobian
scaling stalled 33 kN m from equilibrium (1300 evaluations), Levenberg-Marquardt converges.
Truth: at a static equilibrium every free inertia's net torque is zero (Newton), so the first
step of the simulation changes no speed: the engine's acceleration is the one the driving
resistance and the engine torque give, which is tiny here.
"""

from __future__ import annotations

import numpy as np

CALIBRATED = {
    "damper.main_stiffness": "23553.447348422687 N*m/rad",
    "damper.viscous_damping": "24.033682051034194 N*m*s/rad",
    "rear_axle.left_halfshaft_stiffness": "3822.1056132726612 N*m/rad",
    "rear_axle.right_halfshaft_stiffness": "4006.1978561137753 N*m/rad",
    "middle_axle.left_halfshaft_stiffness": "3822.1056132726612 N*m/rad",
    "middle_axle.right_halfshaft_stiffness": "4006.1978561137753 N*m/rad",
    "tyre.relaxation_length": "0.3964698893112171 m",
}


def test_equilibrium_in_6th_gear_with_the_calibrated_truck():
    from torsion.model.nonlinear import RPM, Scenario, Simulator
    from torsion.model.params import load_parameters

    params = load_parameters().with_values(CALIBRATED, "demo calibration").with_load("full")
    sim = Simulator(params, 6)
    y0, torque0 = sim.initial_state(650.0 * RPM)
    assert np.all(np.isfinite(y0)) and torque0 > 0
    # and the run starts from it: speeds change smoothly (no jolt from a wrong preload)
    result = sim.run(Scenario(kind="run_up", start_rpm=650.0, end_rpm=700.0, end_time_s=0.3))
    speeds = result.place_speeds()
    assert abs(speeds["flywheel"][0] - 650.0) < 1.0
    assert np.max(np.abs(np.diff(speeds["gearbox_input"][:50]))) < 5.0
