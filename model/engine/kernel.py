"""Precomputed engine tables and the compiled engine torque of the time-domain kernel (numba)."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from .combustion import full_load_charge
from .kinematics import (
    cylinder_phases,
    front_cylinder_mask,
    piston_acceleration_factor,
    piston_velocity_factor,
    wrap_cycle_angle,
)
from .parameters import _CYCLE, _RPM, EngineParameters
from .pressure_table import PressureTable
from .torque import _cylinder_pressures


# ---------------------------------------------------------------------------------------------
# Precomputed tables and the compiled kernel
# ---------------------------------------------------------------------------------------------
class EngineTables(NamedTuple):
    """Tables of the compiled engine model, plain float64 arrays (see :func:`build_engine_tables`).

    Attributes
    ----------
    angle_step : float
        Crank-angle step of the tables [rad]; the tables cover [0, 4 pi) periodically.
    speed_grid : numpy.ndarray
        Speeds [rad/s], increasing; outside, the end values are held.
    load_grid : numpy.ndarray
        Throttle / load fractions [-], increasing; outside, the end values are held.
    gas : numpy.ndarray
        Gas torque of each section [N m], shape (2, load, speed, angle); section 0 = front (J1).
    ring : numpy.ndarray
        Magnitude of the gas-loaded ring friction torque of each section [N m], same shape.
    kinematics : numpy.ndarray
        Section sums of x'' x' [m^2/rad^3], x'^2 [m^2/rad^2] and |x'|^1.5 [m^1.5/rad^1.5], shape
        (2, 3, angle).
    coefficients : numpy.ndarray
        [m_rec kg, c_rv, c_ps, crank viscous N m s/rad, crank constant N m, omega_s rad/s, front
        share of the crank friction].
    full_load_intake_pressure : numpy.ndarray
        Calibrated WOT intake (boost) pressure at the speed grid [Pa abs] (Wiebe model; NaN for
        a pressure table).
    full_load_heat_release : numpy.ndarray
        Calibrated WOT heat release per cylinder and cycle [J] (NaN for a pressure table).
    full_load_peak_pressure : numpy.ndarray
        Peak cylinder pressure at WOT at the speed grid [Pa abs].
    cells : numpy.ndarray
        ``gas`` and ``ring`` packed for the compiled kernel, shape (load, speed, angle, 4): the
        front and rear gas torque, then the front and rear ring-friction magnitude, so that one
        table point's four values sit in one 32-byte block (:func:`pack_cells`).
    cell_kinematics : numpy.ndarray
        ``kinematics`` packed the same way, shape (angle, 8): x'' x', x'^2, |x'|^1.5 of the
        front, then of the rear section, and two zeros (one 64-byte line per angle).
    speed_inv_step : numpy.ndarray
        1 / (speed_grid[i + 1] − speed_grid[i]) [s/rad] (no division in the kernel's look-up).
    """

    angle_step: float
    speed_grid: np.ndarray
    load_grid: np.ndarray
    gas: np.ndarray
    ring: np.ndarray
    kinematics: np.ndarray
    coefficients: np.ndarray
    full_load_intake_pressure: np.ndarray
    full_load_heat_release: np.ndarray
    full_load_peak_pressure: np.ndarray
    cells: np.ndarray
    cell_kinematics: np.ndarray
    speed_inv_step: np.ndarray

    @property
    def kernel_args(self) -> EngineKernelArgs:
        """Arguments of :func:`engine_torque` after (theta, omega, alpha, throttle)."""
        return EngineKernelArgs(
            self.angle_step,
            self.speed_grid,
            self.load_grid,
            self.cells,
            self.cell_kinematics,
            self.coefficients,
            self.speed_inv_step,
        )


class EngineKernelArgs(NamedTuple):
    """The table arguments of :func:`engine_torque` after (theta, omega, alpha, throttle),
    named as its parameters and in their order (the kernel passes them as ``*eng``)."""

    angle_step: float
    speed_grid: np.ndarray
    load_grid: np.ndarray
    cells: np.ndarray
    cell_kinematics: np.ndarray
    coefficients: np.ndarray
    speed_inv_step: np.ndarray


def pack_cells(gas: np.ndarray, ring: np.ndarray, kinematics: np.ndarray):
    """(cells, cell_kinematics) of :class:`EngineTables` from its ``gas``, ``ring`` (section,
    load, speed, angle) and ``kinematics`` (section, 3, angle): what the kernel reads at one
    table point side by side, a few cache lines per evaluation instead of one per section,
    table and corner (issue 29)."""
    cells = np.stack((gas[0], gas[1], ring[0], ring[1]), axis=-1)
    n_angle = kinematics.shape[2]
    packed = np.zeros((n_angle, 8))
    packed[:, 0:3] = kinematics[0].T
    packed[:, 3:6] = kinematics[1].T
    return np.ascontiguousarray(cells, dtype=np.float64), packed


def _speed_grid(engine, step_rpm):
    low, high = engine.full_load_speed[0], engine.full_load_speed[-1]
    if engine.boost_speed:
        low, high = min(low, engine.boost_speed[0]), max(high, engine.boost_speed[-1])
    uniform = np.arange(low, high + 1e-9, step_rpm * _RPM)
    grid = np.unique(np.concatenate((uniform, engine.full_load_speed, engine.boost_speed, [high])))
    keep = np.concatenate(([True], np.diff(grid) > 1e-6))
    return grid[keep]


def _angle_grid(angle_step_deg: float) -> tuple[float, np.ndarray]:
    """(step [rad], crank angles 0, step, ... < 4π of cylinder 1) of the tables."""
    n_angle = round(720.0 / angle_step_deg)
    if abs(n_angle * angle_step_deg - 720.0) > 1e-9:
        raise ValueError(f"720 deg must be a multiple of angle_step_deg, got {angle_step_deg}")
    step = _CYCLE / n_angle
    return step, step * np.arange(n_angle)


def _coefficients(engine: EngineParameters) -> np.ndarray:
    """``EngineTables.coefficients``: [m_rec kg, c_rv, c_ps, crank viscous N m s/rad, crank
    constant N m, omega_s rad/s, front share of the crank friction, 1/omega_s s/rad]; the
    speed grid's (cells − 1)/(last − first) [s/rad] is appended by :func:`build_engine_tables`."""
    return np.array(
        [
            engine.reciprocating_mass_kg,
            engine.friction_ring_viscous,
            engine.friction_skirt_viscous,
            engine.friction_bearing_viscous + engine.friction_auxiliary_viscous,
            engine.friction_valve_train + engine.friction_auxiliary,
            engine.friction_speed_scale,
            engine.cylinders_front / engine.cylinders,
            1.0 / engine.friction_speed_scale,
        ]
    )


def build_engine_tables(
    engine: EngineParameters,
    pressure_table: PressureTable | None = None,
    angle_step_deg=0.5,
    speed_step_rpm=25.0,
    cylinder_gas_scale=None,
) -> EngineTables:
    """Precompute the tables of the compiled engine model.

    For each crank section (front: cylinders 1..cylinders_front on J1; rear on J2), each load and
    each speed of the grid, the gas torque and the gas-loaded ring-friction magnitude are summed
    over the section's cylinders at crank angles 0, angle_step, ... < 720 deg of cylinder 1.

    Wiebe model (default): loads [0, 1] (motored and calibrated WOT; the model is linear in the
    throttle, so two loads are exact), speeds from the full-load curve range every
    ``speed_step_rpm`` plus its break points. Pressure table: its own loads and speeds.

    Parameters
    ----------
    engine : EngineParameters
        Engine model.
    pressure_table : PressureTable, optional
        Measured pressure (from :func:`load_pressure_table`) instead of the Wiebe model.
    angle_step_deg : float
        Crank-angle step [deg]; 720 must be a multiple of it.
    speed_step_rpm : float
        Speed step of the Wiebe grid [rpm].
    cylinder_gas_scale : sequence of float, optional
        One factor per cylinder (in cylinder-number order) on its gas torque, normalised to a
        mean of 1: cylinder-to-cylinder variation of the combustion (injector and charge
        spread), which a real engine has and the calibration's model does not. Used by the
        virtual test chain to "measure" trucks with an effect the model lacks (issue 22).

    Returns
    -------
    EngineTables
        Plain float64 arrays for :func:`engine_torque` (``tables.kernel_args``).
    """
    step, theta = _angle_grid(angle_step_deg)
    phi = wrap_cycle_angle(theta[:, None] - cylinder_phases(engine))  # (angle, cylinder)
    front = front_cylinder_mask(engine)
    r, l_rod = engine.crank_radius_m, engine.conrod_length_m
    x1 = piston_velocity_factor(phi, r, l_rod)
    x2 = piston_acceleration_factor(phi, r, l_rod)
    ring_shape = np.abs(x1) * (1.0 - np.abs(np.sin(phi)))
    if pressure_table is None:
        speeds = _speed_grid(engine, speed_step_rpm)
        loads = np.array([0.0, 1.0])
    else:
        speeds = np.asarray(pressure_table.speed, float)
        loads = np.asarray(pressure_table.load, float)
    load_mesh, speed_mesh = np.meshgrid(loads, speeds, indexing="ij")
    pressure = _cylinder_pressures(
        phi[None, None], speed_mesh[..., None], load_mesh[..., None], engine, pressure_table
    )  # (load, speed, angle, cylinder)
    gas_cyl = (pressure - engine.crankcase_pressure_pa) * engine.piston_area_m2 * x1
    if cylinder_gas_scale is not None:
        gas_cyl = gas_cyl * _cylinder_factors(cylinder_gas_scale, gas_cyl.shape[-1])
    ring_load = np.maximum(
        pressure - engine.crankcase_pressure_pa + engine.friction_ring_elastic_pressure, 0.0
    )
    ring_cyl = engine.friction_ring_mixed * ring_load * ring_shape
    shapes = np.stack((x2 * x1, x1**2, np.abs(x1) ** 1.5))  # (3, angle, cylinder)
    gas, ring, kinematics = (_by_section(a, front) for a in (gas_cyl, ring_cyl, shapes))
    span = speeds[-1] - speeds[0] if len(speeds) > 1 else 0.0
    coefficients = np.append(_coefficients(engine), (len(speeds) - 1) / span if span > 0 else 0.0)
    p_int, heat = _full_load_charge(speeds, engine, pressure_table)
    peak = pressure[-1].max(axis=(-2, -1))
    gas, ring, kinematics = (
        np.ascontiguousarray(a, dtype=np.float64) for a in (gas, ring, kinematics)
    )
    cells, cell_kinematics = pack_cells(gas, ring, kinematics)
    return EngineTables(
        angle_step=float(step),
        speed_grid=np.ascontiguousarray(speeds, dtype=np.float64),
        load_grid=np.ascontiguousarray(loads, dtype=np.float64),
        gas=gas,
        ring=ring,
        kinematics=kinematics,
        coefficients=coefficients,
        full_load_intake_pressure=np.asarray(p_int, float),
        full_load_heat_release=np.asarray(heat, float),
        full_load_peak_pressure=np.asarray(peak, float),
        cells=cells,
        cell_kinematics=cell_kinematics,
        speed_inv_step=np.ascontiguousarray(1.0 / np.diff(speeds), dtype=np.float64),
    )


def _cylinder_factors(cylinder_gas_scale, cylinders: int) -> np.ndarray:
    """``build_engine_tables``' per-cylinder gas-torque factors, normalised to a mean of 1."""
    scale = np.asarray(cylinder_gas_scale, dtype=float)
    if scale.shape != (cylinders,) or not np.all(np.isfinite(scale) & (scale > 0)):
        raise ValueError(
            f"cylinder_gas_scale: expected {cylinders} positive factors, found {scale.tolist()}"
        )
    return scale / scale.mean()


def _full_load_charge(speeds, engine, pressure_table):
    """Full-load intake pressure and heat release per speed (the Wiebe model's; nan for a
    measured pressure table)."""
    if pressure_table is None:
        return full_load_charge(speeds, engine)
    return np.full(speeds.shape, np.nan), np.full(speeds.shape, np.nan)


def _by_section(per_cylinder: np.ndarray, front: np.ndarray) -> np.ndarray:
    """Sums over the front and the rear crank section's cylinders (the last axis), stacked."""
    return np.stack((per_cylinder[..., front].sum(-1), per_cylinder[..., ~front].sum(-1)))


@njit(cache=True, error_model="numpy", _nrt=False, inline="always")
def _bracket(grid, x):
    """Lower index, upper index and fraction of x in an increasing grid, x clamped."""
    n = grid.shape[0]
    if n == 1 or x <= grid[0]:
        return 0, min(1, n - 1), 0.0
    if x >= grid[n - 1]:
        return n - 2, n - 1, 1.0
    # np.searchsorted(grid, x, side="right") - 1 (the last grid[i] <= x) without compiling
    # numpy's searchsorted (half a second of every cold start, issue 16): guessed as if the grid
    # were uniform (the Wiebe speed grid is, every 25 rpm), then corrected by walking, so the
    # index is the same for any increasing grid and found in one step for a uniform one
    i = int((x - grid[0]) / (grid[n - 1] - grid[0]) * (n - 1))
    if i > n - 2:
        i = n - 2
    while i > 0 and grid[i] > x:
        i -= 1
    while grid[i + 1] <= x:
        i += 1
    return i, i + 1, (x - grid[i]) / (grid[i + 1] - grid[i])


@njit(cache=True, error_model="numpy", _nrt=False, inline="always")
def _bracket_speed(grid, inv_step, guess_scale, x):
    """:func:`_bracket` of the speed grid without a division: the uniform guess scaled by
    ``guess_scale`` = (n − 1)/(last − first), the fraction by the cell's ``inv_step``."""
    n = grid.shape[0]
    if n == 1 or x <= grid[0]:
        return 0, min(1, n - 1), 0.0
    if x >= grid[n - 1]:
        return n - 2, n - 1, 1.0
    i = int((x - grid[0]) * guess_scale)
    if i > n - 2:
        i = n - 2
    while i > 0 and grid[i] > x:
        i -= 1
    while grid[i + 1] <= x:
        i += 1
    return i, i + 1, (x - grid[i]) * inv_step[i]


@njit(cache=True, error_model="numpy", _nrt=False, inline="always")
def _bilinear(cells, load, s0, s1, i0, i1, fs, fa):
    """The four packed values (gas front, gas rear, ring front, ring rear) at one load,
    interpolated in speed and angle."""
    return (
        _bilinear_one(cells, load, s0, s1, i0, i1, fs, fa, 0),
        _bilinear_one(cells, load, s0, s1, i0, i1, fs, fa, 1),
        _bilinear_one(cells, load, s0, s1, i0, i1, fs, fa, 2),
        _bilinear_one(cells, load, s0, s1, i0, i1, fs, fa, 3),
    )


@njit(cache=True, error_model="numpy", _nrt=False, inline="always")
def _bilinear_one(cells, load, s0, s1, i0, i1, fs, fa, k):
    low = cells[load, s0, i0, k] + fa * (cells[load, s0, i1, k] - cells[load, s0, i0, k])
    high = cells[load, s1, i0, k] + fa * (cells[load, s1, i1, k] - cells[load, s1, i0, k])
    return low + fs * (high - low)


# Not inlined: one compiled copy of the table look-up (inlined, its three cases would each be a
# copy in the kernel, about 1.5 s of its cold compile).
@njit(cache=True, error_model="numpy", _nrt=False)
def _table_point(cells, l0, l1, s0, s1, i0, i1, fl, fs, fa):
    """Trilinear interpolation of the packed cells[load, speed, angle, 4]: (gas front, gas rear,
    ring front, ring rear); at a load on the grid (full load, motored: fl 1 or 0) the other
    load's corners are not read."""
    if fl == 1.0:
        return _bilinear(cells, l1, s0, s1, i0, i1, fs, fa)
    g0, g1, r0, r1 = _bilinear(cells, l0, s0, s1, i0, i1, fs, fa)
    if fl == 0.0:
        return g0, g1, r0, r1
    h0, h1, q0, q1 = _bilinear(cells, l1, s0, s1, i0, i1, fs, fa)
    return g0 + fl * (h0 - g0), g1 + fl * (h1 - g1), r0 + fl * (q0 - r0), r1 + fl * (q1 - r1)


@njit(cache=True, error_model="numpy", _nrt=False, inline="always")
def engine_torque(
    theta_rad,
    omega_rad_s,
    alpha_rad_s2,
    throttle,
    angle_step,
    speed_grid,
    load_grid,
    cells,
    cell_kinematics,
    coefficients,
    speed_inv_step,
):
    """Engine torque on the front (J1) and rear (J2) crank sections, compiled (numba) [N m].

    Trilinear interpolation of the gas and gas-loaded ring-friction tables (angle periodic over
    720 deg; speed and load clamped to the grid), plus the reciprocating inertia torque
    -m_rec (omega^2 sum x''x' + alpha sum x'^2) and the speed-dependent Rezeka-Henein friction
    terms. No allocation; callable from another njit function.

    The alpha term is the variable reciprocating inertia J_rec(theta) = m_rec sum x'^2 of each
    section (see :func:`engine_reciprocating_inertia`): a right-hand side may pass alpha = 0 and
    add J_rec to the section's inertia instead, which avoids an implicit equation.

    Parameters
    ----------
    theta_rad : float
        Crank angle of cylinder 1 from its firing TDC [rad] (any value; taken modulo 4 pi).
    omega_rad_s : float
        Crank speed [rad/s].
    alpha_rad_s2 : float
        Crank angular acceleration [rad/s^2].
    throttle : float
        Throttle / load fraction [-] (0 motored, 1 full load).
    angle_step, speed_grid, load_grid, cells, cell_kinematics, coefficients, speed_inv_step
        ``EngineTables.kernel_args`` from :func:`build_engine_tables` (the packed tables).

    Returns
    -------
    (float, float)
        Torque on the front and the rear crank section [N m].

    References
    ----------
    Reconstruction section 5 (T_e = sum_i (T_g,i + T_j,i) - T_f, applied to J1/J2);
    Rezeka & Henein (1984), SAE 840179.
    """
    n_angle = cells.shape[2]
    cycle = angle_step * n_angle
    # reciprocals of loop invariants (hoisted out of the integrator's loop): no division on the
    # way from the crank angle to the torque; a wrap landing a rounding off the cycle's ends is
    # harmless (the tables are periodic, the fraction then a rounding outside [0, 1])
    inv_step = 1.0 / angle_step
    # float floors (np.floor, np.trunc: math.floor's and int's values without their int ->
    # float round trips on the way to the fraction)
    wrapped = theta_rad - cycle * np.floor(theta_rad * (inv_step / n_angle))
    u = wrapped * inv_step
    cell = np.trunc(u)
    if cell >= n_angle:
        cell = n_angle - 1.0
    fa = u - cell
    i0 = int(cell)
    i1 = i0 + 1
    if i1 == n_angle:
        i1 = 0
    s0, s1, fs = _bracket_speed(speed_grid, speed_inv_step, coefficients[8], omega_rad_s)
    l0, l1, fl = _bracket(load_grid, throttle)
    m_rec = coefficients[0]
    c_rv = coefficients[1]
    c_ps = coefficients[2]
    # tanh of the speed over its scale (1 rad/s): saturated beyond 20, where tanh is ±1 exactly
    # (1 − 8.5e-18 at 20 rounds to 1): the call skipped whenever the engine turns
    ratio = omega_rad_s * coefficients[7]
    if ratio > 20.0:
        sign = 1.0
    elif ratio < -20.0:
        sign = -1.0
    else:
        sign = math.tanh(ratio)
    speed = abs(omega_rad_s)
    crank = sign * (coefficients[3] * speed + coefficients[4])
    share = coefficients[6]
    root_speed = math.sqrt(speed)
    out0 = 0.0
    out1 = 0.0
    kin = cell_kinematics
    g0, g1, r0, r1 = _table_point(cells, l0, l1, s0, s1, i0, i1, fl, fs, fa)
    for section in range(2):
        total = g0 - sign * r0 if section == 0 else g1 - sign * r1
        at = 3 * section
        k_acc = kin[i0, at] + fa * (kin[i1, at] - kin[i0, at])
        k_sq = kin[i0, at + 1] + fa * (kin[i1, at + 1] - kin[i0, at + 1])
        k_15 = kin[i0, at + 2] + fa * (kin[i1, at + 2] - kin[i0, at + 2])
        total -= m_rec * (omega_rad_s * omega_rad_s * k_acc + alpha_rad_s2 * k_sq)
        total -= sign * (c_rv * root_speed * k_15 + c_ps * speed * k_sq)
        if section == 0:
            out0 = total - share * crank
        else:
            out1 = total - (1.0 - share) * crank
    return out0, out1


@njit(cache=True)
def engine_reciprocating_inertia(theta_rad, angle_step, kinematics, reciprocating_mass_kg):
    """Variable reciprocating inertia of the front and rear sections, m_rec sum x'^2 [kg m^2].

    Parameters
    ----------
    theta_rad : float
        Crank angle of cylinder 1 from its firing TDC [rad].
    angle_step, kinematics : float, numpy.ndarray
        From :class:`EngineTables`.
    reciprocating_mass_kg : float
        m_rec [kg] (``EngineTables.coefficients[0]``).
    """
    n_angle = kinematics.shape[2]
    cycle = angle_step * n_angle
    wrapped = theta_rad - cycle * math.floor(theta_rad / cycle)
    u = wrapped / angle_step
    i0 = min(int(u), n_angle - 1)
    fa = u - i0
    i1 = 0 if i0 + 1 == n_angle else i0 + 1
    front = kinematics[0, 1, i0] + fa * (kinematics[0, 1, i1] - kinematics[0, 1, i0])
    rear = kinematics[1, 1, i0] + fa * (kinematics[1, 1, i1] - kinematics[1, 1, i0])
    return reciprocating_mass_kg * front, reciprocating_mass_kg * rear


@njit(cache=True)
def idle_governor_load(throttle, omega_rad_s, creep_speed, governor_droop):
    """Load demanded by a proportional low-idle governor, max(throttle, (w_creep - w)/droop) [-].

    The engine holds its creep speed (about 650 rpm, issue 3 run-up scenario) against the driving
    resistance: below ``creep_speed`` the load rises linearly, reaching 1 at
    ``creep_speed - governor_droop``. ``governor_droop <= 0`` disables the governor.

    Parameters
    ----------
    throttle : float
        Driver throttle [-].
    omega_rad_s : float
        Engine speed [rad/s].
    creep_speed, governor_droop : float
        ``EngineParameters.creep_speed`` and ``governor_droop`` [rad/s].
    """
    if governor_droop <= 0.0:
        return throttle
    demand = (creep_speed - omega_rad_s) / governor_droop
    if demand < 0.0:
        demand = 0.0
    elif demand > 1.0:
        demand = 1.0
    return throttle if throttle > demand else demand
