"""Issue 29: the kernel's tabulated laws against the closed forms they replace, the packed engine
tables against a trilinear interpolation of the unpacked ones, and the divergence check under
the integrator's fastmath (NaN and inf still seen).

Truths: the exact laws (``mesh.square_wave``'s tanh, ln cosh and tanh, the cardan joint's atan2
and speed ratio), numerical derivatives of the tabulated functions (a law and its slope from the
same cubic keep the element conservative), and an independent NumPy trilinear look-up of
``EngineTables.gas``, ``ring`` and ``kinematics``.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from torsion.model import nonlinear_kernel as k
from torsion.model.elements import mesh, shaft, smooth
from torsion.model.engine import EngineParameters, build_engine_tables, engine_torque
from torsion.model.linear import RPM
from torsion.model.nonlinear import Simulator
from torsion.model.params import ParameterSet

RNG = np.random.default_rng(29)


def mesh_row(extra: float) -> np.ndarray:
    values = {
        "base_radius_from": 0.05,
        "base_radius_to": 0.1,
        "stiffness": 6.73e8,
        "damping": 0.0,
        "backlash": 4e-5,
        "teeth_from": 20.0,
        "total_contact_ratio": 1.0 + extra,
        "oil_viscosity": 0.0,
        "squeeze_width": 0.0,
        "squeeze_length": 0.0,
        "min_film_thickness": 1e-6,
    }
    return np.array([mesh.pack(values, 0.1, 0.2, 1e-5)])


@pytest.mark.parametrize("extra", [0.78, 0.5, 0.2])
def test_tabulated_mesh_wave_is_the_closed_form_wave(extra):
    par = mesh_row(extra)
    per_rad = par[0, mesh.PHASE_PER_RAD]
    theta = RNG.uniform(-40.0, 40.0, 4000)
    got = np.array([mesh.tabulated_wave.py_func(t, par, 0) for t in theta])
    exact = np.array(
        [mesh.stiffness.py_func(t, 20.0, 1.0 + extra, 6.73e8, 50.0) for t in theta]
    )  # the law itself (exponentials)
    per_pair = par[0, mesh.PER_PAIR]
    assert np.abs(got[:, 0] - exact[:, 0]).max() < 5e-8 * per_pair
    # the slope: the closed form's to 3e-6 of its peak (50 per period), ...
    assert np.abs(got[:, 1] - exact[:, 1]).max() < 3e-6 * 50.0 * per_pair * per_rad
    # ... and the derivative of the tabulated wave itself (conservative mesh)
    e = 1e-7
    for t, (_, dk) in zip(theta[:200], got[:200], strict=True):
        up = mesh.tabulated_wave.py_func(t + e, par, 0)[0]
        down = mesh.tabulated_wave.py_func(t - e, par, 0)[0]
        assert dk == pytest.approx((up - down) / (2 * e), rel=1e-5, abs=1e-6 * per_pair * per_rad)


def test_tabulated_ramp_and_step_are_ln_cosh_and_tanh():
    for s in (1.0, 5e5):
        x = RNG.uniform(-22.0, 22.0, 20000) / s
        got = np.array([smooth.tabulated_ramp_step.py_func(v, s, 1.0 / s) for v in x])
        ramp = 0.5 * (x + np.log(np.cosh(s * x)) / s)
        step = 0.5 * (1.0 + np.tanh(s * x))
        assert np.abs(got[:, 0] - ramp).max() < 4e-10 / s
        assert np.abs(got[:, 1] - step).max() < 1e-7
        # the step is the ramp's derivative (the backlash force derives from its potential)
        e = 1e-6 / s
        num = [
            (
                smooth.tabulated_ramp_step.py_func(v + e, s, 1.0 / s)[0]
                - smooth.tabulated_ramp_step.py_func(v - e, s, 1.0 / s)[0]
            )
            / (2 * e)
            for v in x[:300]
        ]
        np.testing.assert_allclose(got[:300, 1], num, atol=1e-8)


@pytest.mark.parametrize("degrees", [3.0, 10.0])
def test_tabulated_cardan_is_the_closed_form_joint(degrees):
    beta = math.radians(degrees)
    par = np.array([shaft.pack({"stiffness": 1e4, "damping": 1.0, "cardan_angle": beta})])
    theta = RNG.uniform(-300.0, 300.0, 4000)
    got = np.array([shaft.tabulated_cardan.py_func(t, par, 0) for t in theta])
    exact = np.array([shaft.cardan_offset.py_func(t, beta) for t in theta])  # atan and series
    assert np.abs(got[:, 0] - exact[:, 0]).max() < 1e-11
    assert np.abs(got[:, 1] - exact[:, 1]).max() < 3e-9
    # the speed ratio is 1 + the tabulated lead's derivative (a conservative joint)
    e = 1e-6
    for t, (_, ratio) in zip(theta[:300], got[:300], strict=True):
        up = shaft.tabulated_cardan.py_func(t + e, par, 0)[0]
        down = shaft.tabulated_cardan.py_func(t - e, par, 0)[0]
        assert ratio - 1.0 == pytest.approx((up - down) / (2 * e), abs=1e-9)


def _lookup(table, tables, li, omega, i0, i1, fa):
    """Interpolated in angle at one load, then in speed (clamped at the grid's ends)."""
    return np.interp(omega, tables.speed_grid, (1 - fa) * table[li, :, i0] + fa * table[li, :, i1])


def _trilinear_reference(tables, theta, omega, throttle):
    """(gas, ring, kinematics) of both sections by an independent NumPy look-up of the
    unpacked tables."""
    n_angle = tables.gas.shape[3]
    u = (theta % (tables.angle_step * n_angle)) / tables.angle_step
    i0 = int(u) % n_angle
    i1 = (i0 + 1) % n_angle
    fa = u - int(u)
    loads = range(len(tables.load_grid))
    out = []
    for section in range(2):
        gas, ring = (
            np.interp(
                throttle,
                tables.load_grid,
                [_lookup(table[section], tables, li, omega, i0, i1, fa) for li in loads],
            )
            for table in (tables.gas, tables.ring)
        )
        kin = (1 - fa) * tables.kinematics[section, :, i0] + fa * tables.kinematics[section, :, i1]
        out.append((gas, ring, kin))
    return out


def test_packed_engine_tables_give_the_trilinear_torque_of_the_unpacked_ones():
    engine = EngineParameters()
    tables = build_engine_tables(engine)
    m_rec, c_rv, c_ps, c_visc, c_const, _, share = tables.coefficients[:7]
    for _ in range(300):
        theta = RNG.uniform(-20.0, 20.0)
        omega = RNG.uniform(600.0, 2300.0) * RPM
        throttle = RNG.choice([0.0, 1.0, RNG.uniform(0.0, 1.0)])
        alpha = RNG.uniform(-300.0, 300.0)
        got = engine_torque(theta, omega, alpha, throttle, *tables.kernel_args)
        crank = c_visc * omega + c_const  # tanh(omega / 1 rad/s) = 1 at these speeds
        for section, (gas, ring, kin) in enumerate(
            _trilinear_reference(tables, theta, omega, throttle)
        ):
            total = gas - ring - m_rec * (omega * omega * kin[0] + alpha * kin[1])
            total -= c_rv * math.sqrt(omega) * kin[2] + c_ps * omega * kin[1]
            total -= (share if section == 0 else 1.0 - share) * crank
            assert got[section] == pytest.approx(total, rel=1e-11, abs=1e-9)


@pytest.mark.parametrize("bad", [math.nan, math.inf])
def test_a_nan_or_inf_state_is_caught_under_fastmath(bad):
    sim = Simulator(ParameterSet.preset().with_load("full"), 10)
    y0, _ = sim.initial_state(900 * RPM)
    y0[3] = bad  # an angle: the speed limit (inf here) cannot see it, only the NaN check
    _, status, _, _ = k.integrate_all(
        y0,
        sim.step_s,
        20 * sim.step_s,
        sim.compiled.kernel_net(),
        sim.tables.kernel_args,
        engine_on=True,
        speed_limit=math.inf,
    )
    assert status == k.DIVERGED


def _cell_by_int(u: float, cells: int) -> tuple[int, float]:
    """A table's cell and fraction the way the kernel took them before issue 29's round 3:
    ``int`` (truncation) and ``u − j``, clamped to the last cell (the second method)."""
    j = min(int(u), cells - 1)
    return max(j, 0), u - max(min(int(u), cells - 1), 0)


def test_the_float_floor_cells_are_the_int_cells_bit_for_bit():
    """The laws take a table's cell and fraction from ``np.floor`` / ``np.trunc`` (no int ->
    float round trip): the compiled laws give the int-based look-up's values exactly, at
    random states and where it matters, on cell and period boundaries and a rounding off them."""
    par_mesh = mesh_row(0.78)
    par_cardan = np.array([shaft.pack({"stiffness": 1e4, "damping": 1.0, "cardan_angle": 0.1})])
    per_rad = par_mesh[0, mesh.PHASE_PER_RAD]
    edges = np.array([0.0, 1.0, 7.0, -3.0, 0.5, 1023.0 / 1024.0])
    nudged = np.concatenate([edges + d for d in (0.0, 1e-15, -1e-15, 1e-12, -1e-12)])
    wave_thetas = np.concatenate([RNG.uniform(-40.0, 40.0, 500), nudged / per_rad])
    extra = par_mesh[0, mesh.EXTRA_PAIR]
    for t in wave_thetas:
        phase = per_rad * t
        d = phase - math.floor(phase) - 0.5 * extra
        d = d - 1.0 if d >= 0.5 else (d + 1.0 if d < -0.5 else d)
        j, frac = _cell_by_int((d + 0.5) * mesh.WAVE_POINTS, mesh.WAVE_POINTS)
        c = par_mesh[0, mesh.WAVE_TABLE + 4 * j : mesh.WAVE_TABLE + 4 * j + 4]
        square = c[0] + frac * (c[1] + frac * (c[2] + frac * c[3]))
        k_ref = par_mesh[0, mesh.PER_PAIR] * (par_mesh[0, mesh.WHOLE_PAIRS] + square)
        assert mesh.tabulated_wave(t, par_mesh, 0)[0] == k_ref
    cardan_thetas = np.concatenate([RNG.uniform(-300.0, 300.0, 500), nudged * math.pi])
    for t in cardan_thetas:
        phase = t * (1.0 / math.pi)  # the law's product by 1/π
        j, frac = _cell_by_int((phase - math.floor(phase)) * shaft.CARDAN_CELLS, shaft.CARDAN_CELLS)
        c = par_cardan[0, shaft.CARDAN_TABLE + 4 * j : shaft.CARDAN_TABLE + 4 * j + 4]
        delta = c[0] + frac * (c[1] + frac * (c[2] + frac * c[3]))
        assert shaft.tabulated_cardan(t, par_cardan, 0)[0] == delta
    s = 5e5
    for x in np.concatenate([RNG.uniform(-22.0, 22.0, 500), np.arange(0, 1281) / 64.0]) / s:
        z = s * x
        if abs(z) > 20.0:
            continue
        j, frac = _cell_by_int(abs(z) * smooth.SOFTPLUS_CELLS_PER_UNIT, smooth.SOFTPLUS.shape[0])
        c = smooth.SOFTPLUS[j]
        f = c[0] + frac * (c[1] + frac * (c[2] + frac * c[3]))
        ramp = 0.5 * (x + (abs(z) + f - smooth.LOG2) * (1.0 / s))
        assert smooth.tabulated_ramp_step(x, s, 1.0 / s)[0] == ramp
