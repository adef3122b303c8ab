"""Ground spring: a spring and damper from one inertia to the fixed ground (``at`` one inertia).

Law: T = k θ + c ω on the inertia. Properties: stiffness [N m/rad], damping [N m s/rad].
Linearised (``model.linear``): the spring k and damper c on the inertia's own coordinate. Not
simulated yet.
"""

from __future__ import annotations

from .base import ElementType, LinearSpring, Property, check_positive_stiffness


def derive(values: dict, inertias: list[float], where: str) -> None:
    check_positive_stiffness(values, where)
    values.setdefault("damping", 0.0)


def linearize(e, context) -> LinearSpring:
    return LinearSpring({e.nodes[0]: 1.0}, e["stiffness"], e["damping"])


ELEMENT = ElementType(
    name="ground_spring",
    summary="``at`` one inertia: stiffness [N m/rad], damping [N m s/rad]",
    properties={
        "stiffness": Property("N*m/rad", required=True),
        "damping": Property("N*m*s/rad"),
    },
    single_node=True,
    derive=derive,
    linearize=linearize,
    not_simulated="the nonlinear simulation does not support ground_spring yet",
)
