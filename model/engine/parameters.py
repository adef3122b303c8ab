"""The engine's parameter table: :class:`EngineParameters`, one key table, defaults from the
shipped preset (see the package docstring for the model)."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

_RPM = math.pi / 30.0  # rad/s per rpm
_DEG = math.pi / 180.0  # rad per deg
_CYCLE = 4.0 * math.pi  # one four-stroke cycle [rad]
_GAS_CONSTANT_AIR = 287.0  # specific gas constant of air [J/(kg K)]


# The full-load brake torque of the shipped preset (model/presets/heavy_truck_6x4.toml,
# engine.full_load_speed / engine.full_load_torque): an 11 L heavy-duty diesel, 2100 N m at
# 1200-1400 rpm, falling to 1350 N m at 2200 rpm.
# fmt: off
_FULL_LOAD_RPM = (600, 800, 1000, 1200, 1400, 1600, 1800, 2000, 2200)
_FULL_LOAD_NM = (1100, 1500, 2000, 2100, 2100, 2000, 1800, 1600, 1350)
# fmt: on

# One key table: dataclass field, parameter-set key, unit of the SI value, kind. ``from_params``
# reads exactly these keys, the docstring lists them, and ``tests/model/test_engine.py`` checks
# that the defaults below are the preset's values for every key the preset holds.
KEYS = (
    ("crank_radius_m", "engine.crank_radius", "m", "float"),
    ("conrod_length_m", "engine.conrod_length", "m", "float"),
    ("bore_m", "engine.bore", "m", "float"),
    ("reciprocating_mass_kg", "engine.reciprocating_mass", "kg", "float"),
    ("cylinders", "engine.cylinders", "-", "int"),
    ("firing_order", "engine.firing_order", "- (array)", "order"),
    ("cylinders_front", "engine.cylinders_front", "-", "int"),
    ("compression_ratio", "engine.compression_ratio", "-", "float"),
    ("wiebe_a", "engine.wiebe_a", "-", "float"),
    ("wiebe_m", "engine.wiebe_m", "-", "float"),
    ("combustion_start", "engine.combustion_start", "rad ATDC", "float"),
    ("combustion_duration", "engine.combustion_duration", "rad", "float"),
    ("polytropic_exponent", "engine.polytropic_exponent", "-", "float"),
    ("intake_valve_closing", "engine.intake_valve_closing", "rad ATDC", "float"),
    ("exhaust_valve_opening", "engine.exhaust_valve_opening", "rad ATDC", "float"),
    ("blowdown_duration", "engine.blowdown_duration", "rad", "float"),
    ("exhaust_pressure_ratio", "engine.exhaust_pressure_ratio", "-", "float"),
    ("motored_intake_pressure_pa", "engine.motored_intake_pressure", "Pa", "float"),
    ("crankcase_pressure_pa", "engine.crankcase_pressure", "Pa", "float"),
    ("intake_temperature_k", "engine.intake_temperature", "K", "float"),
    ("air_fuel_ratio", "engine.air_fuel_ratio", "-", "float"),
    ("fuel_heating_value_j_kg", "engine.fuel_heating_value", "J/kg", "float"),
    ("full_load_speed", "engine.full_load_speed", "rad/s (array)", "array"),
    ("full_load_torque", "engine.full_load_torque", "N m (array)", "array"),
    ("boost_speed", "engine.boost_speed", "rad/s (array, optional)", "array"),
    ("boost_pressure", "engine.boost_pressure", "Pa (array, optional)", "array"),
    ("friction_ring_viscous", "engine.friction_ring_viscous", "N s^0.5/m^0.5", "float"),
    ("friction_ring_mixed", "engine.friction_ring_mixed", "m^2", "float"),
    ("friction_ring_elastic_pressure", "engine.friction_ring_elastic_pressure", "Pa", "float"),
    ("friction_skirt_viscous", "engine.friction_skirt_viscous", "N s/m", "float"),
    ("friction_bearing_viscous", "engine.friction_bearing_viscous", "N m s/rad", "float"),
    ("friction_valve_train", "engine.friction_valve_train", "N m", "float"),
    ("friction_auxiliary", "engine.friction_auxiliary", "N m", "float"),
    ("friction_auxiliary_viscous", "engine.friction_auxiliary_viscous", "N m s/rad", "float"),
    ("friction_speed_scale", "engine.friction_speed_scale", "rad/s", "float"),
    ("creep_speed", "engine.creep_speed", "rad/s", "float"),
    ("governor_droop", "engine.governor_droop", "rad/s", "float"),
)


def _key_table() -> str:
    width = max(len(key) for _, key, _, _ in KEYS)
    rule = f"        {'=' * width}  {'=' * 24}  {'=' * 30}"
    rows = [rule, f"        {'key':<{width}}  {'unit':<24}  field", rule]
    rows += [f"        {key:<{width}}  {unit:<24}  {field}" for field, key, unit, _ in KEYS]
    return "\n".join([*rows, rule])


def _rad_s(rpm_values):
    return tuple(float(v) * _RPM for v in rpm_values)


@dataclass(frozen=True)
class EngineParameters:
    """Parameters of the engine excitation model, SI units (angles in rad, speeds in rad/s).

    Defaults are the shipped preset's values (``model/presets/heavy_truck_6x4.toml``): the
    study's engine (Appendix 1 rows 15-18) completed with the reconstruction's section 5/6
    values; values marked *assumed* are not in the study.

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
        Speeds of the full-load curve [rad/s], 600..2200 rpm every 200 rpm.
    full_load_torque : tuple of float
        Full-load mean brake torque at those speeds [N m], 1100..2100 (1200-1400 rpm)..1350.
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

        A missing key keeps the default of :class:`EngineParameters` (the shipped preset's
        value). Keys (:data:`KEYS`):

        {table}
        """
        d = cls()
        values = {}
        for field_name, key, _, kind in KEYS:
            default = getattr(d, field_name)
            if kind == "float":
                values[field_name] = float(params.get(key, default))
            elif kind == "int":
                value = float(params.get(key, default))
                if value != round(value):
                    raise ValueError(f"{key} must be a whole number, found {value}")
                values[field_name] = round(value)
            elif kind == "order":
                order = np.atleast_1d(np.asarray(params.get(key, default)))
                if np.any(order != np.round(order)):
                    raise ValueError(f"{key} must hold cylinder numbers, found {order}")
                values[field_name] = tuple(round(c) for c in order)
            else:
                array = np.atleast_1d(np.asarray(params.get(key, default), float))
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


EngineParameters.from_params.__func__.__doc__ = EngineParameters.from_params.__doc__.replace(
    "{table}", _key_table().strip()
)
