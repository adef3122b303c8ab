"""Nonlinear elements against closed forms: damper curve and hysteresis loop, Karnopp clutch,
gear mesh inside and outside the backlash, time-varying mesh stiffness, cardan ripple, tyre
relaxation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from torsion.model import elements as el
from torsion.model import nonlinear_kernel as k
from torsion.model.elements import damper as el_damper
from torsion.model.elements import mesh as el_mesh
from torsion.model.elements import shaft as el_shaft

from tests.model.helpers import network, run_kernel

DEG = math.pi / 180.0
DAMPER_VALUES = {
    "pre_stiffness": 6.4 / DEG,
    "main_stiffness": 379 / DEG,
    "stop_stiffness": 3e4 / DEG,
    "drive_pre_angle": 3.5 * DEG,
    "drive_stop_angle": 11.3 * DEG,
    "coast_pre_angle": 1.5 * DEG,
    "coast_stop_angle": 9.3 * DEG,
    "pre_hysteresis": 4.0,
    "main_hysteresis": 80.0,
    "stop_hysteresis": 100.0,
    "smoothing": 1000.0,
    "viscous_damping": 0.0,
    "hysteresis_speed_scale": 0.1,
}
DAMPER_PAR = np.array([el_damper.pack(DAMPER_VALUES)])  # one kernel row, named slots


def _damper(phi):
    """(spring torque, stiffness, hysteresis height) of the test damper, compiled law."""
    return el_damper.spring.py_func(phi, DAMPER_PAR, 0)


def test_damper_curve_stages_and_continuity():
    torque = lambda phi: _damper(phi)[0]  # noqa: E731
    # far from the transitions, the slope of each stage is its stiffness
    for phi, stiffness in (
        (1.0 * DEG, 6.4),
        (7.0 * DEG, 379.0),
        (12.5 * DEG, 3e4),
        (-0.5 * DEG, 6.4),
        (-5.0 * DEG, 379.0),
        (-10.5 * DEG, 3e4),
    ):
        slope = (torque(phi + 1e-5) - torque(phi - 1e-5)) / 2e-5
        assert slope == pytest.approx(stiffness / DEG, rel=1e-6)
    # piecewise-linear closed form away from the corners: 6.4·3.5 + 379·(φ − 3.5°)
    assert torque(8.0 * DEG) == pytest.approx(6.4 * 3.5 + 379 * 4.5, rel=1e-4)
    # the end-stop torque of the drive side: 6.4·3.5 + 379·7.8 = 2978 N m (reconstruction 1.3)
    assert torque(11.3 * DEG + 0.01) == pytest.approx(2978.0 + 3e4 / DEG * 0.01, rel=2e-3)
    assert torque(-9.3 * DEG - 0.01) == pytest.approx(
        -(6.4 * 1.5 + 379 * 7.8) - 3e4 / DEG * 0.01, rel=2e-3
    )
    # the numpy law the linear model differentiates is the same curve
    curve = el.DamperCurve(
        *DAMPER_PAR[0, : el_damper.COAST_STOP_ANGLE + 1], DAMPER_PAR[0, el_damper.SMOOTHING]
    )
    phis = np.linspace(-12 * DEG, 12 * DEG, 97)
    assert el.damper_spring_torque(phis, curve) == pytest.approx(
        [torque(p) for p in phis], rel=1e-12, abs=1e-9
    )


def test_damper_hysteresis_loop_dissipates_2_h_a_per_cycle():
    # Friction H/2 against a twist φ = φ0 + A sin ωt dissipates 4 (H/2) A per cycle.
    amplitude, omega, phi0 = 1.9 * DEG, 2 * math.pi * 42.0, 7.0 * DEG
    t = np.linspace(0.0, 2 * math.pi / omega, 40001)
    phi = phi0 + amplitude * np.sin(omega * t)
    rate = amplitude * omega * np.cos(omega * t)
    height = np.array([_damper(p)[2] for p in phi])
    friction = 0.5 * height * np.tanh(rate / DAMPER_VALUES["hysteresis_speed_scale"])
    work = np.trapezoid(friction * rate, t)
    assert work == pytest.approx(2 * 80.0 * amplitude, rel=5e-3)
    # the spring part is conservative: no net work over the loop
    spring = np.array([_damper(p)[0] for p in phi])
    assert abs(np.trapezoid(spring * rate, t)) < 1e-6 * work * 1e3


def _clutch_pair(ja=1.3, jb=0.2, capacity=500.0, kinetic=0.9):
    return network(
        {"A": ja, "B": jb},
        [
            {
                "type": "clutch",
                "name": "c",
                "from": "A",
                "to": "B",
                "static_capacity": f"{capacity} Nm",
                "kinetic_ratio": kinetic,
                "stick_speed_band": "0.01 rad/s",
            }
        ],
    )


def test_karnopp_stays_stuck_below_capacity():
    ja, jb, torque = 1.3, 0.2, 200.0  # stick torque jb T/(ja+jb) = 26.7 N m < 500
    _, _, _, y, _ = run_kernel(
        _clutch_pair(ja, jb),
        [0, 0, 10.0, 10.0, 0, 0, 0, 0, 0, 0, 0, 0],
        1e-4,
        0.5,
        external=[torque, 0.0],
    )
    assert y[2] == pytest.approx(10.0 + torque / (ja + jb) * 0.5, rel=1e-9)
    assert y[3] == pytest.approx(y[2], rel=1e-12)


def test_karnopp_breaks_loose_above_capacity():
    # stick torque jb T/(ja+jb) = 533 N m > 500: the clutch slips from the start, the disc
    # driven by the kinetic torque 450 N m, the flywheel by the rest: closed-form ramps
    ja, jb, capacity, kinetic = 1.3, 0.2, 500.0, 0.9
    torque, t_end = 4000.0, 0.2
    _, _, _, y, _ = run_kernel(
        _clutch_pair(ja, jb, capacity, kinetic),
        [0, 0, 10.0, 10.0, 0, 0, 0, 0, 0, 0, 0, 0],
        1e-4,
        t_end,
        external=[torque, 0.0],
    )
    assert y[3] == pytest.approx(10.0 + capacity * kinetic / jb * t_end, rel=1e-9)
    assert y[2] == pytest.approx(10.0 + (torque - capacity * kinetic) / ja * t_end, rel=1e-9)


def test_karnopp_slip_to_stick_capture_conserves_momentum():
    # Slipping at Δω0 with no external torque: Δω falls at T_k (1/Ja + 1/Jb) and the clutch
    # sticks at t* = Δω0 / (T_k (1/Ja + 1/Jb)), whatever the step, at the momentum-mean speed;
    # the friction dissipates the relative kinetic energy ½ J_red Δω0².
    ja, jb, capacity, kinetic = 1.3, 0.2, 500.0, 0.9
    w_a, w_b = 60.0, 40.0
    tk = capacity * kinetic
    t_star = (w_a - w_b) / (tk * (1 / ja + 1 / jb))
    for step in (1e-4, 3.7e-5):
        rows, _, _, y, _ = run_kernel(
            _clutch_pair(ja, jb, capacity, kinetic),
            [0, 0, w_a, w_b, 0, 0, 0, 0, 0, 0, 0, 0],
            step,
            0.05,
            stuck=False,
        )
        common = (ja * w_a + jb * w_b) / (ja + jb)
        assert y[2] == pytest.approx(common, rel=1e-9) and y[3] == pytest.approx(common, rel=1e-9)
        rel = rows[:, 1] - rows[:, 2]
        stuck_at = rows[np.argmax(np.abs(rel) < 1e-12), 0]
        assert stuck_at == pytest.approx(t_star, abs=1.01 * step)
        dissipated = y[4 + 2 + 1]
        assert dissipated == pytest.approx(0.5 * ja * jb / (ja + jb) * (w_a - w_b) ** 2, rel=1e-6)


@pytest.mark.slow  # 10 s or more on 2 shared cores (issue 27's quick tier)
def test_mesh_force_inside_and_outside_the_backlash():
    from torsion.model.nonlinear import compile_network

    from tests.model.helpers import EMPTY, dummy_engine_args

    half, k_mesh = 2e-5, 6.73e8
    net = network(
        {"A": 0.2, "B": 0.6},
        [
            {
                "type": "mesh",
                "name": "kg",
                "from": "A",
                "to": "B",
                "stiffness": f"{k_mesh} N/m",
                "base_radius_from": "38.2 mm",
                "base_radius_to": "114.6 mm",
                "backlash": f"{2 * half} m",
                "total_contact_ratio": 3.0,
            }
        ],
    )  # integer contact ratio: constant stiffness
    resolved = net.resolve(EMPTY)
    resolved.places["engine_front"] = 0
    c = compile_network(resolved, 1e-5)
    net_args = c.kernel_net()
    inertia = c.inertia

    def force(delta):
        y = np.zeros(4 + 8)
        y[0] = delta / 0.0382
        dy = np.zeros_like(y)
        k.rhs.py_func(
            0.0,
            y,
            dy,
            net_args,
            dummy_engine_args(),
            0.0,
            0.0,
            False,
            np.zeros(2),
            0.0,
            np.zeros(3),
            np.zeros(2),
        )
        return dy[3] * inertia[1] / 0.1146  # force on the line of action from the driven side

    assert abs(force(0.5 * half)) < 1e-6 * k_mesh * half  # inside the dead zone: no force
    assert abs(force(-0.5 * half)) < 1e-6 * k_mesh * half
    for delta in (3 * half, 10 * half, -4 * half):
        expected = k_mesh * (delta - math.copysign(half, delta))
        assert force(delta) == pytest.approx(expected, rel=2e-3)


def test_time_varying_mesh_stiffness_mean_and_extremes():
    k_mean, eps, teeth = 6.73e8, 2.78, 20.0
    theta = np.linspace(0, 2 * math.pi / teeth, 20001)[:-1]
    values = np.array([el_mesh.stiffness.py_func(t, teeth, eps, k_mean, 50.0)[0] for t in theta])
    assert values.mean() == pytest.approx(k_mean, rel=2e-3)
    assert values.max() == pytest.approx(k_mean * 3 / eps, rel=1e-3)
    assert values.min() == pytest.approx(k_mean * 2 / eps, rel=1e-3)
    # 3 pairs in contact for (ε − 2) of the mesh period
    assert np.mean(values > k_mean * 2.5 / eps) == pytest.approx(eps - 2, abs=0.01)
    # the derivative the kernel uses for the parametric torque is that of the wave
    t0 = 0.3 * 2 * math.pi / teeth * 0.1
    dk = el_mesh.stiffness.py_func(t0, teeth, eps, k_mean, 50.0)[1]
    num = (
        el_mesh.stiffness.py_func(t0 + 1e-7, teeth, eps, k_mean, 50.0)[0]
        - el_mesh.stiffness.py_func(t0 - 1e-7, teeth, eps, k_mean, 50.0)[0]
    ) / 2e-7
    assert dk == pytest.approx(num, rel=1e-4, abs=1e-3 * k_mean)


def test_cardan_joint_second_order_ripple():
    beta = 3 * DEG
    theta = np.linspace(0, 2 * math.pi, 3601)
    ratio = np.array([el_shaft.cardan_offset.py_func(t, beta)[1] for t in theta])
    # exact range: cos β … 1/cos β; ripple half-amplitude ≈ β²/2 (0.14 % at 3°)
    assert ratio.min() == pytest.approx(math.cos(beta), rel=1e-9)
    assert ratio.max() == pytest.approx(1 / math.cos(beta), rel=1e-9)
    assert (ratio.max() - ratio.min()) / 2 == pytest.approx(beta**2 / 2, rel=0.01)
    # twice per revolution: the ripple's spectrum is at order 2
    spectrum = np.abs(np.fft.rfft(ratio[:-1] - ratio.mean()))
    assert np.argmax(spectrum) == 2
    # the output angle is the derivative-consistent integral of the ratio
    delta = np.array([el_shaft.cardan_offset.py_func(t, beta)[0] for t in theta])
    assert np.gradient(theta + delta, theta)[1:-1] == pytest.approx(ratio[1:-1], rel=1e-5)
    # and the classic relation tan θ_out = tan θ_in / cos β
    t = 0.7
    assert math.tan(t + el_shaft.cardan_offset.py_func(t, beta)[0]) == pytest.approx(
        math.tan(t) / math.cos(beta), rel=1e-12
    )


def test_tyre_force_builds_up_over_the_relaxation_length():
    # A wheel turning with a constant slip speed s above a vehicle moving at v: u(t) =
    # (s σ / v)(1 − exp(−v t / σ)); the force reaches 63 % after the vehicle travels σ.
    cs, sigma, radius, ratio = 1.2e5, 0.4, 0.54, 4.0
    net = network(
        {"wheel": 1e9, "vehicle": 1e12},
        [
            {
                "type": "tyre",
                "name": "kt",
                "from": "wheel",
                "to": "vehicle",
                "slip_stiffness": f"{cs} N",
                "relaxation_length": f"{sigma} m",
                "radius": f"{radius} m",
                "coordinate_ratio": ratio,
            }
        ],
    )
    v = 5.0
    w_vehicle = v * ratio / radius
    slip_speed = 0.05  # m/s
    w_wheel = w_vehicle + slip_speed * ratio / radius
    y0 = [0, 0, w_wheel, w_vehicle, 0.0] + [0] * 8
    tau = sigma / v
    _, _, _, y, _ = run_kernel(net, y0, 1e-4, tau, decimate=10)
    assert y[4] == pytest.approx(slip_speed * sigma / v * (1 - math.exp(-1.0)), rel=1e-5)
    _, _, _, y, _ = run_kernel(net, y0, 1e-4, 10 * tau, decimate=10)
    force = cs * y[4] / sigma
    assert force == pytest.approx(cs * slip_speed / v, rel=1e-4)  # steady: F = C κ
