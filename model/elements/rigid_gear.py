"""Rigid gear pair: a kinematic constraint θ_to = θ_from / ratio (no compliance, no backlash).

Properties: base_radius_from and base_radius_to [m], or ratio (r_to/r_from); teeth_from.
Linearised (``model.linear``): eliminated by the constraint transformation θ = T q. Not
simulated (the nonlinear kernel has no constraints besides a stuck clutch).
"""

from __future__ import annotations

from .base import (
    ElementType,
    Property,
    check_one_radius_or_ratio,
    derive_gear_radii,
    gear_speed_ratio,
)


def derive(values: dict, inertias: list[float], where: str) -> None:
    derive_gear_radii(values, where)


def constraint(e, torque: float) -> tuple[float, None]:
    """θ_to = θ_from / ratio, whatever the torque."""
    return 1.0 / e["ratio"], None


ELEMENT = ElementType(
    name="rigid_gear",
    summary="a kinematic constraint: base_radius_from/base_radius_to or ratio",
    properties={
        "base_radius_from": Property("m"),
        "base_radius_to": Property("m"),
        "ratio": Property(""),
        "teeth_from": Property("", default=0.0),
    },
    check=check_one_radius_or_ratio,
    derive=derive,
    speed_ratio=gear_speed_ratio,
    constraint=constraint,
    not_simulated="the nonlinear simulation does not support rigid_gear yet",
)
