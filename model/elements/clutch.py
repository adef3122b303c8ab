"""Karnopp stick-slip clutch (study, "Clutch model"; reconstruction 3).

Modes: :data:`STUCK` (the torque that keeps flywheel and disc together, while below the static
capacity), :data:`SLIP_FORWARD` / :data:`SLIP_BACKWARD` (kinetic friction μ_k/μ_s × capacity,
the input side faster / slower). Mode changes happen between steps (``model.nonlinear_kernel``),
with sign-change capture (momentum conserved). No stored energy; the friction power is tracked.
Linearised (``model.linear``): a rigid link when stuck, nothing when slipping.

Properties: static_capacity [N m]; kinetic_ratio [-]; stick_speed_band [rad/s].

Kernel slots of a clutch row (``par[i, SLOT]``):
"""

from __future__ import annotations

from .base import ElementType, Property
from .jit import compiled_law

CAPACITY = 0  # static torque capacity [N m]
KINETIC_RATIO = 1  # kinetic over static friction [-]
STICK_BAND = 2  # Karnopp band of relative speed [rad/s]
# derived (set by :func:`pack` from the two inertias)
SHARE_FROM = 3  # J_a / (J_a + J_b)
SHARE_TO = 4  # J_b / (J_a + J_b)
WIDTH = 5

# modes (a float in the kernel: the sign of the kinetic torque)
STUCK = 0.0
SLIP_FORWARD = 1.0  # input side faster than the output side
SLIP_BACKWARD = -1.0


def pack(values: dict, inertias) -> list[float]:
    """The kernel row of a resolved clutch's SI ``values`` between inertias [J_a, J_b]."""
    row = [0.0] * WIDTH
    row[CAPACITY] = values["static_capacity"]
    row[KINETIC_RATIO] = values["kinetic_ratio"]
    row[STICK_BAND] = values["stick_speed_band"]
    row[SHARE_FROM] = inertias[0] / (inertias[0] + inertias[1])
    row[SHARE_TO] = inertias[1] / (inertias[0] + inertias[1])
    return row


def slip_mode(torque_or_speed: float) -> float:
    """The slipping mode of a positive / negative transmitted torque or relative speed."""
    return SLIP_FORWARD if torque_or_speed >= 0.0 else SLIP_BACKWARD


@compiled_law(inline="always")
def evaluate(y, n, inertia, idx, par, torque, mode):
    """Add the clutch torque (every other torque already in ``torque``); returns (torque,
    friction power)."""
    clutch_torque = 0.0
    power = 0.0
    for i in range(idx.shape[0]):
        a = idx[i, 0]
        b = idx[i, 1]
        if mode == STUCK:
            # the torque that gives both sides the same acceleration, (J_b T_a − J_a T_b)/(J_a +
            # J_b), from the inertias' shares (precomputed: no division per call)
            clutch_torque = par[i, SHARE_TO] * torque[a] - par[i, SHARE_FROM] * torque[b]
        else:
            # kinetic friction in the direction fixed for the whole step (a sign taken from the
            # RK4 stages would cancel itself when the relative speed crosses zero)
            clutch_torque = par[i, CAPACITY] * par[i, KINETIC_RATIO] * mode
            power += clutch_torque * (y[n + a] - y[n + b])
        torque[a] -= clutch_torque
        torque[b] += clutch_torque
    return clutch_torque, power


def constraint(e, torque: float) -> tuple[float | None, str]:
    """Stuck (a rigid link, factor 1) while the mean transmitted ``torque`` is below the static
    capacity; slipping (no coupling) otherwise."""
    stuck = abs(torque) < e["static_capacity"]
    return (1.0 if stuck else None), ("stuck" if stuck else "slipping")


ELEMENT = ElementType(
    name="clutch",
    summary="static_capacity [N m]; kinetic_ratio; stick_speed_band [rad/s]",
    properties={
        "static_capacity": Property("N*m", required=True),
        "kinetic_ratio": Property("", default=1.0),
        "stick_speed_band": Property("rad/s", default=0.01),
    },
    constraint=constraint,
    kernel_row=lambda values, inertias, step_s: pack(values, inertias),
    width=WIDTH,
)
