"""Shaft element: a linear spring and viscous damper, with an optional cardan joint at its input.

Law (study, "Cardan joint model"; reconstruction 6): T = k (θ_b − θ'_a) + c (ω_b − ω'_a), with
θ'_a = θ_a + Δ(θ_a) the output angle of a cardan joint of bending angle β (Δ = 0 for β = 0).
The torque on the input is T dθ'_a/dθ_a (virtual work), so the joint is conservative.
Energy: ½ k (θ'_a − θ_b)². Linearised (``model.linear``): the spring k and damper c.

Properties: stiffness [N m/rad]; damping [N m s/rad] or damping_ratio (of the two inertias'
reduced inertia); cardan_angle [rad].

Kernel slots of a shaft row (``par[i, SLOT]``):
"""

from __future__ import annotations

import math

import numpy as np

from .base import (
    ElementType,
    LinearSpring,
    Property,
    check_positive_stiffness,
    damping_from_ratio,
    two_node_coupling,
)
from .jit import compiled_law

STIFFNESS = 0  # k [N m/rad]
DAMPING = 1  # c [N m s/rad]
CARDAN_ANGLE = 2  # β [rad] of the joint at the input, 0 for none
# derived (set by :func:`pack`)
COS_CARDAN = 3  # cos β
SIN2_CARDAN = 4  # sin² β
WIDTH = 5


def pack(values: dict) -> list[float]:
    """The kernel row of a resolved shaft's SI ``values``."""
    row = [0.0] * WIDTH
    row[STIFFNESS] = values["stiffness"]
    row[DAMPING] = values["damping"]
    row[CARDAN_ANGLE] = values.get("cardan_angle", 0.0)
    row[COS_CARDAN] = math.cos(row[CARDAN_ANGLE])
    row[SIN2_CARDAN] = math.sin(row[CARDAN_ANGLE]) ** 2
    return row


@compiled_law(inline="always")
def cardan_offset(theta, beta):
    """Output-angle lead Δ(θ) of a cardan joint and dθ'/dθ (ω_out/ω_in)."""
    if beta == 0.0:
        return 0.0, 1.0
    return _cardan(theta, math.cos(beta), math.sin(beta) ** 2)


@compiled_law(inline="always")
def _cardan(theta, c, sb2):
    return _cardan_sc(math.sin(theta), math.cos(theta), c, sb2)


@compiled_law(inline="always")
def sin_cos_near(s0, c0, d):
    """(sin, cos) of θ0 + d from s0 = sin θ0, c0 = cos θ0 by angle addition, for |d| < 0.03:
    sin d and cos d by their Taylor series, the omitted terms (d⁹/9!, d¹⁰/10!) below 6e-20, so
    within an ulp or two of sin and cos themselves at a fraction of their cost."""
    d2 = d * d
    sd = d * (1.0 - d2 * (1.0 / 6.0) * (1.0 - d2 * (1.0 / 20.0) * (1.0 - d2 * (1.0 / 42.0))))
    cd = 1.0 - d2 * 0.5 * (
        1.0 - d2 * (1.0 / 12.0) * (1.0 - d2 * (1.0 / 30.0) * (1.0 - d2 * (1.0 / 56.0)))
    )
    return s0 * cd + c0 * sd, c0 * cd - s0 * sd


@compiled_law(inline="always")
def _cardan_sc(s, co, c, sb2):
    """Lead δ and speed ratio of a cardan joint from s = sin θ, co = cos θ of its input angle."""
    # δ = atan2(s co (1 − cos β), cos β co² + s²); the denominator is positive for β < 90°,
    # and the lead is small (|u| <= (1 − cos β)/(2 cos β)): atan by its series where that is
    # exact to double precision, else atan itself
    u = s * co * (1.0 - c) / (c * co * co + s * s)
    u2 = u * u
    if u2 < 4e-6:
        # |u| < 2e-3 (always for joints up to 5 deg: |u| <= (1 − cos β)/(2 cos β) = 1.9e-3):
        # the omitted term u^7/7 is below 1e-17 |u|, a tenth of half an ulp
        delta = u * (1.0 - u2 * (1.0 / 3.0 - u2 * 0.2))
    else:
        delta = math.atan(u)
    ratio = c / (1.0 - sb2 * co * co)
    return delta, ratio


