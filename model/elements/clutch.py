"""Karnopp stick-slip clutch (study, "Clutch model"; reconstruction 3).

Modes: :data:`STUCK` (the torque that keeps flywheel and disc together, while below the static
capacity), :data:`SLIP_FORWARD` / :data:`SLIP_BACKWARD` (kinetic friction μ_k/μ_s × capacity,
the input side faster / slower). Mode changes happen between steps (``model.nonlinear_kernel``),
with sign-change capture (momentum conserved). No stored energy; the friction power is tracked.
Linearised (``model.linear``): a rigid link when stuck, nothing when slipping.

Kernel slots of a clutch row (``par[i, SLOT]``):
"""

from __future__ import annotations

from numba import njit

CAPACITY = 0  # static torque capacity [N m]
KINETIC_RATIO = 1  # kinetic over static friction [-]
STICK_BAND = 2  # Karnopp band of relative speed [rad/s]
WIDTH = 3

# modes (a float in the kernel: the sign of the kinetic torque)
STUCK = 0.0
SLIP_FORWARD = 1.0  # input side faster than the output side
SLIP_BACKWARD = -1.0


def pack(values: dict) -> list[float]:
    row = [0.0] * WIDTH
    row[CAPACITY] = values["static_capacity"]
    row[KINETIC_RATIO] = values["kinetic_ratio"]
    row[STICK_BAND] = values["stick_speed_band"]
    return row


def slip_mode(torque_or_speed: float) -> float:
    """The slipping mode of a positive / negative transmitted torque or relative speed."""
    return SLIP_FORWARD if torque_or_speed >= 0.0 else SLIP_BACKWARD


@njit(cache=True, error_model="numpy", _nrt=False, inline="always")
def evaluate(y, n, inertia, idx, par, torque, mode):
    """Add the clutch torque (every other torque already in ``torque``); returns (torque,
    friction power)."""
    clutch_torque = 0.0
    power = 0.0
    for i in range(idx.shape[0]):
        a = idx[i, 0]
        b = idx[i, 1]
        if mode == STUCK:
            # the torque that gives both sides the same acceleration
            ja = inertia[a]
            jb = inertia[b]
            # (the reciprocal depends on the inertias only: off the torques' critical path)
            clutch_torque = (jb * torque[a] - ja * torque[b]) * (1.0 / (ja + jb))
        else:
            # kinetic friction in the direction fixed for the whole step (a sign taken from the
            # RK4 stages would cancel itself when the relative speed crosses zero)
            clutch_torque = par[i, CAPACITY] * par[i, KINETIC_RATIO] * mode
            power += clutch_torque * (y[n + a] - y[n + b])
        torque[a] -= clutch_torque
        torque[b] += clutch_torque
    return clutch_torque, power
