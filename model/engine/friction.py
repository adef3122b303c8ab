"""Friction torque in the component form of Rezeka & Henein (1984), SAE 840179."""

from __future__ import annotations

import numpy as np

from .kinematics import piston_velocity_factor
from .parameters import EngineParameters

# ---------------------------------------------------------------------------------------------
# Torques of one cylinder
# ---------------------------------------------------------------------------------------------


def _friction_sign(omega, engine):
    return np.tanh(np.asarray(omega, dtype=float) / engine.friction_speed_scale)


def piston_friction_torque(crank_angle, omega_rad_s, pressure_pa, engine: EngineParameters):
    """Piston-assembly friction torque of one cylinder, Rezeka-Henein components [N m].

    T = -sign(omega) |dx/dphi| (F_rv + F_rm + F_ps) with the friction forces along the bore

    * ring viscous (hydrodynamic, sqrt(mu U W) law): F_rv = c_rv sqrt(|U_p|);
    * ring mixed lubrication, loaded by the gas and ring tension and active near the dead centres:
      F_rm = c_rm max(p - p_cc + p_e, 0) (1 - |sin phi|);
    * piston skirt viscous shear: F_ps = c_ps |U_p|;

    U_p = omega dx/dphi; sign(omega) is regularised as tanh(omega / omega_s).

    Parameters
    ----------
    crank_angle : array_like
        Cylinder-local crank angle phi [rad].
    omega_rad_s : array_like
        Crank speed omega [rad/s].
    pressure_pa : array_like
        Cylinder pressure p [Pa abs].
    engine : EngineParameters
        ``friction_ring_viscous`` c_rv [N (s/m)^0.5], ``friction_ring_mixed`` c_rm [m^2],
        ``friction_ring_elastic_pressure`` p_e [Pa], ``friction_skirt_viscous`` c_ps [N s/m].

    Returns
    -------
    numpy.ndarray
        Friction torque on the crank [N m] (negative when turning forwards).

    References
    ----------
    Rezeka & Henein (1984), SAE 840179: ring viscous, ring mixed (1 - |sin phi|) and piston-skirt
    terms; paper, "Transient model of engine excitation" (friction by Rezeka-Henein).
    """
    lever = np.abs(
        piston_velocity_factor(crank_angle, engine.crank_radius_m, engine.conrod_length_m)
    )
    omega = np.abs(np.asarray(omega_rad_s, dtype=float))
    ring_load = np.maximum(
        np.asarray(pressure_pa)
        - engine.crankcase_pressure_pa
        + engine.friction_ring_elastic_pressure,
        0.0,
    )
    force = (
        engine.friction_ring_viscous * np.sqrt(omega * lever)
        + engine.friction_ring_mixed * ring_load * (1.0 - np.abs(np.sin(crank_angle)))
        + engine.friction_skirt_viscous * omega * lever
    )
    return -_friction_sign(omega_rad_s, engine) * force * lever


def crank_friction_torque(omega_rad_s, engine: EngineParameters):
    """Crank-train friction torque of the whole engine: bearings, valve train, auxiliaries [N m].

    T = -sign(omega) (c_b |omega| + T_vt + T_aux + c_aux |omega|): hydrodynamic main and big-end
    bearings (Petroff, proportional to speed), valve train (cam/follower mixed lubrication,
    about constant), auxiliaries (oil, coolant and fuel pumps).

    Parameters
    ----------
    omega_rad_s : array_like
        Crank speed omega [rad/s].
    engine : EngineParameters
        ``friction_bearing_viscous`` [N m s/rad], ``friction_valve_train`` [N m],
        ``friction_auxiliary`` [N m], ``friction_auxiliary_viscous`` [N m s/rad].

    References
    ----------
    Rezeka & Henein (1984), SAE 840179 (bearing, valve-train and auxiliary components).
    """
    omega = np.abs(np.asarray(omega_rad_s, dtype=float))
    magnitude = (
        (engine.friction_bearing_viscous + engine.friction_auxiliary_viscous) * omega
        + engine.friction_valve_train
        + engine.friction_auxiliary
    )
    return -_friction_sign(omega_rad_s, engine) * magnitude