@compiled_law(inline="always")
def evaluate(y, n, idx, par, torque, base, trig, trig_mode):
    """Add every shaft's torques to ``torque``; returns the viscous power.

    The cardan joints need sin and cos of their input angle, the costliest part of a shaft:
    ``trig_mode`` 0 computes them; 1 computes them and keeps them in ``trig`` (sin θ_j at j,
    cos θ_j at n + j) for the state ``base``; 2 takes them from ``trig`` by angle addition
    (:func:`sin_cos_near`) when y is an RK4 stage near ``base`` (the step's start), which
    spares three of the four sin/cos pairs of a step. Far from ``base`` (|Δθ| >= 0.03 rad) they
    are computed."""
    p_visc = 0.0
    for i in range(idx.shape[0]):
        a = idx[i, 0]
        b = idx[i, 1]
        k = par[i, STIFFNESS]
        c = par[i, DAMPING]
        beta = par[i, CARDAN_ANGLE]
        if beta == 0.0:
            twist = y[a] - y[b]
            rate = y[n + a] - y[n + b]
            tq = k * twist + c * rate
            torque[a] -= tq
        else:
            d = y[a] - base[a]  # exact: y[a] is base[a] plus a stage increment, rounded
            if trig_mode == 2 and abs(d) < 0.03:
                s, co = sin_cos_near(trig[a], trig[n + a], d)
            else:
                s = math.sin(y[a])
                co = math.cos(y[a])
                if trig_mode == 1:
                    trig[a] = s
                    trig[n + a] = co
            delta, ratio = _cardan_sc(s, co, par[i, COS_CARDAN], par[i, SIN2_CARDAN])
            twist = y[a] + delta - y[b]
            rate = y[n + a] * ratio - y[n + b]
            tq = k * twist + c * rate
            torque[a] -= tq * ratio
        torque[b] += tq
        p_visc += c * rate * rate
    return p_visc


def energy(y, idx, par) -> float:
    """Stored energy ½ k (θ'_a − θ_b)² of every shaft [J]."""
    total = 0.0
    for (a, b), p in zip(idx, par, strict=True):
        # the kernel's own law, from Python (no compile of the inlined _cardan_sc on its own)
        delta = 0.0
        if p[CARDAN_ANGLE] != 0.0:
            theta = float(y[a])
            delta, _ = _cardan_sc.py_func(
                math.sin(theta), math.cos(theta), p[COS_CARDAN], p[SIN2_CARDAN]
            )
        total += 0.5 * p[STIFFNESS] * (y[a] + delta - y[b]) ** 2
    return total


def cardan_speed_ratio(angle_in, joint_angle):
    """ω_out/ω_in of a single cardan joint with bending angle β at input angle φ.

    ω_out/ω_in = cos β / (1 − sin²β cos²φ): a second-order ripple of amplitude ≈ β²/2 (study,
    "Cardan joint model"; reconstruction 6).
    """
    s = math.sin(joint_angle)
    return math.cos(joint_angle) / (1.0 - s * s * np.cos(angle_in) ** 2)


def derive(values: dict, inertias: list[float], where: str) -> None:
    """Stiffness positive; damping from a damping ratio of the reduced inertia
    J_a J_b/(J_a + J_b)."""
    check_positive_stiffness(values, where)
    damping_from_ratio(
        values, lambda: inertias[0] * inertias[1] / (inertias[0] + inertias[1]), where
    )


def linearize(e, context) -> LinearSpring:
    """The spring k and damper c (the cardan joint's ripple is a second-order excitation, not a
    stiffness)."""
    return LinearSpring(two_node_coupling(e.nodes), e["stiffness"], e["damping"])


ELEMENT = ElementType(
    name="shaft",
    summary="stiffness [N m/rad]; damping [N m s/rad] or damping_ratio; cardan_angle [rad]",
    properties={
        "stiffness": Property("N*m/rad", required=True),
        "damping": Property("N*m*s/rad"),
        "damping_ratio": Property(""),
        "cardan_angle": Property("rad", default=0.0),
    },
    derive=derive,
    linearize=linearize,
    kernel_row=lambda values, inertias, step_s: pack(values),
    width=WIDTH,
    energy=lambda y, rows, n: energy(y, rows.idx, rows.par),
)
