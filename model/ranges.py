"""The physical range of every parameter: one table, checked where a parameter set is built.

Each key of the table (a full key such as ``engine.cylinders``, or a dimension for keys the table
does not name) has a :class:`Range`:

- a hard range ``[low, high]`` in SI (each end open or closed): a value outside it is not
  physics (a negative relaxation length, a compression ratio below 1, 2.5 cylinders) and is a
  :class:`~torsion.model.errors.ParameterError` naming the key, the value and the range;
- ``integer``: a count (cylinders, teeth);
- a plausible range: inside the hard range, outside this one, the value is possible but unusual
  for a powertrain (a stiffness of 1e-9 Nm/deg): a warning (:meth:`ParameterSet.implausible`).

Cross-key rules (:data:`CONSISTENCY`: a conrod longer than the crank radius, a damper's stop
beyond its pre-stage, cylinders on the front inertia at most the cylinders) are checked on the
whole set once every override is applied.

The hard ranges hold every value the calibration can reach (its bounds are 0.5-2 x the starting
value, ``calib/free.py``) and every prior draw (±2 sd of the preset), so they refuse only what no
truck has. Ranges are in SI; messages print them in the unit the key was written in.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass

from torsion.vocabulary import RAD_S_PER_RPM

DEG = math.pi / 180.0
RPM = RAD_S_PER_RPM
INF = math.inf


@dataclass(frozen=True)
class Range:
    """A parameter's physical range (SI). ``open_low``/``open_high``: the end is excluded."""

    low: float = -INF
    high: float = INF
    open_low: bool = False
    open_high: bool = False
    integer: bool = False
    plausible: tuple[float, float] = (-INF, INF)
    why: str = ""

    def contains(self, x: float) -> bool:
        above = x > self.low if self.open_low else x >= self.low
        below = x < self.high if self.open_high else x <= self.high
        return above and below and (not self.integer or float(x).is_integer())

    def is_plausible(self, x: float) -> bool:
        return self.plausible[0] <= x <= self.plausible[1]

    def describe(self, scale: float = 1.0, unit: str = "") -> str:
        """The hard range as text, in ``unit`` (``scale``: SI per unit)."""
        kind = "an integer" if self.integer else "a value"
        u = f" {unit}" if unit else ""
        lo, hi = self.low / scale, self.high / scale
        if self.low == -INF and self.high == INF:
            text = f"{kind}"
        elif self.low == 0 and not self.integer:
            text = "a positive value" if self.open_low else "a non-negative value (zero or more)"
            if self.high != INF:
                text += f" {'below' if self.open_high else 'up to'} {hi:g}{u}"
        elif self.high == INF:
            text = f"{kind} {'>' if self.open_low else '>='} {lo:g}{u}"
        elif self.low == -INF:
            text = f"{kind} {'<' if self.open_high else '<='} {hi:g}{u}"
        else:
            left, right = "(" if self.open_low else "[", ")" if self.open_high else "]"
            text = f"{kind} in {left}{lo:g}, {hi:g}{right}{u}"
        return text + (f" ({self.why})" if self.why else "")

    def describe_plausible(self, scale: float = 1.0, unit: str = "") -> str:
        lo, hi = (v / scale for v in self.plausible)
        u = f" {unit}" if unit else ""
        return f"{lo:g} to {hi:g}{u}"


def _positive(plausible=(-INF, INF), why: str = "", high: float = INF, **kw) -> Range:
    return Range(0.0, high, open_low=True, plausible=plausible, why=why, **kw)


def _non_negative(plausible=(-INF, INF), why: str = "", high: float = INF, **kw) -> Range:
    return Range(0.0, high, plausible=plausible, why=why, **kw)


def _count(low: float, high: float, plausible=(-INF, INF)) -> Range:
    return Range(low, high, integer=True, plausible=plausible)


_LOSS = "a loss cannot be negative: it would feed energy in"
_ANGLE_RIGHT = "a right angle or more locks the joint"

# SI plausible ranges by dimension, for keys the table below does not name
INERTIA = _positive((1e-5, 1e4))
TORSIONAL_STIFFNESS = _positive((1.0, 1e9))
LINEAR_STIFFNESS = _positive((1e5, 1e11))
MASS = _positive((1e-2, 2e5))
TORSIONAL_DAMPING = _non_negative((0.0, 1e5), _LOSS)

