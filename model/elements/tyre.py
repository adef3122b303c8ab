"""Relaxation-length tyre (reconstruction 1.3 / 6).

Law: u̇ = r (ω_w − ω_v)/n − |v| u/σ, F = C u/σ, with v = r ω_v / n the vehicle speed (the
vehicle inertia turns n = ``coordinate_ratio`` times the wheel speed). Energy: ½ (C/σ) u²;
dissipation C |v| u²/σ². Linearised: :func:`torsion.model.elements.tyre_torsional_stiffness` in
series with :func:`torsion.model.elements.tyre_series_damping`.

Kernel slots of a tyre row (``par[i, SLOT]``); its state u sits after the speeds in y:
"""

from __future__ import annotations

from numba import njit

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


@njit(cache=True, error_model="numpy", _nrt=False, inline="always")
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
