"""Heat release, cylinder pressure, gas torque and the full-load calibration (Heywood 1988,
sections 9.2.2 and 10.3)."""

from __future__ import annotations

import math
from functools import lru_cache

import numpy as np

from .friction import _friction_sign, crank_friction_torque
from .kinematics import cylinder_volume, piston_velocity_factor, wrap_cycle_angle
from .parameters import _CYCLE, _DEG, _GAS_CONSTANT_AIR, EngineParameters


# ---------------------------------------------------------------------------------------------
# Heat release and cylinder pressure (Heywood 1988, sections 9.2.2 and 10.3)
# ---------------------------------------------------------------------------------------------
def wiebe_burned_fraction(crank_angle, combustion_start, combustion_duration, wiebe_a, wiebe_m):
    """Wiebe mass fraction burned x_b = 1 - exp(-a ((phi - phi_soc)/dphi)^(m+1)).

    Parameters
    ----------
    crank_angle : array_like
        Crank angle phi [rad ATDC].
    combustion_start : float
        Start of combustion phi_soc [rad ATDC].
    combustion_duration : float
        Combustion duration dphi [rad].
    wiebe_a, wiebe_m : float
        Wiebe efficiency parameter a and form factor m [-].

    Returns
    -------
    numpy.ndarray
        Burned fraction [-]: 0 before phi_soc, 1 - exp(-a) at the end of the duration, tending to 1.

    References
    ----------
    Heywood (1988), eq. 9.23; reconstruction section 5 (a = 6.9, m = 1.2, -6 deg, 55 deg).
    """
    s = np.clip(
        (np.asarray(crank_angle, dtype=float) - combustion_start) / combustion_duration, 0.0, None
    )
    return 1.0 - np.exp(-wiebe_a * s ** (wiebe_m + 1.0))


def wiebe_burn_rate(crank_angle, combustion_start, combustion_duration, wiebe_a, wiebe_m):
    """Wiebe burn rate dx_b/dphi = a (m+1)/dphi s^m exp(-a s^(m+1)), s = (phi - phi_soc)/dphi [1/rad].

    Parameters are those of :func:`wiebe_burned_fraction`.

    References
    ----------
    Heywood (1988), derivative of eq. 9.23.
    """  # noqa: E501
    s = np.clip(
        (np.asarray(crank_angle, dtype=float) - combustion_start) / combustion_duration, 0.0, None
    )
    return (
        wiebe_a
        * (wiebe_m + 1.0)
        / combustion_duration
        * s**wiebe_m
        * np.exp(-wiebe_a * s ** (wiebe_m + 1.0))
    )


@lru_cache(maxsize=16)
def _heat_release_integral(engine: EngineParameters):
    """Grid and values of I(phi) = int_soc^phi V^(gamma-1) dx_b/dphi dphi' from SOC to EVO."""
    step = 0.01 * _DEG
    n = math.ceil((engine.exhaust_valve_opening - engine.combustion_start) / step) + 1
    grid = np.linspace(engine.combustion_start, engine.exhaust_valve_opening, n)
    integrand = cylinder_volume(grid, engine) ** (
        engine.polytropic_exponent - 1.0
    ) * wiebe_burn_rate(
        grid, engine.combustion_start, engine.combustion_duration, engine.wiebe_a, engine.wiebe_m
    )
    values = np.concatenate(
        ([0.0], np.cumsum(0.5 * (integrand[1:] + integrand[:-1]) * np.diff(grid)))
    )
    return grid, values


