"""Shaft element: a linear spring and viscous damper, with an optional cardan joint at its input.

Law (study, "Cardan joint model"; reconstruction 6): T = k (θ_b − θ'_a) + c (ω_b − ω'_a), with
θ'_a = θ_a + Δ(θ_a) the output angle of a cardan joint of bending angle β (Δ = 0 for β = 0).
The torque on the input is T dθ'_a/dθ_a (virtual work), so the joint is conservative.
The kernel takes Δ and dθ'_a/dθ_a = 1 + dΔ/dθ_a from a cubic table of Δ over its period π
(:func:`tabulated_cardan`; within 1e-12 rad at 3 deg).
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
# the joint's lead δ(θ) tabulated over its period π (:func:`cardan_table`): from slot
# CARDAN_TABLE, 4 cubic coefficients per cell, CARDAN_CELLS cells (zeros for no joint)
CARDAN_TABLE = 5
CARDAN_CELLS = 256
WIDTH = CARDAN_TABLE + 4 * CARDAN_CELLS
_CELLS_PER_PERIOD = float(CARDAN_CELLS)
_INV_PI = 1.0 / math.pi
_SLOPE_SCALE = CARDAN_CELLS / math.pi  # d t/d θ of a cell's fraction t


def pack(values: dict) -> list[float]:
    """The kernel row of a resolved shaft's SI ``values``."""
    row = [0.0] * WIDTH
    row[STIFFNESS] = values["stiffness"]
    row[DAMPING] = values["damping"]
    row[CARDAN_ANGLE] = values.get("cardan_angle", 0.0)
    row[COS_CARDAN] = math.cos(row[CARDAN_ANGLE])
    row[SIN2_CARDAN] = math.sin(row[CARDAN_ANGLE]) ** 2
    if row[CARDAN_ANGLE] != 0.0:
        table = cardan_table(row[COS_CARDAN], row[SIN2_CARDAN])
        row[CARDAN_TABLE:] = table.ravel().tolist()
    return row


def cardan_lead(theta, c, sb2):
    """The joint's lead δ = θ' − θ and speed ratio dθ'/dθ = 1 + dδ/dθ at input angles
    ``theta`` (NumPy, exact: atan2 of :func:`_cardan_sc`'s fraction)."""
    s = np.sin(theta)
    co = np.cos(theta)
    delta = np.arctan2(s * co * (1.0 - c), c * co * co + s * s)
    return delta, c / (1.0 - sb2 * co * co)


def cardan_table(c, sb2, cells=CARDAN_CELLS) -> np.ndarray:
    """(cells, 4) cubic coefficients of the lead δ over θ in [0, π) (its period): cell j spans
    [j, j + 1] π/cells, δ = c0 + t (c1 + t (c2 + t c3)) at its fraction t; the cubic Hermite
    interpolant of δ and its slope (ratio − 1) at the cells' ends. The kernel takes the speed
    ratio from the same cubic's derivative, so the joint stays conservative; error below 1e-12
    rad in δ and 2e-10 in the ratio at 3 deg, 1e-11 rad and 2e-9 at 10 deg (``tests/model``)."""
    theta = np.arange(cells + 1) * (math.pi / cells)
    f, ratio = cardan_lead(theta, c, sb2)
    f[-1] = f[0]  # δ(π) = δ(0) = 0 exactly
    g = (ratio - 1.0) * (math.pi / cells)
    f0, f1, g0, g1 = f[:-1], f[1:], g[:-1], g[1:]
    return np.stack((f0, g0, 3.0 * (f1 - f0) - 2.0 * g0 - g1, 2.0 * (f0 - f1) + g0 + g1), axis=1)


@compiled_law(inline="always")
def tabulated_cardan(theta, par, i):
    """(δ, dθ'/dθ) of shaft row ``i``'s joint from its table (:func:`cardan_table`): a cell
    look-up and a cubic instead of sin, cos and two divisions."""
    phase = theta * _INV_PI
    # the cell and its fraction from float floors (np.floor, np.trunc: no int -> float round
    # trip on the way to the fraction; the same values as math.floor and int)
    u = (phase - np.floor(phase)) * _CELLS_PER_PERIOD
    cell = np.trunc(u)
    if cell >= CARDAN_CELLS:  # a rounding below the period's end
        cell = CARDAN_CELLS - 1.0
    t = u - cell
    j = int(cell)
    at = CARDAN_TABLE + 4 * j
    c1 = par[i, at + 1]
    c2 = par[i, at + 2]
    c3 = par[i, at + 3]
    delta = par[i, at] + t * (c1 + t * (c2 + t * c3))
    ratio = 1.0 + (c1 + t * (2.0 * c2 + 3.0 * t * c3)) * _SLOPE_SCALE
    return delta, ratio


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
def evaluate(y, n, idx, par, torque):
    """Add every shaft's torques to ``torque``; returns the viscous power. A cardan joint's lead
    and speed ratio come from its table (:func:`tabulated_cardan`)."""
    p_visc = 0.0
    for i in range(idx.shape[0]):
        a = idx[i, 0]
        b = idx[i, 1]
        k = par[i, STIFFNESS]
        c = par[i, DAMPING]
        if par[i, CARDAN_ANGLE] == 0.0:
            twist = y[a] - y[b]
            rate = y[n + a] - y[n + b]
            tq = k * twist + c * rate
            torque[a] -= tq
        else:
            delta, ratio = tabulated_cardan(y[a], par, i)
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
    for i, (a, b) in enumerate(idx):
        # the kernel's own law, from Python (no compile of the inlined law on its own)
        delta = 0.0
        if par[i, CARDAN_ANGLE] != 0.0:
            delta, _ = tabulated_cardan.py_func(float(y[a]), par, i)
        total += 0.5 * par[i, STIFFNESS] * (y[a] + delta - y[b]) ** 2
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