BY_DIMENSION = {
    "kg*m^2": INERTIA,
    "N*m/rad": TORSIONAL_STIFFNESS,
    "N/m": LINEAR_STIFFNESS,
    "kg": MASS,
    "N*m*s/rad": TORSIONAL_DAMPING,
}

# fmt: off
RANGES: dict[str, Range] = {
    # engine (study §2; a heavy diesel)
    "engine.cylinders": _count(1, 24, (3, 16)),
    "engine.cylinders_front": _count(0, 24),
    "engine.firing_order": _count(1, 24),
    "engine.crank_radius": _positive((0.02, 0.3)),
    "engine.conrod_length": _positive((0.05, 1.2)),
    "engine.bore": _positive((0.04, 0.6)),
    "engine.reciprocating_mass": _positive((0.1, 100.0)),
    "engine.creep_speed": _positive((200 * RPM, 1500 * RPM)),
    "engine.charge_time_constant": _positive((0.01, 10.0), "the charge needs time to build"),
    "engine.full_load_speed": _positive((100 * RPM, 6000 * RPM)),
    "engine.full_load_torque": _non_negative((10.0, 1e5)),
    "engine.boost_speed": _positive(),
    "engine.boost_pressure": _positive(),
    "engine.compression_ratio": Range(1.0, INF, open_low=True, plausible=(8.0, 30.0),
                                      why="the cylinder must compress"),
    "engine.wiebe_a": _positive((1.0, 20.0)),
    "engine.wiebe_m": _non_negative((0.0, 5.0)),
    "engine.combustion_start": Range(-90 * DEG, 90 * DEG, plausible=(-40 * DEG, 40 * DEG)),
    "engine.combustion_duration": _positive((10 * DEG, 180 * DEG), high=360 * DEG),
    "engine.polytropic_exponent": Range(1.0, 1.67, open_low=True, plausible=(1.2, 1.45),
                                        why="between isothermal and a monatomic gas"),
    "engine.intake_valve_closing": Range(-360 * DEG, 0.0),
    "engine.exhaust_valve_opening": Range(0.0, 360 * DEG),
    "engine.blowdown_duration": _positive(high=360 * DEG),
    "engine.exhaust_pressure_ratio": _positive((0.5, 5.0)),
    "engine.motored_intake_pressure": _positive((2e4, 5e5)),
    "engine.crankcase_pressure": _positive((5e4, 2e5)),
    "engine.intake_temperature": _positive((230.0, 500.0)),
    "engine.air_fuel_ratio": _positive((10.0, 100.0)),
    "engine.fuel_heating_value": _positive((1e7, 1.5e8)),
    "engine.friction_speed_scale": _positive(),
    "engine.governor_droop": _positive(),
    # clutch and damper (study §3)
    "clutch.static_capacity": _positive((100.0, 5e4)),
    "clutch.kinetic_ratio": Range(0.0, 1.0, open_low=True, plausible=(0.5, 1.0),
                                  why="sliding friction is at most the sticking friction"),
    "clutch.stick_speed_band": _positive(),
    # a clutch damper's stages in Nm/deg: a car's main stage from about 10, a truck's to a few
    # thousand; the stop (spacer pin) about the input shaft's stiffness
    "damper.pre_stiffness": _positive((0.1 / DEG, 200.0 / DEG)),
    "damper.main_stiffness": _positive((10.0 / DEG, 5000.0 / DEG)),
    "damper.stop_stiffness": _positive((500.0 / DEG, 1e6 / DEG)),
    "damper.drive_pre_angle": _non_negative(high=90 * DEG),
    "damper.coast_pre_angle": _non_negative(high=90 * DEG),
    "damper.drive_stop_angle": _positive((1 * DEG, 45 * DEG), high=90 * DEG),
    "damper.coast_stop_angle": _positive((1 * DEG, 45 * DEG), high=90 * DEG),
    "damper.smoothing": _positive(),
    "damper.hysteresis_speed_scale": _positive(),
    # gears (study §4)
    "gearbox.ratio": _positive((0.3, 30.0)),
    "gearbox.backlash": _non_negative((0.0, 2e-3), "a gap cannot be negative"),
    "transfer.backlash": _non_negative((0.0, 2e-3), "a gap cannot be negative"),
    "gearbox.total_contact_ratio": _positive((1.0, 5.0)),
    "gearbox.transverse_contact_ratio": _positive((1.0, 3.0)),
    "gearbox.helix_angle": Range(0.0, 60 * DEG, plausible=(0.0, 45 * DEG)),
    "gearbox.input_teeth": _count(1, 1000, (8, 200)),
    "transfer.mesh_teeth": _count(1, 1000, (8, 200)),
    "gearbox.mesh_damping_ratio": _non_negative((0.0, 0.5), _LOSS),
    "transfer.mesh_damping_ratio": _non_negative((0.0, 0.5), _LOSS),
    "mesh.oil_viscosity": _non_negative((1e-4, 1.0)),  # 0: no squeeze film
    "cardan.joint_angle": Range(0.0, 90 * DEG, open_high=True, plausible=(0.0, 30 * DEG),
                                why=_ANGLE_RIGHT),
    "driveline.final_drive_ratio": _positive((1.0, 15.0)),
    "driveline.shaft_damping_ratio": _non_negative((0.0, 0.5), _LOSS),
    # tyres and vehicle (study §5)
    "tyre.slip_stiffness": _positive((1e3, 1e7)),
    "tyre.radius": _positive((0.2, 1.5)),
    "tyre.relaxation_length": _positive((0.01, 5.0), "the tyre's lag needs a length"),
    "vehicle.mass": _positive((500.0, 2e5), high=1e7),
    "vehicle.full_mass": _positive((500.0, 2e5), high=1e7),
    "vehicle.empty_mass": _positive((500.0, 2e5), high=1e7),
    "vehicle.mass_scale": _positive((0.5, 2.0)),
    "vehicle.air_density": _positive((0.5, 2.0)),
    "vehicle.drag_coefficient": _non_negative((0.1, 2.0), _LOSS),
    "vehicle.frontal_area": _positive((0.5, 30.0)),
    "vehicle.rolling_resistance": _non_negative((0.0, 0.05), _LOSS),
    "vehicle.road_grade": Range(-1.0, 1.0, plausible=(-0.3, 0.3),
                                why="beyond ±100 % (45°) no wheel holds"),
}
# fmt: on


