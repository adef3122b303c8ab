"""Engine excitation of the 16-DOF powertrain model: gas, reciprocating inertia and friction torque.

The study's engine is a six-cylinder four-stroke heavy-duty diesel (firing order 1-5-3-6-2-4,
120 deg crank-angle firing interval), crank radius 77.5 mm, con-rod 269.8 mm, bore 123 mm,
reciprocating mass 5.3 kg per cylinder (paper.txt, "Transient model of engine excitation";
Appendix 1 rows 15-18). The paper's equations were lost; this module follows the reconstruction
(``model-reconstruction.md`` section 5, defaults section 6):

* crank-slider kinematics x(phi), dx/dphi, d2x/dphi2 (Heywood 1988, section 2.2, eq. 2.3);
* cylinder pressure from a single-zone first-law model with a Wiebe heat release (Heywood 1988,
  sections 9.2.2 and 10.3, eqs. 9.23 and 10.8), motored when the throttle is 0;
  or, alternatively, a user-supplied pressure table (:func:`load_pressure_table`);
* gas torque (p - p_cc) A_p dx/dphi per cylinder;
* reciprocating inertia torque -m_rec (omega^2 x'' + alpha x') x' per cylinder;
* friction torque in the component form of Rezeka & Henein (1984);
* the sums on the two crank sections: cylinders 1-3 on the front crank inertia J1, 4-6 on the
  rear section J2 (reconstruction section 1.1 and 1.2).

Sign convention: all torques act on the crankshaft, positive in the direction of rotation. The
crank angle ``theta`` is the angle of cylinder 1 from its firing TDC; cylinder i sits at
phi_i = theta - psi_i with psi_i its firing delay (0, 120, ..., 600 deg in firing order). One
four-stroke cycle is 4 pi rad (720 deg). Cylinder-local angles are wrapped to [-360, 360) deg,
negative before firing TDC (crank angle ATDC).

Load. The throttle scales the charge: at throttle 0 the cylinders are motored at the motored
intake pressure with no fuel; at throttle 1 the intake (boost) pressure and the heat release are
those calibrated at build time so that the mean brake torque follows the full-load curve; in
between both scale linearly, so that the cylinder pressure is
``p = p_motored + throttle * (p_WOT - p_motored)`` exactly (reconstruction section 5, "throttle
blending"; the single-zone model is linear in charge and heat). The mean brake torque at throttle
theta is therefore ``T_motored + theta * (T_full_load - T_motored)`` with ``T_motored`` the
(negative) motoring torque.

Two evaluation paths:

* a NumPy reference (:func:`engine_torque_reference`, :func:`mean_brake_torque`,
  :func:`engine_order_torques`) that evaluates the model at the exact angles;
* a compiled kernel for the time-domain right-hand side: :func:`build_engine_tables` precomputes
  the gas and gas-load friction torque of each crank section over a 720 deg x speed x load grid and
  the kinematic shape functions; :func:`engine_torque` (numba, ``cache=True``) interpolates them
  without allocating.

References
----------
Heywood, J. B. (1988). *Internal Combustion Engine Fundamentals*. McGraw-Hill. Section 2.2
(crank-slider geometry, eq. 2.3-2.6), section 9.2.2 (Wiebe function, eq. 9.23), section 10.3
(single-zone first-law heat release, eq. 10.8), section 13.6 (engine friction, FMEP levels).
Rezeka, S. F., Henein, N. A. (1984). A new approach to evaluate instantaneous friction and its
components in internal combustion engines. SAE Technical Paper 840179.
Paper (``../shared/reference/paper.txt``): "Nonlinear modeling of heavy-duty vehicle powertrain
system", "Transient model of engine excitation"; Appendix 1.
Reconstruction (``../shared/reference/model-reconstruction.md``): sections 1.2, 5 and 6.
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass
from functools import lru_cache
from pathlib import Path
from typing import NamedTuple

import numpy as np
from numba import njit

from torsion.errors import TorsionError

_RPM = math.pi / 30.0  # rad/s per rpm
_DEG = math.pi / 180.0  # rad per deg
_CYCLE = 4.0 * math.pi  # one four-stroke cycle [rad]
_GAS_CONSTANT_AIR = 287.0  # specific gas constant of air [J/(kg K)]

# Full-load brake torque of an 11 L heavy-duty diesel (Euro VI class, e.g. 2100 Nm / 325 kW
# ratings): smoke-limited low-speed torque while the turbocharger builds boost (turbo lag region
# below 1000 rpm), a 2100 Nm plateau at 1000-1400 rpm, constant power ~325 kW towards 1900 rpm
# rated speed, then the droop to the governor. Reconstruction section 5 "realistic ranges".
# fmt: off
_FULL_LOAD_RPM = (600, 700, 800, 900, 1000, 1100, 1200, 1300, 1400, 1500, 1600, 1700, 1800,
                  1900, 2000, 2100)
_FULL_LOAD_NM = (1050, 1300, 1550, 1850, 2100, 2100, 2100, 2100, 2100, 2040, 1960, 1860, 1750,
                 1640, 1500, 1250)
# fmt: on


def _rad_s(rpm_values):
    return tuple(float(v) * _RPM for v in rpm_values)


@dataclass(frozen=True)
class EngineParameters:
    """Parameters of the engine excitation model, SI units (angles in rad, speeds in rad/s).

    Defaults are the study's engine (paper Appendix 1 rows 15-18) completed with the
    reconstruction's section 5/6 values; values marked *assumed* are not in the study.

    Parameters
    ----------
    crank_radius_m : float
        Crank radius r [m], 0.0775 (stroke 155 mm). Paper Appendix 1 row 15.
    conrod_length_m : float
        Connecting-rod length l [m], 0.2698 (lambda = r/l = 0.2873). Row 16.
    bore_m : float
        Cylinder bore D [m], 0.123 (A_p = 0.011882 m^2, V_D = 11.05 L). Row 17.
    reciprocating_mass_kg : float
        Reciprocating mass per cylinder m_rec [kg], 5.3 (piston, pin, rings, small end). Row 18.
    cylinders : int
        Number of cylinders, 6.
    firing_order : tuple of int
        Firing order, (1, 5, 3, 6, 2, 4); equal firing intervals of 720/cylinders deg.
    cylinders_front : int
        Cylinders 1..cylinders_front act on the front crank inertia J1, the others on the rear
        section J2; 3 (reconstruction section 1.2).
    compression_ratio : float
        Geometric compression ratio epsilon [-], 17.5 (reconstruction section 5; assumed).
    wiebe_a : float
        Wiebe efficiency parameter a [-], 6.9 (99.9 % burned at the end of the duration).
    wiebe_m : float
        Wiebe form factor m [-], 1.2.
    combustion_start : float
        Start of combustion [rad ATDC], -6 deg.
    combustion_duration : float
        Wiebe combustion duration [rad], 55 deg.
    polytropic_exponent : float
        Ratio of specific heats / polytropic exponent gamma of the single-zone model [-], 1.33.
    intake_valve_closing : float
        Intake valve closing, start of the closed cycle [rad ATDC], -160 deg.
    exhaust_valve_opening : float
        Exhaust valve opening, end of the closed cycle [rad ATDC], +130 deg.
    blowdown_duration : float
        Crank angle over which the pressure falls from its EVO value to the exhaust pressure
        (half-cosine blend) [rad], 60 deg (assumed).
    exhaust_pressure_ratio : float
        Exhaust-manifold over intake-manifold pressure during the exhaust stroke [-], 1.0
        (assumed: a turbocharged HD diesel near peak torque; pumping work neglected).
    motored_intake_pressure_pa : float
        Intake pressure at throttle 0 and lowest WOT boost [Pa abs], 1.0e5 (assumed).
    crankcase_pressure_pa : float
        Pressure under the piston p_cc [Pa abs], 1.0e5 (assumed).
    intake_temperature_k : float
        Charge temperature at IVC used to compute the trapped air mass [K], 330 (assumed).
    air_fuel_ratio : float
        Apparent air-fuel ratio of the full-load calibration [-], 26 (assumed). With the
        heating value it fixes the heat release per unit of trapped charge, so that the boost
        pressure is the load knob (reconstruction section 5). "Apparent": the single-zone model
        has no wall heat transfer, so the heat release is the net (apparent) one.
    fuel_heating_value_j_kg : float
        Lower heating value of the fuel [J/kg], 42.7e6 (diesel, Heywood appendix D).
    full_load_speed : tuple of float
        Speeds of the full-load curve [rad/s], 600..2100 rpm.
    full_load_torque : tuple of float
        Full-load mean brake torque at those speeds [N m], 1050..2100 (peak 1000-1400 rpm)..1250.
        Outside the speed range the end values are held.
    boost_speed, boost_pressure : tuple of float
        Optional full-load boost schedule: speeds [rad/s] and intake pressures [Pa abs]. Empty
        (default): the boost is calibrated from the full-load curve at the fixed air-fuel ratio.
        Given: the boost follows the schedule and the fuel is calibrated instead.
    friction_ring_viscous : float
        Ring-pack hydrodynamic coefficient c_rv of F = c_rv sqrt(|U_p|) [N (s/m)^0.5], 30.
    friction_ring_mixed : float
        Ring mixed-lubrication coefficient c_rm of F = c_rm (p - p_cc + p_e)(1 - |sin phi|)
        [m^2] (friction coefficient x gas-loaded ring face area), 3.0e-4.
    friction_ring_elastic_pressure : float
        Ring elastic (tension) pressure p_e [Pa], 0.3e6.
    friction_skirt_viscous : float
        Piston-skirt hydrodynamic coefficient c_ps of F = c_ps U_p [N s/m], 6.8.
    friction_bearing_viscous : float
        Main and big-end journal bearings, T = c_b omega [N m s/rad] (whole engine), 0.25.
    friction_valve_train : float
        Valve-train (cam/follower mixed lubrication) torque [N m] (whole engine), 15.
    friction_auxiliary : float
        Auxiliaries (oil, coolant, fuel pumps) constant torque [N m] (whole engine), 20.
    friction_auxiliary_viscous : float
        Auxiliaries torque per speed [N m s/rad] (whole engine), 0.08.
    friction_speed_scale : float
        Speed scale omega_s of the sign regularisation tanh(omega/omega_s) [rad/s], 1.0.
    creep_speed : float
        Low-idle (creep) speed held by the idle governor [rad/s], 650 rpm.
    governor_droop : float
        Speed span below the creep speed over which the idle governor's load rises from 0 to 1
        [rad/s], 50 rpm (see :func:`idle_governor_load`).

    Notes
    -----
    The friction coefficients keep the component structure of Rezeka & Henein (1984): ring
    viscous (sqrt(mu U W) law), ring mixed lubrication loaded by the gas pressure and active near
    the dead centres (1 - |sin phi|), piston-skirt viscous shear, hydrodynamic journal bearings,
    valve train and auxiliaries. Their values are lumped coefficients for this bore and stroke,
    sized from Petroff and Furuhama estimates with hot oil (mu ~ 10 mPa s) and then chosen so
    that FMEP is 1.1 bar motored at 650 rpm rising to 2.0 bar at 2000 rpm, and 1.3-2.3 bar
    (114-200 N m) at full load over 650-2000 rpm: the heavy-duty diesel range of Heywood
    section 13.6 and the reconstruction's default of 1.5-2.5 bar (130-220 N m). They are not the
    single-cylinder values of the 1984 paper, which were not available here.
    """

    crank_radius_m: float = 0.0775
    conrod_length_m: float = 0.2698
    bore_m: float = 0.123
    reciprocating_mass_kg: float = 5.3
    cylinders: int = 6
    firing_order: tuple = (1, 5, 3, 6, 2, 4)
    cylinders_front: int = 3
    compression_ratio: float = 17.5
    wiebe_a: float = 6.9
    wiebe_m: float = 1.2
    combustion_start: float = -6.0 * _DEG
    combustion_duration: float = 55.0 * _DEG
    polytropic_exponent: float = 1.33
    intake_valve_closing: float = -160.0 * _DEG
    exhaust_valve_opening: float = 130.0 * _DEG
    blowdown_duration: float = 60.0 * _DEG
    exhaust_pressure_ratio: float = 1.0
    motored_intake_pressure_pa: float = 1.0e5
    crankcase_pressure_pa: float = 1.0e5
    intake_temperature_k: float = 330.0
    air_fuel_ratio: float = 26.0
    fuel_heating_value_j_kg: float = 42.7e6
    full_load_speed: tuple = _rad_s(_FULL_LOAD_RPM)
    full_load_torque: tuple = tuple(float(v) for v in _FULL_LOAD_NM)
    boost_speed: tuple = ()
    boost_pressure: tuple = ()
    friction_ring_viscous: float = 30.0
    friction_ring_mixed: float = 3.0e-4
    friction_ring_elastic_pressure: float = 0.3e6
    friction_skirt_viscous: float = 6.8
    friction_bearing_viscous: float = 0.25
    friction_valve_train: float = 15.0
    friction_auxiliary: float = 20.0
    friction_auxiliary_viscous: float = 0.08
    friction_speed_scale: float = 1.0
    creep_speed: float = 650.0 * _RPM
    governor_droop: float = 50.0 * _RPM

    def __post_init__(self):
        order = tuple(int(c) for c in self.firing_order)
        if sorted(order) != list(range(1, self.cylinders + 1)):
            raise ValueError(
                f"engine.firing_order {order} must list every cylinder 1..{self.cylinders} once"
            )
        if not 0 <= self.cylinders_front <= self.cylinders:
            raise ValueError(
                f"engine.cylinders_front = {self.cylinders_front} must be in 0..{self.cylinders}"
            )
        if len(self.full_load_speed) != len(self.full_load_torque) or not self.full_load_speed:
            raise ValueError(
                "engine.full_load_speed and engine.full_load_torque must be non-empty and of equal "
                f"length (found {len(self.full_load_speed)} and {len(self.full_load_torque)})"
            )
        if np.any(np.diff(self.full_load_speed) <= 0):
            raise ValueError("engine.full_load_speed must be strictly increasing")
        if len(self.boost_speed) != len(self.boost_pressure):
            raise ValueError("engine.boost_speed and engine.boost_pressure must be of equal length")
        if self.exhaust_valve_opening + self.blowdown_duration > 2.0 * math.pi:
            raise ValueError("exhaust_valve_opening + blowdown_duration must end before 360 deg")
        if not self.intake_valve_closing < self.combustion_start < self.exhaust_valve_opening:
            raise ValueError("expected intake_valve_closing < combustion_start < EVO")

    @classmethod
    def from_params(cls, params) -> EngineParameters:
        """Engine parameters from a parameter set offering ``params.get(key, default)`` (SI).

        Keys (SI values; a missing key keeps the default of :class:`EngineParameters`):

        ====================================  ===========  ==================================
        key                                   unit         field
        ====================================  ===========  ==================================
        engine.crank_radius                   m            crank_radius_m
        engine.conrod_length                  m            conrod_length_m
        engine.bore                           m            bore_m
        engine.reciprocating_mass             kg           reciprocating_mass_kg
        engine.cylinders                      -            cylinders
        engine.firing_order                   - (array)    firing_order
        engine.cylinders_front                -            cylinders_front
        engine.compression_ratio              -            compression_ratio
        engine.wiebe_a                        -            wiebe_a
        engine.wiebe_m                        -            wiebe_m
        engine.combustion_start               rad ATDC     combustion_start
        engine.combustion_duration            rad          combustion_duration
        engine.polytropic_exponent            -            polytropic_exponent
        engine.intake_valve_closing           rad ATDC     intake_valve_closing
        engine.exhaust_valve_opening          rad ATDC     exhaust_valve_opening
        engine.blowdown_duration              rad          blowdown_duration
        engine.exhaust_pressure_ratio         -            exhaust_pressure_ratio
        engine.motored_intake_pressure        Pa           motored_intake_pressure_pa
        engine.crankcase_pressure             Pa           crankcase_pressure_pa
        engine.intake_temperature             K            intake_temperature_k
        engine.air_fuel_ratio                 -            air_fuel_ratio
        engine.fuel_heating_value             J/kg         fuel_heating_value_j_kg
        engine.full_load_speed                rad/s arr.   full_load_speed
        engine.full_load_torque               N m array    full_load_torque
        engine.boost_speed                    rad/s arr.   boost_speed (optional)
        engine.boost_pressure                 Pa array     boost_pressure (optional)
        engine.friction_ring_viscous          N s^.5/m^.5  friction_ring_viscous
        engine.friction_ring_mixed            m^2          friction_ring_mixed
        engine.friction_ring_elastic_pressure Pa           friction_ring_elastic_pressure
        engine.friction_skirt_viscous         N s/m        friction_skirt_viscous
        engine.friction_bearing_viscous       N m s/rad    friction_bearing_viscous
        engine.friction_valve_train           N m          friction_valve_train
        engine.friction_auxiliary             N m          friction_auxiliary
        engine.friction_auxiliary_viscous     N m s/rad    friction_auxiliary_viscous
        engine.friction_speed_scale           rad/s        friction_speed_scale
        engine.creep_speed                    rad/s        creep_speed
        engine.governor_droop                 rad/s        governor_droop
        ====================================  ===========  ==================================
        """
        d = cls()
        keys = {
            "crank_radius_m": "engine.crank_radius",
            "conrod_length_m": "engine.conrod_length",
            "bore_m": "engine.bore",
            "reciprocating_mass_kg": "engine.reciprocating_mass",
            "compression_ratio": "engine.compression_ratio",
            "wiebe_a": "engine.wiebe_a",
            "wiebe_m": "engine.wiebe_m",
            "combustion_start": "engine.combustion_start",
            "combustion_duration": "engine.combustion_duration",
            "polytropic_exponent": "engine.polytropic_exponent",
            "intake_valve_closing": "engine.intake_valve_closing",
            "exhaust_valve_opening": "engine.exhaust_valve_opening",
            "blowdown_duration": "engine.blowdown_duration",
            "exhaust_pressure_ratio": "engine.exhaust_pressure_ratio",
            "motored_intake_pressure_pa": "engine.motored_intake_pressure",
            "crankcase_pressure_pa": "engine.crankcase_pressure",
            "intake_temperature_k": "engine.intake_temperature",
            "air_fuel_ratio": "engine.air_fuel_ratio",
            "fuel_heating_value_j_kg": "engine.fuel_heating_value",
            "friction_ring_viscous": "engine.friction_ring_viscous",
            "friction_ring_mixed": "engine.friction_ring_mixed",
            "friction_ring_elastic_pressure": "engine.friction_ring_elastic_pressure",
            "friction_skirt_viscous": "engine.friction_skirt_viscous",
            "friction_bearing_viscous": "engine.friction_bearing_viscous",
            "friction_valve_train": "engine.friction_valve_train",
            "friction_auxiliary": "engine.friction_auxiliary",
            "friction_auxiliary_viscous": "engine.friction_auxiliary_viscous",
            "friction_speed_scale": "engine.friction_speed_scale",
            "creep_speed": "engine.creep_speed",
            "governor_droop": "engine.governor_droop",
        }
        values = {}
        for field_name, key in keys.items():
            values[field_name] = float(params.get(key, getattr(d, field_name)))
        for field_name, key in (
            ("cylinders", "engine.cylinders"),
            ("cylinders_front", "engine.cylinders_front"),
        ):
            value = float(params.get(key, getattr(d, field_name)))
            if value != round(value):
                raise ValueError(f"{key} must be a whole number, found {value}")
            values[field_name] = round(value)
        order = np.atleast_1d(np.asarray(params.get("engine.firing_order", d.firing_order)))
        if np.any(order != np.round(order)):
            raise ValueError(f"engine.firing_order must hold cylinder numbers, found {order}")
        values["firing_order"] = tuple(round(c) for c in order)
        for field_name, key in (
            ("full_load_speed", "engine.full_load_speed"),
            ("full_load_torque", "engine.full_load_torque"),
            ("boost_speed", "engine.boost_speed"),
            ("boost_pressure", "engine.boost_pressure"),
        ):
            array = np.atleast_1d(np.asarray(params.get(key, getattr(d, field_name)), float))
            values[field_name] = tuple(float(v) for v in array.ravel())
        return cls(**values)

    # Derived geometry -------------------------------------------------------------------------
    @property
    def piston_area_m2(self) -> float:
        """Piston crown area A_p = pi D^2 / 4 [m^2]."""
        return math.pi * self.bore_m**2 / 4.0

    @property
    def displacement_m3(self) -> float:
        """Swept volume of one cylinder V_d = A_p 2 r [m^3]."""
        return self.piston_area_m2 * 2.0 * self.crank_radius_m

    @property
    def total_displacement_m3(self) -> float:
        """Engine displacement V_D = cylinders V_d [m^3] (11.05 L for the study's engine)."""
        return self.cylinders * self.displacement_m3

    @property
    def clearance_volume_m3(self) -> float:
        """Clearance volume V_c = V_d / (epsilon - 1) [m^3]."""
        return self.displacement_m3 / (self.compression_ratio - 1.0)


# ---------------------------------------------------------------------------------------------
# Crank-slider kinematics (Heywood 1988, section 2.2, eq. 2.3)
# ---------------------------------------------------------------------------------------------
def piston_displacement(crank_angle, crank_radius_m, conrod_length_m):
    """Piston displacement from TDC, x(phi) = r(1 - cos phi) + l(1 - sqrt(1 - lambda^2 sin^2 phi)).

    Parameters
    ----------
    crank_angle : array_like
        Crank angle of the cylinder from its TDC, phi [rad].
    crank_radius_m : float
        Crank radius r [m].
    conrod_length_m : float
        Connecting-rod length l [m].

    Returns
    -------
    numpy.ndarray
        Displacement x [m] (0 at TDC, 2 r at BDC).

    References
    ----------
    Heywood (1988), eq. 2.3 (s = a cos(theta) + sqrt(l^2 - a^2 sin^2 theta), x = l + a - s);
    reconstruction section 5.
    """
    phi = np.asarray(crank_angle, dtype=float)
    lam = crank_radius_m / conrod_length_m
    root = np.sqrt(1.0 - (lam * np.sin(phi)) ** 2)
    return crank_radius_m * (1.0 - np.cos(phi)) + conrod_length_m * (1.0 - root)


def piston_velocity_factor(crank_angle, crank_radius_m, conrod_length_m):
    """Kinematic velocity factor dx/dphi = r[sin phi + lambda sin phi cos phi / sqrt(1 - lambda^2 sin^2 phi)].

    The piston velocity is U_p = omega dx/dphi; dx/dphi is also the lever arm of the gas force
    about the crank axis (virtual work), so a force F along the bore gives the torque F dx/dphi.

    Parameters
    ----------
    crank_angle : array_like
        Crank angle phi [rad].
    crank_radius_m, conrod_length_m : float
        Crank radius r and con-rod length l [m].

    Returns
    -------
    numpy.ndarray
        dx/dphi [m/rad].

    References
    ----------
    Heywood (1988), eq. 2.6 (derivative of eq. 2.3); reconstruction section 5.
    """  # noqa: E501
    phi = np.asarray(crank_angle, dtype=float)
    lam = crank_radius_m / conrod_length_m
    s, c = np.sin(phi), np.cos(phi)
    root = np.sqrt(1.0 - (lam * s) ** 2)
    return crank_radius_m * (s + lam * s * c / root)


def piston_acceleration_factor(crank_angle, crank_radius_m, conrod_length_m):
    """Kinematic acceleration factor d2x/dphi2 of the crank slider.

    d2x/dphi2 = r[cos phi + lambda cos 2phi / R + lambda^3 sin^2 phi cos^2 phi / R^3], with
    R = sqrt(1 - lambda^2 sin^2 phi). Piston acceleration a_p = omega^2 x'' + alpha x'.

    Parameters
    ----------
    crank_angle : array_like
        Crank angle phi [rad].
    crank_radius_m, conrod_length_m : float
        Crank radius r and con-rod length l [m].

    Returns
    -------
    numpy.ndarray
        d2x/dphi2 [m/rad^2].

    References
    ----------
    Derivative of Heywood (1988) eq. 2.6; reconstruction section 5.
    """
    phi = np.asarray(crank_angle, dtype=float)
    lam = crank_radius_m / conrod_length_m
    s, c = np.sin(phi), np.cos(phi)
    root = np.sqrt(1.0 - (lam * s) ** 2)
    return crank_radius_m * (c + lam * np.cos(2.0 * phi) / root + lam**3 * (s * c) ** 2 / root**3)


def cylinder_volume(crank_angle, engine: EngineParameters):
    """Cylinder volume V(phi) = V_c + A_p x(phi) [m^3].

    Parameters
    ----------
    crank_angle : array_like
        Crank angle from TDC, phi [rad].
    engine : EngineParameters
        Geometry (bore, crank radius, con-rod, compression ratio).

    References
    ----------
    Heywood (1988), eq. 2.4.
    """
    x = piston_displacement(crank_angle, engine.crank_radius_m, engine.conrod_length_m)
    return engine.clearance_volume_m3 + engine.piston_area_m2 * x


def wrap_cycle_angle(crank_angle):
    """Wrap crank angles to one four-stroke cycle, [-2 pi, 2 pi) rad (-360..360 deg ATDC)."""
    phi = np.asarray(crank_angle, dtype=float)
    return np.mod(phi + 2.0 * math.pi, _CYCLE) - 2.0 * math.pi


def cylinder_phases(engine: EngineParameters) -> np.ndarray:
    """Firing delay psi_i of each cylinder (index i = cylinder number - 1) [rad].

    Cylinders fire at equal intervals of 4 pi / cylinders in firing order: with 1-5-3-6-2-4,
    psi = 0, 480, 240, 600, 120, 360 deg for cylinders 1..6. The cylinder-local angle is
    phi_i = theta - psi_i.
    """
    phases = np.empty(engine.cylinders)
    interval = _CYCLE / engine.cylinders
    for position, cylinder in enumerate(engine.firing_order):
        phases[cylinder - 1] = position * interval
    return phases


def front_cylinder_mask(engine: EngineParameters) -> np.ndarray:
    """Boolean mask of the cylinders acting on the front crank inertia J1 (cylinders 1..n_front)."""
    return np.arange(1, engine.cylinders + 1) <= engine.cylinders_front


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


# ---------------------------------------------------------------------------------------------
# Torques of one cylinder
# ---------------------------------------------------------------------------------------------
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


def reciprocating_inertia_torque(crank_angle, omega_rad_s, alpha_rad_s2, engine: EngineParameters):
    """Inertia torque of one cylinder's reciprocating mass T_j = -m_rec (omega^2 x'' + alpha x') x' [N m].

    It equals -d/dt(J_rec omega)/... in Lagrange form, -J_rec(phi) alpha - (1/2) dJ_rec/dphi
    omega^2 with J_rec = m_rec x'^2, so it is energy-consistent. Summed over six cylinders at
    120 deg crank spacing, orders 1, 2, 4, 5 cancel and the 3rd order is 0.0425 omega^2 N m for
    the study's engine (reconstruction section 5).

    Parameters
    ----------
    crank_angle : array_like
        Cylinder-local crank angle phi [rad].
    omega_rad_s : array_like
        Crank angular speed omega [rad/s].
    alpha_rad_s2 : array_like
        Crank angular acceleration alpha [rad/s^2].
    engine : EngineParameters
        Crank radius, con-rod length, reciprocating mass.

    References
    ----------
    Reconstruction section 5 (T_j,i); Heywood (1988), section 2.2.
    """  # noqa: E501
    r, l_rod = engine.crank_radius_m, engine.conrod_length_m
    x1 = piston_velocity_factor(crank_angle, r, l_rod)
    x2 = piston_acceleration_factor(crank_angle, r, l_rod)
    omega = np.asarray(omega_rad_s, dtype=float)
    return -engine.reciprocating_mass_kg * (omega**2 * x2 + np.asarray(alpha_rad_s2) * x1) * x1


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


# ---------------------------------------------------------------------------------------------
# User-supplied pressure table
# ---------------------------------------------------------------------------------------------
class PressureTableError(TorsionError, ValueError):
    """A pressure-table CSV that cannot be read; the message names file, line and column."""


@dataclass(frozen=True, eq=False)
class PressureTable:
    """Cylinder pressure vs crank angle on a (load, speed) grid, SI.

    Attributes
    ----------
    crank_angle : numpy.ndarray
        Cylinder-local crank angles [rad ATDC firing], strictly increasing, covering 720 deg.
    speed : numpy.ndarray
        Engine speeds [rad/s], increasing.
    load : numpy.ndarray
        Loads as fractions [-] (0 motored, 1 full load), increasing; the throttle is the load.
    pressure : numpy.ndarray
        Absolute cylinder pressure [Pa], shape (load, speed, angle).
    source : str
        File the table was read from.
    """

    crank_angle: np.ndarray
    speed: np.ndarray
    load: np.ndarray
    pressure: np.ndarray
    source: str = ""


_PRESSURE_UNITS = {"pa": 1.0, "kpa": 1.0e3, "bar": 1.0e5, "mpa": 1.0e6}
_NUMBER_TEXT = r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?"
_ANGLE_HEADER = re.compile(r"^crank[ _]angle\s*\[deg\]$", re.IGNORECASE)
_PRESSURE_HEADER = re.compile(
    rf"^p\s*\[(?P<unit>pa|kpa|bar|mpa)\]\s*@\s*(?P<speed>{_NUMBER_TEXT})\s*rpm\s+"
    rf"(?P<load>{_NUMBER_TEXT})\s*%$",
    re.IGNORECASE,
)


def load_pressure_table(csv_path) -> PressureTable:
    """Read a cylinder-pressure table (pressure vs crank angle per speed and load) from CSV.

    Layout (comma-separated, UTF-8; blank lines and lines starting with ``#`` are ignored)::

        # measured on the test bench, 2024-05-03
        crank angle [deg],p [bar] @ 1000 rpm 0 %,p [bar] @ 1000 rpm 100 %,p [bar] @ 1400 rpm 0 %,...
        -360,1.02,2.31,1.01,...
        -359.5,1.02,2.31,1.01,...
        ...
        359.5,1.03,2.40,1.02,...

    * The header's first cell is ``crank angle [deg]``: the cylinder-local crank angle from firing
      TDC (negative before TDC); the values may start anywhere (-360 or 0 are usual), must be
      strictly increasing and cover one 720 deg cycle (the gap from the last angle to the first
      + 720 deg must not exceed the largest step), and are taken as periodic.
    * Every other header cell is ``p [UNIT] @ SPEED rpm LOAD %`` with UNIT one of Pa, kPa, bar, MPa
      (absolute pressure). The (speed, load) pairs must form a full grid: every load at every
      speed, each exactly once. Include 0 % (motored) and 100 % (full load): the throttle is the
      load fraction and is clamped to the loads of the table, speeds to its speed range.
    * Every data row has one number per header cell; pressures finite and > 0.

    Parameters
    ----------
    csv_path : str or path-like
        The CSV file.

    Returns
    -------
    PressureTable
        Angles [rad], speeds [rad/s], loads [-], pressures [Pa].

    Raises
    ------
    PressureTableError
        Naming the file, the line (1-based) and the column (1-based and its header) of the first
        problem, what was expected and what was found.
    """
    path = Path(csv_path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as error:
        raise PressureTableError(f"{path}: cannot read the pressure table ({error})") from error
    except UnicodeDecodeError as error:
        raise PressureTableError(f"{path}: not a UTF-8 text file ({error})") from error

    def fail(line_no, message):
        raise PressureTableError(f"{path}, line {line_no}: {message}")

    header = None
    header_line = 0
    columns = []  # (speed_rpm, load_pct, factor)
    angles, rows = [], []
    for line_no, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        cells = [cell.strip() for cell in next(csv.reader([line]))]
        if header is None:
            header, header_line = cells, line_no
            if not _ANGLE_HEADER.match(cells[0]):
                fail(
                    line_no,
                    f"column 1: expected the header 'crank angle [deg]', found {cells[0]!r}",
                )
            if len(cells) < 2:
                fail(line_no, "expected at least one pressure column 'p [bar] @ 1000 rpm 100 %'")
            seen = {}
            for col, cell in enumerate(cells[1:], start=2):
                match = _PRESSURE_HEADER.match(cell)
                if not match:
                    fail(
                        line_no,
                        f"column {col}: expected a header like "
                        f"'p [bar] @ 1000 rpm 100 %', found {cell!r}",
                    )
                key = (float(match["speed"]), float(match["load"]))
                if key in seen:
                    fail(
                        line_no,
                        f"column {col} ({cell!r}) repeats the operating point of "
                        f"column {seen[key]}",
                    )
                seen[key] = col
                if key[0] <= 0:
                    fail(line_no, f"column {col} ({cell!r}): the speed must be > 0 rpm")
                columns.append((key[0], key[1], _PRESSURE_UNITS[match["unit"].lower()]))
            continue
        if len(cells) != len(header):
            fail(
                line_no,
                f"expected {len(header)} cells like the header (line {header_line}), "
                f"found {len(cells)}",
            )
        values = []
        for col, cell in enumerate(cells, start=1):
            try:
                value = float(cell)
            except ValueError:
                fail(
                    line_no,
                    f"column {col} ({header[col - 1]!r}): expected a number, found {cell!r}",
                )
            if not math.isfinite(value):
                fail(
                    line_no,
                    f"column {col} ({header[col - 1]!r}): expected a finite number, found {cell!r}",
                )
            if col > 1 and value <= 0:
                fail(
                    line_no,
                    f"column {col} ({header[col - 1]!r}): expected an absolute "
                    f"pressure > 0, found {cell!r}",
                )
            values.append(value)
        if angles and values[0] <= angles[-1][1]:
            fail(
                line_no,
                f"column 1 ('crank angle [deg]'): angles must increase strictly, found "
                f"{cells[0]} after {angles[-1][1]:g} (line {angles[-1][0]})",
            )
        angles.append((line_no, values[0]))
        rows.append(values[1:])
    if header is None:
        raise PressureTableError(f"{path}: empty file, expected a header 'crank angle [deg],...'")
    if len(rows) < 3:
        raise PressureTableError(
            f"{path}: expected at least 3 data rows after the header "
            f"(line {header_line}), found {len(rows)}"
        )
    angle_deg = np.array([a for _, a in angles])
    steps = np.diff(angle_deg)
    gap = angle_deg[0] + 720.0 - angle_deg[-1]
    if gap <= 0:
        fail(
            angles[-1][0],
            f"column 1: the angles span {angle_deg[-1] - angle_deg[0]:g} deg from "
            f"line {angles[0][0]}; one cycle is less than 720 deg",
        )
    if gap > steps.max() * (1.0 + 1e-9) + 1e-9:
        fail(
            angles[-1][0],
            f"column 1: the angles cover {angle_deg[-1] - angle_deg[0]:g} deg "
            f"(from {angle_deg[0]:g}); a full 720 deg cycle is needed (gap "
            f"{gap:g} deg exceeds the largest step {steps.max():g} deg)",
        )
    speeds = sorted({c[0] for c in columns})
    loads = sorted({c[1] for c in columns})
    index = {(c[0], c[1]): i for i, c in enumerate(columns)}
    data = np.array(rows)
    pressure = np.empty((len(loads), len(speeds), len(angle_deg)))
    for li, load in enumerate(loads):
        for si, speed in enumerate(speeds):
            if (speed, load) not in index:
                fail(
                    header_line,
                    f"the (speed, load) grid is incomplete: no column for "
                    f"{speed:g} rpm {load:g} %; every load is needed at every speed",
                )
            i = index[(speed, load)]
            pressure[li, si] = data[:, i] * columns[i][2]
    return PressureTable(
        crank_angle=angle_deg * _DEG,
        speed=np.array(speeds) * _RPM,
        load=np.array(loads) / 100.0,
        pressure=pressure,
        source=str(path),
    )


def _bracket_numpy(grid, x):
    """Lower index and fraction of x in an increasing grid, x clamped to the grid (vectorised)."""
    grid = np.asarray(grid, dtype=float)
    x = np.clip(np.asarray(x, dtype=float), grid[0], grid[-1])
    if grid.size == 1:
        return np.zeros(x.shape, int), np.zeros(x.shape)
    i = np.clip(np.searchsorted(grid, x, side="right") - 1, 0, grid.size - 2)
    return i, (x - grid[i]) / (grid[i + 1] - grid[i])


def table_pressure(crank_angle, speed_rad_s, throttle, table: PressureTable):
    """Pressure from a :class:`PressureTable`, linear in load and speed, periodic-linear in angle.

    Parameters
    ----------
    crank_angle : array_like
        Cylinder-local crank angle [rad]; broadcast with speed and throttle.
    speed_rad_s : array_like
        Engine speed [rad/s], clamped to the table's speeds.
    throttle : array_like
        Load fraction [-], clamped to the table's loads.

    Returns
    -------
    numpy.ndarray
        Pressure [Pa abs].
    """
    phi, omega, load = np.broadcast_arrays(
        np.asarray(crank_angle, float), np.asarray(speed_rad_s, float), np.asarray(throttle, float)
    )
    a0 = table.crank_angle[0]
    # Periodic linear interpolation in angle on each (load, speed) trace.
    grid = np.concatenate((table.crank_angle, [a0 + _CYCLE]))
    traces = np.concatenate((table.pressure, table.pressure[..., :1]), axis=-1)
    u = np.mod(phi - a0, _CYCLE) + a0
    ia = np.clip(np.searchsorted(grid, u, side="right") - 1, 0, grid.size - 2)
    fa = (u - grid[ia]) / (grid[ia + 1] - grid[ia])
    il, fl = _bracket_numpy(table.load, load)
    is_, fs = _bracket_numpy(table.speed, omega)
    nl, ns = table.load.size, table.speed.size
    result = np.zeros(phi.shape)
    for dl, wl in ((0, 1.0 - fl), (1, fl)):
        li = np.minimum(il + dl, nl - 1)
        for ds, ws in ((0, 1.0 - fs), (1, fs)):
            si = np.minimum(is_ + ds, ns - 1)
            trace = traces[li, si, ia] * (1.0 - fa) + traces[li, si, ia + 1] * fa
            result += wl * ws * trace
    return result


# ---------------------------------------------------------------------------------------------
# Engine torque on the two crank sections (NumPy reference)
# ---------------------------------------------------------------------------------------------
def _cylinder_pressures(phi, speed, throttle, engine, pressure_table):
    """Pressures at cylinder-local angles phi (..., cylinders), speed/throttle shaped (...)."""
    if pressure_table is None:
        p_int, heat = operating_charge(speed, throttle, engine)
        return cylinder_pressure(phi, p_int[..., None], heat[..., None], engine)
    return table_pressure(
        phi, np.asarray(speed)[..., None], np.asarray(throttle)[..., None], pressure_table
    )


def engine_torque_components(
    theta_rad, omega_rad_s, alpha_rad_s2, throttle, engine: EngineParameters, pressure_table=None
):
    """Gas, reciprocating-inertia and friction torque on the front and rear crank sections (NumPy).

    Parameters
    ----------
    theta_rad : array_like
        Crank angle of cylinder 1 from its firing TDC [rad].
    omega_rad_s, alpha_rad_s2 : array_like
        Crank speed [rad/s] and acceleration [rad/s^2], broadcast with theta.
    throttle : array_like
        Throttle / load fraction [-] (0 motored, 1 full load).
    engine : EngineParameters
        Engine model.
    pressure_table : PressureTable, optional
        Use this measured pressure instead of the Wiebe model.

    Returns
    -------
    dict
        ``gas``, ``inertia``, ``friction``: each a (front, rear) pair of arrays [N m]. The crank
        friction (bearings, valve train, auxiliaries) is split by the cylinder count of each
        section.
    """
    theta, omega, alpha, thr = np.broadcast_arrays(
        *(np.asarray(v, dtype=float) for v in (theta_rad, omega_rad_s, alpha_rad_s2, throttle))
    )
    phi = wrap_cycle_angle(theta[..., None] - cylinder_phases(engine))
    pressure = _cylinder_pressures(phi, omega, thr, engine, pressure_table)
    gas = gas_torque(phi, pressure, engine)
    inertia = reciprocating_inertia_torque(phi, omega[..., None], alpha[..., None], engine)
    friction = piston_friction_torque(phi, omega[..., None], pressure, engine)
    front = front_cylinder_mask(engine)
    share = engine.cylinders_front / engine.cylinders
    crank = crank_friction_torque(omega, engine)
    return {
        "gas": (gas[..., front].sum(-1), gas[..., ~front].sum(-1)),
        "inertia": (inertia[..., front].sum(-1), inertia[..., ~front].sum(-1)),
        "friction": (
            friction[..., front].sum(-1) + share * crank,
            friction[..., ~front].sum(-1) + (1.0 - share) * crank,
        ),
    }


def engine_torque_reference(
    theta_rad, omega_rad_s, alpha_rad_s2, throttle, engine: EngineParameters, pressure_table=None
):
    """Total engine torque on the front (J1) and rear (J2) crank sections, NumPy reference [N m].

    T_section = sum over its cylinders of (T_gas + T_inertia + T_piston friction) + its share of
    the crank friction (reconstruction section 5: T_e = sum_i (T_g,i + T_j,i) - T_f). Same
    arguments as :func:`engine_torque_components`; returns ``(front, rear)``.
    """
    parts = engine_torque_components(
        theta_rad, omega_rad_s, alpha_rad_s2, throttle, engine, pressure_table
    )
    front = parts["gas"][0] + parts["inertia"][0] + parts["friction"][0]
    rear = parts["gas"][1] + parts["inertia"][1] + parts["friction"][1]
    return front, rear


def _cycle_angles(samples):
    return _CYCLE * np.arange(samples) / samples


def mean_brake_torque(
    speed_rad_s, throttle, engine: EngineParameters, pressure_table=None, samples=2880
):
    """Cycle-mean brake torque of the whole engine at steady speed [N m].

    The mean over one 720 deg cycle of the total torque (gas + inertia + friction; the inertia
    mean is zero at constant speed), evaluated on ``samples`` equally spaced crank angles.

    Parameters
    ----------
    speed_rad_s : array_like
        Engine speed [rad/s] (vectorised).
    throttle : array_like
        Throttle / load fraction [-].
    engine : EngineParameters
        Engine model.
    pressure_table : PressureTable, optional
        Measured pressure instead of the Wiebe model.
    samples : int
        Crank angles per cycle (2880 = 0.25 deg).

    Returns
    -------
    numpy.ndarray
        Mean brake torque [N m]; at throttle 1 with the Wiebe model, the full-load curve.
    """
    speed, thr = np.broadcast_arrays(np.asarray(speed_rad_s, float), np.asarray(throttle, float))
    theta = _cycle_angles(samples)
    front, rear = engine_torque_reference(
        theta, speed[..., None], 0.0, thr[..., None], engine, pressure_table
    )
    return (front + rear).mean(-1)


def engine_order_torques(
    speed_rad_s,
    throttle,
    engine: EngineParameters,
    orders=(3, 6, 9),
    pressure_table=None,
    samples=2880,
):
    """Complex engine-order harmonics of the excitation torque on each crank section (peak, N m).

    The torque (gas + reciprocating inertia; friction only as its mean, which does not enter
    the harmonics) over one cycle at steady speed (alpha = 0) is Fourier analysed in the crank
    angle of cylinder 1:

        T_section(theta) = T_mean + sum_k Re(C_k exp(i k theta)),   k = order per revolution,

    so |C_k| is the peak amplitude and arg C_k the phase relative to cylinder 1's firing TDC.
    Half orders (1.5, 4.5) are available since the cycle spans two revolutions.

    Parameters
    ----------
    speed_rad_s : array_like
        Engine speed [rad/s] (vectorised).
    throttle : array_like
        Throttle / load fraction [-].
    engine : EngineParameters
        Engine model.
    orders : sequence of float
        Engine orders (multiples of 0.5).
    pressure_table : PressureTable, optional
        Measured pressure instead of the Wiebe model.
    samples : int
        Crank angles per cycle for the FFT (2880 = 0.25 deg).

    Returns
    -------
    dict
        ``{order: (C_front, C_rear)}``, complex arrays shaped like the broadcast speed/throttle
        [N m peak].
    """
    speed, thr = np.broadcast_arrays(np.asarray(speed_rad_s, float), np.asarray(throttle, float))
    theta = _cycle_angles(samples)
    parts = engine_torque_components(
        theta, speed[..., None], 0.0, thr[..., None], engine, pressure_table
    )
    result = {}
    spectra = [
        np.fft.rfft(parts["gas"][s] + parts["inertia"][s], axis=-1) * 2.0 / samples for s in (0, 1)
    ]
    for order in orders:
        harmonic = 2.0 * float(order)
        if abs(harmonic - round(harmonic)) > 1e-9 or harmonic <= 0 or harmonic >= samples / 2:
            raise ValueError(
                f"engine order {order} must be a positive multiple of 0.5 below {samples / 4:g}"
            )
        n = round(harmonic)
        result[order] = (spectra[0][..., n], spectra[1][..., n])
    return result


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

    @property
    def kernel_args(self):
        """Arguments of :func:`engine_torque` after (theta, omega, alpha, throttle)."""
        return (
            self.angle_step,
            self.speed_grid,
            self.load_grid,
            self.gas,
            self.ring,
            self.kinematics,
            self.coefficients,
        )


def _speed_grid(engine, step_rpm):
    low, high = engine.full_load_speed[0], engine.full_load_speed[-1]
    if engine.boost_speed:
        low, high = min(low, engine.boost_speed[0]), max(high, engine.boost_speed[-1])
    uniform = np.arange(low, high + 1e-9, step_rpm * _RPM)
    grid = np.unique(np.concatenate((uniform, engine.full_load_speed, engine.boost_speed, [high])))
    keep = np.concatenate(([True], np.diff(grid) > 1e-6))
    return grid[keep]


def build_engine_tables(
    engine: EngineParameters,
    pressure_table: PressureTable | None = None,
    angle_step_deg=0.5,
    speed_step_rpm=25.0,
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

    Returns
    -------
    EngineTables
        Plain float64 arrays for :func:`engine_torque` (``tables.kernel_args``).
    """
    n_angle = round(720.0 / angle_step_deg)
    if abs(n_angle * angle_step_deg - 720.0) > 1e-9:
        raise ValueError(f"720 deg must be a multiple of angle_step_deg, got {angle_step_deg}")
    step = _CYCLE / n_angle
    theta = step * np.arange(n_angle)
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
    ring_load = np.maximum(
        pressure - engine.crankcase_pressure_pa + engine.friction_ring_elastic_pressure, 0.0
    )
    ring_cyl = engine.friction_ring_mixed * ring_load * ring_shape
    gas = np.stack((gas_cyl[..., front].sum(-1), gas_cyl[..., ~front].sum(-1)))
    ring = np.stack((ring_cyl[..., front].sum(-1), ring_cyl[..., ~front].sum(-1)))
    shapes = np.stack((x2 * x1, x1**2, np.abs(x1) ** 1.5))  # (3, angle, cylinder)
    kinematics = np.stack((shapes[..., front].sum(-1), shapes[..., ~front].sum(-1)))
    coefficients = np.array(
        [
            engine.reciprocating_mass_kg,
            engine.friction_ring_viscous,
            engine.friction_skirt_viscous,
            engine.friction_bearing_viscous + engine.friction_auxiliary_viscous,
            engine.friction_valve_train + engine.friction_auxiliary,
            engine.friction_speed_scale,
            engine.cylinders_front / engine.cylinders,
        ]
    )
    if pressure_table is None:
        p_int, heat = full_load_charge(speeds, engine)
    else:
        p_int = heat = np.full(speeds.shape, np.nan)
    peak = pressure[-1].max(axis=(-2, -1))
    return EngineTables(
        angle_step=float(step),
        speed_grid=np.ascontiguousarray(speeds, dtype=np.float64),
        load_grid=np.ascontiguousarray(loads, dtype=np.float64),
        gas=np.ascontiguousarray(gas, dtype=np.float64),
        ring=np.ascontiguousarray(ring, dtype=np.float64),
        kinematics=np.ascontiguousarray(kinematics, dtype=np.float64),
        coefficients=coefficients,
        full_load_intake_pressure=np.asarray(p_int, float),
        full_load_heat_release=np.asarray(heat, float),
        full_load_peak_pressure=np.asarray(peak, float),
    )


@njit(cache=True)
def _bracket(grid, x):
    """Lower index, upper index and fraction of x in an increasing grid, x clamped."""
    n = grid.shape[0]
    if n == 1 or x <= grid[0]:
        return 0, min(1, n - 1), 0.0
    if x >= grid[n - 1]:
        return n - 2, n - 1, 1.0
    i = np.searchsorted(grid, x, side="right") - 1
    return i, i + 1, (x - grid[i]) / (grid[i + 1] - grid[i])


@njit(cache=True)
def _trilinear(table, section, l0, l1, s0, s1, i0, i1, fl, fs, fa):
    """Trilinear interpolation of table[section, load, speed, angle] (no allocation)."""
    a00 = table[section, l0, s0, i0] + fa * (
        table[section, l0, s0, i1] - table[section, l0, s0, i0]
    )
    a01 = table[section, l0, s1, i0] + fa * (
        table[section, l0, s1, i1] - table[section, l0, s1, i0]
    )
    a10 = table[section, l1, s0, i0] + fa * (
        table[section, l1, s0, i1] - table[section, l1, s0, i0]
    )
    a11 = table[section, l1, s1, i0] + fa * (
        table[section, l1, s1, i1] - table[section, l1, s1, i0]
    )
    low = a00 + fs * (a01 - a00)
    high = a10 + fs * (a11 - a10)
    return low + fl * (high - low)


@njit(cache=True)
def engine_torque(
    theta_rad,
    omega_rad_s,
    alpha_rad_s2,
    throttle,
    angle_step,
    speed_grid,
    load_grid,
    gas,
    ring,
    kinematics,
    coefficients,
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
    angle_step, speed_grid, load_grid, gas, ring, kinematics, coefficients
        ``EngineTables.kernel_args`` from :func:`build_engine_tables`.

    Returns
    -------
    (float, float)
        Torque on the front and the rear crank section [N m].

    References
    ----------
    Reconstruction section 5 (T_e = sum_i (T_g,i + T_j,i) - T_f, applied to J1/J2);
    Rezeka & Henein (1984), SAE 840179.
    """
    n_angle = gas.shape[3]
    cycle = angle_step * n_angle
    wrapped = theta_rad - cycle * math.floor(theta_rad / cycle)
    u = wrapped / angle_step
    i0 = int(u)
    if i0 >= n_angle:
        i0 = n_angle - 1
    fa = u - i0
    i1 = i0 + 1
    if i1 == n_angle:
        i1 = 0
    s0, s1, fs = _bracket(speed_grid, omega_rad_s)
    l0, l1, fl = _bracket(load_grid, throttle)
    m_rec = coefficients[0]
    c_rv = coefficients[1]
    c_ps = coefficients[2]
    sign = math.tanh(omega_rad_s / coefficients[5])
    speed = abs(omega_rad_s)
    crank = sign * (coefficients[3] * speed + coefficients[4])
    share = coefficients[6]
    root_speed = math.sqrt(speed)
    out0 = 0.0
    out1 = 0.0
    for section in range(2):
        total = _trilinear(gas, section, l0, l1, s0, s1, i0, i1, fl, fs, fa)
        total -= sign * _trilinear(ring, section, l0, l1, s0, s1, i0, i1, fl, fs, fa)
        k_acc = kinematics[section, 0, i0] + fa * (
            kinematics[section, 0, i1] - kinematics[section, 0, i0]
        )
        k_sq = kinematics[section, 1, i0] + fa * (
            kinematics[section, 1, i1] - kinematics[section, 1, i0]
        )
        k_15 = kinematics[section, 2, i0] + fa * (
            kinematics[section, 2, i1] - kinematics[section, 2, i0]
        )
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
