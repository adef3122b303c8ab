"""Relaxation-length tyre (reconstruction 1.3 / 6).

Law: u̇ = r (ω_w − ω_v)/n − |v| u/σ, F = C u/σ, with v = r ω_v / n the vehicle speed (the
vehicle inertia turns n = ``coordinate_ratio`` times the wheel speed). Energy: ½ (C/σ) u²;
dissipation C |v| u²/σ². Linearised: :func:`tyre_torsional_stiffness` in series with
:func:`tyre_series_damping`.

Properties: slip_stiffness [N], relaxation_length [m], radius [m], coordinate_ratio.

Kernel slots of a tyre row (``par[i, SLOT]``); its state u sits after the speeds in y:
"""

from __future__ import annotations

import math

import numpy as np

from .base import ElementType, LinearSpring, Property, two_node_coupling
from .jit import compiled_law

SLIP_STIFFNESS = 0  # C [N]
RELAXATION_LENGTH = 1  # σ [m]
RADIUS = 2  # r [m]
COORDINATE_RATIO = 3  # n [-]
# derived (set by :func:`pack`)
LEVER = 4  # r / n [m]
FORCE_PER_SLIP = 5  # C / σ [N/m]
INV_RELAXATION = 6  # 1 / σ [1/m]
WIDTH = 7


def pack(values: dict) -> list[float]:
    row = [0.0] * WIDTH
    row[SLIP_STIFFNESS] = values["slip_stiffness"]
    row[RELAXATION_LENGTH] = values["relaxation_length"]
    row[RADIUS] = values["radius"]
    row[COORDINATE_RATIO] = values["coordinate_ratio"]
    row[LEVER] = row[RADIUS] / row[COORDINATE_RATIO]
    row[FORCE_PER_SLIP] = row[SLIP_STIFFNESS] / row[RELAXATION_LENGTH]
    row[INV_RELAXATION] = 1.0 / row[RELAXATION_LENGTH]
    return row


@compiled_law(inline="always")
def evaluate(y, dy, n, idx, par, torque):
    """Tyre forces on ``torque`` and the slip states' rates in ``dy``; returns the power lost."""
    power = 0.0
    for i in range(idx.shape[0]):
        a = idx[i, 0]
        b = idx[i, 1]
        lever = par[i, LEVER]
        inv_sigma = par[i, INV_RELAXATION]
        u = y[2 * n + i]
        v = y[n + b] * lever
        force = par[i, FORCE_PER_SLIP] * u
        dy[2 * n + i] = lever * (y[n + a] - y[n + b]) - abs(v) * u * inv_sigma
        torque[a] -= force * lever
        torque[b] += force * lever
        power += force * abs(v) * u * inv_sigma
    return power


def energy(y, n, par) -> float:
    """Stored energy ½ (C/σ) u² of every tyre [J]."""
    total = 0.0
    for i, p in enumerate(par):
        u = y[2 * n + i]
        total += 0.5 * p[SLIP_STIFFNESS] / p[RELAXATION_LENGTH] * u * u
    return total


def tyre_torsional_stiffness(slip_stiffness, relaxation_length, radius, coordinate_ratio):
    """Spring limit [N m/rad] of the relaxation-length tyre, referred to the network coordinate.

    Reconstruction 1.3 / 6: the tyre force F = C_κ u/σ builds up over the relaxation length σ
    (u̇ = r ω_w − v − |v| u/σ). Linearised, it is a spring C_κ/σ [N/m] at the wheel radius r in
    series with a damper C_κ/|v|; referred to a coordinate turning ``coordinate_ratio`` times
    faster than the wheel (the pinion, i0): k_t = C_κ r² /(σ i0²).
    """
    return slip_stiffness * radius**2 / (relaxation_length * coordinate_ratio**2)


def tyre_series_damping(slip_stiffness, radius, coordinate_ratio, vehicle_speed):
    """Series (Maxwell) damping [N m s/rad] of the linearised tyre at ``vehicle_speed`` [m/s].

    c_t = C_κ r²/(|v| i0²): infinite at standstill (the tyre is then a pure spring).
    """
    if vehicle_speed <= 0.0:
        return math.inf
    return slip_stiffness * radius**2 / (vehicle_speed * coordinate_ratio**2)


def vehicle_speed(e, engine_speed, speed_ratios):
    """Vehicle speed [m/s] at ``engine_speed`` [rad/s] (a float or an array): r ω_vehicle / n."""
    return engine_speed * speed_ratios[e.nodes[1]] * e["radius"] / e["coordinate_ratio"]


def linearize(e, context) -> LinearSpring:
    """The spring limit in series with the relaxation damping at the operating vehicle speed."""
    return LinearSpring(
        two_node_coupling(e.nodes),
        tyre_torsional_stiffness(
            e["slip_stiffness"], e["relaxation_length"], e["radius"], e["coordinate_ratio"]
        ),
        series_damping=tyre_series_damping(
            e["slip_stiffness"], e["radius"], e["coordinate_ratio"], context.vehicle_speed
        ),
    )


def sweep(e, torques, vehicle_speeds, amplitude) -> dict:
    """The series damping at each operating point's vehicle speed (inf at standstill)."""
    moving = vehicle_speeds > 0.0
    series = np.where(
        moving,
        e["slip_stiffness"]
        * e["radius"] ** 2
        / (np.where(moving, vehicle_speeds, 1.0) * e["coordinate_ratio"] ** 2),
        math.inf,
    )
    return {"series_damping": series}


ELEMENT = ElementType(
    name="tyre",
    summary="slip_stiffness [N], relaxation_length [m], radius [m], coordinate_ratio",
    properties={
        "slip_stiffness": Property("N", required=True),
        "relaxation_length": Property("m", required=True),
        "radius": Property("m", required=True),
        "coordinate_ratio": Property("", default=1.0),
    },
    vehicle_speed=vehicle_speed,
    linearize=linearize,
    sweep=sweep,
    kernel_row=lambda values, inertias, step_s: pack(values),
    width=WIDTH,
    energy=lambda y, rows, n: energy(y, n, rows.par),
)