def range_of(key: str, si_unit: str = "", sign: str = "") -> Range | None:
    """The range of ``key``: its row, else by its dimension, else by its name's sign word
    (``sign``: ``"positive"`` or ``"non-negative"``, from ``physical_sign``)."""
    found = RANGES.get(key)
    if found is not None:
        return found
    found = BY_DIMENSION.get(si_unit)
    if found is not None:
        return found
    if sign == "positive":
        return _positive()
    if sign == "non-negative":
        return _non_negative(why=_LOSS)
    return None


@dataclass(frozen=True)
class Rule:
    """A rule between keys: ``holds(values)`` with SI values by key; ``text`` says it."""

    keys: tuple[str, ...]
    holds: Callable[[dict], bool]
    text: str


def _firing_order_ok(v: dict) -> bool:
    order = [float(x) for x in v["engine.firing_order"]]
    n = float(v["engine.cylinders"])
    return sorted(order) == [float(i) for i in range(1, int(n) + 1)] and len(order) == n


def _increasing(v: dict) -> bool:
    speeds = [float(x) for x in v["engine.full_load_speed"]]
    return all(b > a for a, b in itertools.pairwise(speeds))


CONSISTENCY = (
    Rule(
        ("engine.conrod_length", "engine.crank_radius"),
        lambda v: v["engine.conrod_length"] > v["engine.crank_radius"],
        "the conrod must be longer than the crank radius (the crank would not turn)",
    ),
    Rule(
        ("engine.cylinders_front", "engine.cylinders"),
        lambda v: v["engine.cylinders_front"] <= v["engine.cylinders"],
        "cylinders on the front inertia are at most the engine's cylinders",
    ),
    Rule(
        ("engine.firing_order", "engine.cylinders"),
        _firing_order_ok,
        "the firing order lists every cylinder 1..engine.cylinders once",
    ),
    Rule(
        ("engine.full_load_speed",),
        _increasing,
        "the full-load curve's speeds must increase",
    ),
    Rule(
        ("damper.drive_stop_angle", "damper.drive_pre_angle"),
        lambda v: v["damper.drive_stop_angle"] > v["damper.drive_pre_angle"],
        "the damper's drive stop lies beyond its pre-stage",
    ),
    Rule(
        ("damper.coast_stop_angle", "damper.coast_pre_angle"),
        lambda v: v["damper.coast_stop_angle"] > v["damper.coast_pre_angle"],
        "the damper's coast stop lies beyond its pre-stage",
    ),
)