def cylinder_pressure(crank_angle, intake_pressure_pa, heat_release_j, engine: EngineParameters):
    """Cylinder pressure of the single-zone first-law model with Wiebe heat release [Pa abs].

    Closed cycle (IVC..EVO): the first law for an ideal gas with constant gamma and the apparent
    heat release Q x_b(phi), dp/dphi = -gamma p/V dV/dphi + (gamma-1)/V Q dx_b/dphi, integrates to
    p V^gamma = p_IVC V_IVC^gamma + (gamma-1) Q int V^(gamma-1) dx_b. Gas exchange: the intake
    pressure from gas-exchange TDC to IVC; after EVO a half-cosine blowdown over
    ``blowdown_duration`` to the exhaust pressure ``exhaust_pressure_ratio * p_int``, held to TDC.
    With ``heat_release_j = 0`` the cycle is motored (an isentropic compression and expansion).

    Parameters
    ----------
    crank_angle : array_like
        Cylinder-local crank angle phi [rad ATDC]; wrapped to one 720 deg cycle.
    intake_pressure_pa : array_like
        Intake (boost) pressure, equal to the pressure at IVC [Pa abs]; broadcast with the angle.
    heat_release_j : array_like
        Apparent heat released per cylinder and cycle, Q [J]; broadcast with the angle.
    engine : EngineParameters
        Geometry, Wiebe constants, gamma, valve timing.

    Returns
    -------
    numpy.ndarray
        Pressure p [Pa abs]. Linear in (intake pressure, heat release).

    References
    ----------
    Heywood (1988), eq. 10.8 (single-zone first law) and eq. 9.23 (Wiebe); reconstruction
    section 5 (epsilon 17.5, gamma 1.33, IVC -160 deg, EVO +130 deg).
    """
    phi = wrap_cycle_angle(crank_angle)
    p_int = np.asarray(intake_pressure_pa, dtype=float)
    heat = np.asarray(heat_release_j, dtype=float)
    gamma = engine.polytropic_exponent
    grid, integral = _heat_release_integral(engine)
    v_ivc_g = float(cylinder_volume(engine.intake_valve_closing, engine)) ** gamma

    def closed(angle):
        i_value = np.interp(angle, grid, integral, left=0.0, right=integral[-1])
        return (p_int * v_ivc_g + (gamma - 1.0) * heat * i_value) / cylinder_volume(
            angle, engine
        ) ** gamma

    p_evo = closed(np.float64(engine.exhaust_valve_opening))
    p_exh = engine.exhaust_pressure_ratio * p_int
    s = np.clip((phi - engine.exhaust_valve_opening) / engine.blowdown_duration, 0.0, 1.0)
    blowdown = p_exh + (p_evo - p_exh) * 0.5 * (1.0 + np.cos(math.pi * s))
    return np.where(
        phi < engine.intake_valve_closing,
        p_int * np.ones_like(phi),
        np.where(phi <= engine.exhaust_valve_opening, closed(phi), blowdown),
    )


def gas_torque(crank_angle, pressure_pa, engine: EngineParameters):
    """Gas torque of one cylinder T_g = (p - p_cc) A_p dx/dphi [N m].

    Parameters
    ----------
    crank_angle : array_like
        Cylinder-local crank angle phi [rad].
    pressure_pa : array_like
        Cylinder pressure p [Pa abs] at those angles.
    engine : EngineParameters
        Geometry and crankcase pressure p_cc.

    References
    ----------
    Reconstruction section 5 (T_g,i); Heywood (1988), section 2.2 (virtual work of the piston
    force through dx/dphi).
    """
    lever = piston_velocity_factor(crank_angle, engine.crank_radius_m, engine.conrod_length_m)
    return (np.asarray(pressure_pa) - engine.crankcase_pressure_pa) * engine.piston_area_m2 * lever


# ---------------------------------------------------------------------------------------------
# Full-load calibration and operating point
# ---------------------------------------------------------------------------------------------
@lru_cache(maxsize=16)
def _unit_cycle(engine: EngineParameters):
    """Per-cylinder cycle means of the gas and ring-load terms per unit intake pressure / heat."""
    n = 14400  # 0.05 deg
    phi = -2.0 * math.pi + _CYCLE * np.arange(n) / n
    r, l_rod = engine.crank_radius_m, engine.conrod_length_m
    lever = piston_velocity_factor(phi, r, l_rod)
    p_per_intake = cylinder_pressure(phi, 1.0, 0.0, engine)  # [Pa/Pa]
    p_per_heat = cylinder_pressure(phi, 0.0, 1.0, engine)  # [Pa/J]
    ring_shape = np.abs(lever) * (1.0 - np.abs(np.sin(phi)))
    area = engine.piston_area_m2
    return {
        "gas_per_intake": float(np.mean(p_per_intake * area * lever)),
        "gas_per_heat": float(np.mean(p_per_heat * area * lever)),
        "ring_per_intake": float(np.mean(p_per_intake * ring_shape)),
        "ring_per_heat": float(np.mean(p_per_heat * ring_shape)),
        "ring_shape": float(np.mean(ring_shape)),
        "lever_15": float(np.mean(np.abs(lever) ** 1.5)),
        "lever_2": float(np.mean(lever**2)),
    }


