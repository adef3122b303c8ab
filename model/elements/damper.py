"""Staged clutch torsional damper: spring curve, hysteresis and viscous damping.

Law (study, "Clutch model", Figure 4): the spring torque of :func:`torsion.model.elements.
damper_spring_torque` (pre-stage, main stage, spacer-pin stage, tanh-smoothed), a friction torque
(H(φ)/2) tanh(Δω/v_s) of the stage's hysteresis height H, and viscous damping c Δω.
Energy: the integral of the spring curve (quadrature). Linearised (``model.linear``): the tangent
stiffness at the operating twist, hysteresis as an equivalent loss factor.

Kernel slots of a damper row (``par[i, SLOT]``):
"""

from __future__ import annotations

import math

from numba import njit

from .smooth import smooth_ramp_step

PRE_STIFFNESS = 0  # [N m/rad]
MAIN_STIFFNESS = 1
STOP_STIFFNESS = 2
DRIVE_PRE_ANGLE = 3  # [rad], magnitudes
DRIVE_STOP_ANGLE = 4
COAST_PRE_ANGLE = 5
COAST_STOP_ANGLE = 6
PRE_HYSTERESIS = 7  # loop heights [N m]
MAIN_HYSTERESIS = 8
STOP_HYSTERESIS = 9
SMOOTHING = 10  # tanh sharpness of the stage changes [1/rad]
VISCOUS_DAMPING = 11  # [N m s/rad]
HYSTERESIS_SPEED_SCALE = 12  # v_s of the friction's tanh [rad/s]
# derived (set by :func:`pack`)
INV_SPEED_SCALE = 13  # 1 / v_s
WIDTH = 14

_KEYS = {
    PRE_STIFFNESS: "pre_stiffness",
    MAIN_STIFFNESS: "main_stiffness",
    STOP_STIFFNESS: "stop_stiffness",
    DRIVE_PRE_ANGLE: "drive_pre_angle",
    DRIVE_STOP_ANGLE: "drive_stop_angle",
    COAST_PRE_ANGLE: "coast_pre_angle",
    COAST_STOP_ANGLE: "coast_stop_angle",
    PRE_HYSTERESIS: "pre_hysteresis",
    MAIN_HYSTERESIS: "main_hysteresis",
    STOP_HYSTERESIS: "stop_hysteresis",
    SMOOTHING: "smoothing",
    VISCOUS_DAMPING: "viscous_damping",
    HYSTERESIS_SPEED_SCALE: "hysteresis_speed_scale",
}


def pack(values: dict) -> list[float]:
    """The kernel row of a resolved damper's SI ``values``."""
    row = [0.0] * WIDTH
    for slot, key in _KEYS.items():
        row[slot] = values[key]
    row[INV_SPEED_SCALE] = 1.0 / row[HYSTERESIS_SPEED_SCALE]
    return row


@njit(cache=True, error_model="numpy", inline="always")
def spring(phi, par, i):
    """(spring torque, tangent stiffness, hysteresis height) of damper row ``i`` at twist phi."""
    kp = par[i, PRE_STIFFNESS]
    km = par[i, MAIN_STIFFNESS]
    ks = par[i, STOP_STIFFNESS]
    dp = par[i, DRIVE_PRE_ANGLE]
    ds = par[i, DRIVE_STOP_ANGLE]
    cp = par[i, COAST_PRE_ANGLE]
    cs = par[i, COAST_STOP_ANGLE]
    sig = par[i, SMOOTHING]
    d1 = km - kp
    d2 = ks - km
    r_dp, s_dp = smooth_ramp_step(phi - dp, sig)
    r_cp, s_cp = smooth_ramp_step(-phi - cp, sig)
    r_ds, s_ds = smooth_ramp_step(phi - ds, sig)
    r_cs, s_cs = smooth_ramp_step(-phi - cs, sig)
    torque = kp * phi + d1 * (r_dp - r_cp) + d2 * (r_ds - r_cs)
    s1 = s_dp + s_cp
    s2 = s_ds + s_cs
    stiffness = kp + d1 * s1 + d2 * s2
    h_pre = par[i, PRE_HYSTERESIS]
    h_main = par[i, MAIN_HYSTERESIS]
    height = h_pre + (h_main - h_pre) * s1 + (par[i, STOP_HYSTERESIS] - h_main) * s2
    return torque, stiffness, height


@njit(cache=True, error_model="numpy", inline="always")
def evaluate(y, n, idx, par, torque):
    """Add every damper's torques to ``torque``; returns (viscous power, hysteresis power,
    twist of the last damper)."""
    p_visc = 0.0
    p_hyst = 0.0
    twist = 0.0
    for i in range(idx.shape[0]):
        a = idx[i, 0]
        b = idx[i, 1]
        phi = y[a] - y[b]
        rate = y[n + a] - y[n + b]
        tq_spring, _, height = spring(phi, par, i)
        friction = 0.5 * height * math.tanh(rate * par[i, INV_SPEED_SCALE])
        c = par[i, VISCOUS_DAMPING]
        tq = tq_spring + friction + c * rate
        torque[a] -= tq
        torque[b] += tq
        p_visc += c * rate * rate
        p_hyst += friction * rate
        twist = phi
    return p_visc, p_hyst, twist


def energy(y, idx, par) -> float:
    """Stored energy of every damper [J]: quadrature of its spring curve from zero twist (the
    compiled curve: a call from Python costs well under a microsecond, its py_func ~10)."""
    from scipy.integrate import quad

    total = 0.0
    for row, (a, b) in enumerate(idx):
        phi = y[a] - y[b]

        def curve(x, row=row):
            return spring(x, par, row)[0]

        total += quad(curve, 0.0, phi, epsabs=1e-9, limit=200)[0]
    return total
