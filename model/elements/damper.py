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

import numpy as np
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
INV_SMOOTHING = 14  # 1 / SMOOTHING [rad]
WIDTH = 15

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
    row[INV_SMOOTHING] = 1.0 / row[SMOOTHING]
    return row


# Not inlined into the kernel: it is compiled once anyway (the damper's energy calls it from
# Python), and its four smoothed stages inlined would cost 2 s of the kernel's cold compile.
@njit(cache=True, error_model="numpy", _nrt=False)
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
    inv = par[i, INV_SMOOTHING]
    d1 = km - kp
    d2 = ks - km
    r_dp, s_dp = smooth_ramp_step(phi - dp, sig, inv)
    r_cp, s_cp = smooth_ramp_step(-phi - cp, sig, inv)
    r_ds, s_ds = smooth_ramp_step(phi - ds, sig, inv)
    r_cs, s_cs = smooth_ramp_step(-phi - cs, sig, inv)
    torque = kp * phi + d1 * (r_dp - r_cp) + d2 * (r_ds - r_cs)
    s1 = s_dp + s_cp
    s2 = s_ds + s_cs
    stiffness = kp + d1 * s1 + d2 * s2
    h_pre = par[i, PRE_HYSTERESIS]
    h_main = par[i, MAIN_HYSTERESIS]
    height = h_pre + (h_main - h_pre) * s1 + (par[i, STOP_HYSTERESIS] - h_main) * s2
    return torque, stiffness, height


@njit(cache=True, error_model="numpy", _nrt=False, inline="always")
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


# The energy balance of a streamed run evaluates the initial state's energy once per chunk:
# the last few quadratures are remembered, keyed by the twist and the damper's parameters.
_ENERGY_MEMO: dict = {}
_ENERGY_MEMO_SIZE = 32


def energy(y, idx, par) -> float:
    """Stored energy of every damper [J]: adaptive Gauss-Kronrod quadrature
    (:func:`integrate_curve`) of its spring curve from zero twist (the compiled curve: a call
    from Python costs well under a microsecond, its py_func ~10)."""
    total = 0.0
    for row, (a, b) in enumerate(idx):
        phi = float(y[a] - y[b])
        key = (phi, np.asarray(par[row], dtype=np.float64).tobytes())
        value = _ENERGY_MEMO.get(key)
        if value is None:
            value = integrate_curve(lambda x, row=row: spring(x, par, row)[0], 0.0, phi)
            if len(_ENERGY_MEMO) >= _ENERGY_MEMO_SIZE:
                _ENERGY_MEMO.pop(next(iter(_ENERGY_MEMO)), None)
            _ENERGY_MEMO[key] = value
        total += value
    return total


# Gauss-Kronrod 7-15 rule on [-1, 1] (nodes and weights from QUADPACK's qk15)
_XGK = (
    0.991455371120812639206854697526329,
    0.949107912342758524526189684047851,
    0.864864423359769072789712788640926,
    0.741531185599394439863864773280788,
    0.586087235467691130294144845693013,
    0.405845151377397166906606412076961,
    0.207784955007898467600689403773245,
    0.0,
)
_WGK = (
    0.022935322010529224963732008058970,
    0.063092092629978553290700663189204,
    0.104790010322250183839876322541518,
    0.140653259715525918745189590510238,
    0.169004726639267902826583426598550,
    0.190350578064785409913256402421014,
    0.204432940075298892414161999234649,
    0.209482141084727828012999174891714,
)
_WG = (
    0.129484966168869693270611432679082,
    0.279705391489276667901467771423780,
    0.381830050505118944950369775488975,
    0.417959183673469387755102040816327,
)


def _kronrod(f, a: float, b: float) -> tuple[float, float]:
    """(15-point Kronrod estimate, its difference to the embedded 7-point Gauss rule)."""
    centre = 0.5 * (a + b)
    half = 0.5 * (b - a)
    fc = f(centre)
    kronrod = _WGK[7] * fc
    gauss = _WG[3] * fc
    for j in range(7):
        pair = f(centre - half * _XGK[j]) + f(centre + half * _XGK[j])
        kronrod += _WGK[j] * pair
        if j % 2 == 1:
            gauss += _WG[j // 2] * pair
    return kronrod * half, abs((kronrod - gauss) * half)


def integrate_curve(
    f, a: float, b: float, epsabs: float = 1e-9, epsrel: float = 1.49e-8, limit: int = 200
) -> float:
    """∫_a^b f by globally adaptive Gauss-Kronrod 7-15 (QUADPACK's qag strategy: bisect the
    interval with the largest error estimate until the summed estimate is below
    max(epsabs, epsrel |I|)). The tolerances and the interval limit are those scipy's ``quad``
    was called with before (its import alone costs a quarter of a second at every start)."""
    if a == b:
        return 0.0
    value, error = _kronrod(f, a, b)
    parts = [(error, a, b, value)]
    total, total_error = value, error
    while total_error > max(epsabs, epsrel * abs(total)) and len(parts) < limit:
        worst = max(range(len(parts)), key=lambda i: parts[i][0])
        err, lo, hi, val = parts.pop(worst)
        mid = 0.5 * (lo + hi)
        left, left_err = _kronrod(f, lo, mid)
        right, right_err = _kronrod(f, mid, hi)
        parts += [(left_err, lo, mid, left), (right_err, mid, hi, right)]
        total += left + right - val
        total_error += left_err + right_err - err
    return math.fsum(p[3] for p in parts)