def _mean_brake_coefficients(speed_rad_s, engine: EngineParameters):
    """Mean brake torque = p_int a1 + Q a2 + c(omega) for the Wiebe model (whole engine)."""
    u = _unit_cycle(engine)
    omega = np.asarray(speed_rad_s, dtype=float)
    sign = _friction_sign(omega, engine)
    n = engine.cylinders
    a1 = n * (u["gas_per_intake"] - sign * engine.friction_ring_mixed * u["ring_per_intake"])
    a2 = n * (u["gas_per_heat"] - sign * engine.friction_ring_mixed * u["ring_per_heat"])
    constant_load = engine.friction_ring_elastic_pressure - engine.crankcase_pressure_pa
    c = n * (
        -sign * engine.friction_ring_mixed * constant_load * u["ring_shape"]
        - sign * engine.friction_ring_viscous * np.sqrt(np.abs(omega)) * u["lever_15"]
        - sign * engine.friction_skirt_viscous * np.abs(omega) * u["lever_2"]
    ) + crank_friction_torque(omega, engine)
    return a1, a2, c


def full_load_torque(speed_rad_s, engine: EngineParameters):
    """Full-load mean brake torque of the curve, linear in speed, end values held [N m]."""
    return np.interp(speed_rad_s, engine.full_load_speed, engine.full_load_torque)


def heat_per_intake_pressure(engine: EngineParameters) -> float:
    """Heat release per unit intake pressure at the full-load air-fuel ratio [J/Pa].

    Trapped air m_a = p_int V_IVC / (R T_IVC); Q = LHV m_a / AFR.
    """
    v_ivc = float(cylinder_volume(engine.intake_valve_closing, engine))
    return (
        engine.fuel_heating_value_j_kg
        * v_ivc
        / (_GAS_CONSTANT_AIR * engine.intake_temperature_k * engine.air_fuel_ratio)
    )


def full_load_charge(speed_rad_s, engine: EngineParameters):
    """Intake pressure and heat release per cylinder at wide-open throttle, calibrated to the curve.

    Default (no boost schedule): the boost is the load knob (reconstruction section 5). The heat
    release is tied to the trapped charge by the air-fuel ratio, Q = k p_int, and p_int is solved
    so that the mean brake torque (gas - friction) equals the full-load torque; where that would
    need less than the motored intake pressure, p_int is held there and Q solved instead. With a
    boost schedule (``boost_speed``/``boost_pressure``) the schedule sets p_int and Q is solved.
    The model is linear in (p_int, Q), so the calibration is exact (one solve per speed).

    Parameters
    ----------
    speed_rad_s : array_like
        Engine speed [rad/s].
    engine : EngineParameters
        Engine model and full-load curve.

    Returns
    -------
    intake_pressure_pa, heat_release_j : numpy.ndarray
        Intake pressure [Pa abs] and heat release per cylinder and cycle [J] (>= 0).
    """
    omega = np.asarray(speed_rad_s, dtype=float)
    target = full_load_torque(omega, engine)
    a1, a2, c = _mean_brake_coefficients(omega, engine)
    p_min = engine.motored_intake_pressure_pa
    if engine.boost_speed:
        p_int = np.interp(omega, engine.boost_speed, engine.boost_pressure)
        heat = (target - c - p_int * a1) / a2
    else:
        k = heat_per_intake_pressure(engine)
        p_int = (target - c) / (a1 + k * a2)
        heat = k * p_int
        low = p_int < p_min
        p_int = np.where(low, p_min, p_int)
        heat = np.where(low, (target - c - p_min * a1) / a2, heat)
    return p_int, np.maximum(heat, 0.0)


def operating_charge(speed_rad_s, throttle, engine: EngineParameters):
    """Intake pressure [Pa abs] and heat release [J] at a throttle, scaling the charge linearly.

    p_int = p_motored + throttle (p_WOT - p_motored), Q = throttle Q_WOT, throttle clipped to
    [0, 1]; so the pressure trace is p_motored + throttle (p_WOT - p_motored) (reconstruction
    section 5, throttle blending).
    """
    throttle = np.clip(np.asarray(throttle, dtype=float), 0.0, 1.0)
    p_wot, q_wot = full_load_charge(speed_rad_s, engine)
    p_mot = engine.motored_intake_pressure_pa
    return p_mot + throttle * (p_wot - p_mot), throttle * q_wot
