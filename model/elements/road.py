"""Driving resistance on the vehicle inertia: rolling, grade and air drag.

Law: F = f m g cos α sgn(v) + m g sin α + ½ ρ c_d A v|v| at v = r ω / n (the sign smoothed by
tanh); all of it dissipated (F v). No stored energy; not linearised (a load, not a spring).

Properties (``at`` the vehicle inertia): mass [kg], radius [m], coordinate_ratio,
rolling_resistance, drag_coefficient, frontal_area [m²], air_density [kg/m³], grade (rise over run).

Kernel slots of a road-load row (``par[i, SLOT]``):
"""

from __future__ import annotations

import math

from .base import ElementType, Property
from .jit import compiled_law
from .smooth import smooth_step

GRAVITY = 9.80665

MASS = 0  # m [kg]
RADIUS = 1  # r [m]
COORDINATE_RATIO = 2  # n [-]
ROLLING = 3  # rolling resistance coefficient f [-]
DRAG = 4  # ½ ρ c_d A [kg/m]
COS_GRADE = 5  # cos α (precomputed)
SIN_GRADE = 6  # sin α
# derived (set by :func:`pack`)
LEVER = 7  # r / n [m]
ROLLING_FORCE = 8  # f m g cos α [N]
GRADE_FORCE = 9  # m g sin α [N]
WIDTH = 10


def pack(values: dict) -> list[float]:
    row = [0.0] * WIDTH
    row[MASS] = values["mass"]
    row[RADIUS] = values["radius"]
    row[COORDINATE_RATIO] = values["coordinate_ratio"]
    row[ROLLING] = values["rolling_resistance"]
    row[DRAG] = 0.5 * values["air_density"] * values["drag_coefficient"] * values["frontal_area"]
    row[COS_GRADE] = math.cos(math.atan(values["grade"]))
    row[SIN_GRADE] = math.sin(math.atan(values["grade"]))
    row[LEVER] = row[RADIUS] / row[COORDINATE_RATIO]
    row[ROLLING_FORCE] = row[ROLLING] * row[MASS] * GRAVITY * row[COS_GRADE]
    row[GRADE_FORCE] = row[MASS] * GRAVITY * row[SIN_GRADE]
    return row


def force(par, i: int, speed: float) -> float:
    """Steady resistance [N] of row ``i`` at vehicle speed ``speed`` [m/s] (unsmoothed sign)."""
    mass = par[i, MASS]
    return (
        par[i, ROLLING] * mass * GRAVITY * par[i, COS_GRADE]
        + mass * GRAVITY * par[i, SIN_GRADE]
        + par[i, DRAG] * speed * abs(speed)
    )


@compiled_law(inline="always")
def evaluate(y, n, idx, par, torque):
    """Resistance torques on ``torque``; returns the power dissipated."""
    power = 0.0
    for i in range(idx.shape[0]):
        a = idx[i]
        lever = par[i, LEVER]
        v = y[n + a] * lever
        rolling = par[i, ROLLING_FORCE] * (2.0 * smooth_step(v, 100.0) - 1.0)
        f = rolling + par[i, GRADE_FORCE] + par[i, DRAG] * v * abs(v)
        torque[a] -= f * lever
        power += f * v
    return power


ELEMENT = ElementType(
    name="road_load",
    summary="``at`` the vehicle inertia: mass, radius, coordinate_ratio, rolling resistance, "
    "drag coefficient, frontal area, air density, grade (driving resistance)",
    properties={
        "mass": Property("kg", required=True),
        "radius": Property("m", required=True),
        "coordinate_ratio": Property("", default=1.0),
        "rolling_resistance": Property("", default=0.0),
        "drag_coefficient": Property("", default=0.0),
        "frontal_area": Property("m^2", default=0.0),
        "air_density": Property("kg/m^3", default=0.0),
        "grade": Property("", default=0.0),
    },
    single_node=True,
    kernel_row=lambda values, inertias, step_s: pack(values),
    width=WIDTH,
)
