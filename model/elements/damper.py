"""Staged clutch torsional damper: spring curve, hysteresis and viscous damping.

Law (study, "Clutch model", Figure 4): the spring torque of :func:`damper_spring_torque`
(pre-stage, main stage, spacer-pin stage, tanh-smoothed), a friction torque
(H(φ)/2) tanh(Δω/v_s) of the stage's hysteresis height H, and viscous damping c Δω.
Energy: the integral of the spring curve (quadrature). Linearised (``model.linear``): the tangent
stiffness at the operating twist, hysteresis as an equivalent loss factor.

Properties: pre_stiffness, main_stiffness, stop_stiffness [N m/rad]; drive_pre_angle,
drive_stop_angle, coast_pre_angle, coast_stop_angle [rad] (magnitudes); pre_hysteresis,
main_hysteresis, stop_hysteresis [N m] (loop heights); smoothing [1/rad]; viscous_damping
[N m s/rad]; hysteresis_speed_scale [rad/s].

Kernel slots of a damper row (``par[i, SLOT]``):
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from .base import ElementType, LinearSpring, Property, two_node_coupling
from .jit import compiled_law
from .laws import smooth_ramp, smooth_step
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
@compiled_law()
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


@compiled_law(inline="always")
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
        x = rate * par[i, INV_SPEED_SCALE]
        # tanh saturated beyond |x| > 20, where it is ±1 exactly (1 − 8.5e-18 rounds to 1): the
        # call skipped in about half of a run-up's right-hand sides, the result bit for bit
        if x > 20.0:
            sign = 1.0
        elif x < -20.0:
            sign = -1.0
        else:
            sign = math.tanh(x)
        friction = 0.5 * height * sign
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


# ---- NumPy law (the linear model) -----------------------------------------------------------
class DamperCurve(NamedTuple):
    """One staged curve of the damper: a value per stage and the stage angles.

    ``pre``, ``main``, ``stop``: the stiffness [N m/rad] of the spring curve, or the loop
    height [N m] of the hysteresis curve, in the pre-stage (between −``coast_pre`` and
    +``drive_pre``), the main stage (up to +``drive_stop`` / −``coast_stop``) and the spacer-pin
    stage beyond. Angles are magnitudes [rad]; transitions are tanh-smoothed with
    ``sharpness`` [1/rad].
    """

    pre: float
    main: float
    stop: float
    drive_pre: float
    drive_stop: float
    coast_pre: float
    coast_stop: float
    sharpness: float


def damper_spring_torque(twist, curve: DamperCurve):
    """Spring torque [N m] of the staged clutch damper at ``twist`` [rad] (disc minus hub).

    Study, section "Clutch model" (Figure 4): pre-stage stiffness ``curve.pre`` between
    −``coast_pre`` and +``drive_pre``, main stage up to +``drive_stop`` / −``coast_stop``, then the
    spacer-pin stage ``curve.stop`` (the gearbox input shaft), stiffness in N m/rad. The torque is
    the integral of the smoothed piecewise-constant stiffness (:func:`damper_stiffness`).
    """
    c = curve
    return (
        c.pre * twist
        + (c.main - c.pre)
        * (
            smooth_ramp(twist - c.drive_pre, c.sharpness)
            - smooth_ramp(-twist - c.coast_pre, c.sharpness)
        )
        + (c.stop - c.main)
        * (
            smooth_ramp(twist - c.drive_stop, c.sharpness)
            - smooth_ramp(-twist - c.coast_stop, c.sharpness)
        )
    )


def _staged(twist, c: DamperCurve):
    """The smoothed piecewise-constant value of ``c`` per stage at ``twist``."""
    return (
        c.pre
        + (c.main - c.pre)
        * (
            smooth_step(twist - c.drive_pre, c.sharpness)
            + smooth_step(-twist - c.coast_pre, c.sharpness)
        )
        + (c.stop - c.main)
        * (
            smooth_step(twist - c.drive_stop, c.sharpness)
            + smooth_step(-twist - c.coast_stop, c.sharpness)
        )
    )


def damper_stiffness(twist, curve: DamperCurve):
    """Tangent stiffness d(torque)/d(twist) [N m/rad] of :func:`damper_spring_torque`."""
    return _staged(twist, curve)


def damper_hysteresis(twist, curve: DamperCurve):
    """Hysteresis torque [N m] (loop height: twice the friction torque) at ``twist``, of the
    hysteresis curve (:func:`hysteresis_curve`: the loop heights per stage)."""
    return _staged(twist, curve)


def hysteresis_loss_factor(hysteresis, stiffness, amplitude):
    """Equivalent loss factor of Coulomb friction ``hysteresis``/2 beside a spring.

    Harmonic balance of a friction torque T_f = H/2 over a cycle of twist amplitude A dissipates
    4 T_f A; a hysteretic spring with loss factor η dissipates π η k A²; so η = 4 T_f/(π k A)
    (e.g. Den Hartog, "Forced vibrations with combined Coulomb and viscous friction", 1931).
    """
    return 4.0 * (0.5 * hysteresis) / (math.pi * stiffness * amplitude)


# ---- linearisation ----------------------------------------------------------------------------
def spring_curve(e) -> DamperCurve:
    """The spring curve of damper element ``e`` (stiffness per stage, N m/rad)."""
    return DamperCurve(
        e["pre_stiffness"],
        e["main_stiffness"],
        e["stop_stiffness"],
        e["drive_pre_angle"],
        e["drive_stop_angle"],
        e["coast_pre_angle"],
        e["coast_stop_angle"],
        e["smoothing"],
    )


def hysteresis_curve(e) -> DamperCurve:
    """The hysteresis curve of damper element ``e`` (loop height per stage, N m)."""
    return spring_curve(e)._replace(
        pre=e["pre_hysteresis"], main=e["main_hysteresis"], stop=e["stop_hysteresis"]
    )


def operating_twist(e, torque: float) -> float:
    """Twist [rad] of the staged damper spring that carries ``torque`` [N m] (static curve)."""
    from torsion.numerics import brentq

    curve = spring_curve(e)

    def residual(phi: float) -> float:
        return float(damper_spring_torque(phi, curve)) - torque

    lo, hi = -0.2, 0.2
    while residual(lo) > 0:
        lo *= 2
    while residual(hi) < 0:
        hi *= 2
    return brentq(residual, lo, hi, xtol=1e-12)


def operating_twists(e, torques: np.ndarray) -> np.ndarray:
    """:func:`operating_twist` for many torques at once: the spring curve is monotone, so
    a bracket doubled outwards and bisected to 1e-13 rad (brentq's ``xtol`` 1e-12 in the scalar
    version; the two agree to ~1e-12 rad)."""
    curve = spring_curve(e)
    torques = np.asarray(torques, dtype=float)

    def residual(phi):
        return damper_spring_torque(phi, curve) - torques

    lo = np.full(torques.shape, -0.2)
    hi = np.full(torques.shape, 0.2)
    for _ in range(60):
        low = residual(lo) > 0
        if not low.any():
            break
        lo = np.where(low, 2 * lo, lo)
    for _ in range(60):
        high = residual(hi) < 0
        if not high.any():
            break
        hi = np.where(high, 2 * hi, hi)
    # safeguarded Newton (the tangent stiffness is positive): a step leaving the bracket is
    # replaced by bisection; converged when every bracket or step is below 1e-13 rad
    phi = 0.5 * (lo + hi)
    for _ in range(200):
        r = residual(phi)
        hi = np.where(r > 0, phi, hi)
        lo = np.where(r > 0, lo, phi)
        step = r / damper_stiffness(phi, curve)
        new = phi - step
        inside = (new >= lo) & (new <= hi)
        new = np.where(inside, new, 0.5 * (lo + hi))
        done = (np.abs(new - phi) < 1e-13) | (hi - lo < 1e-13)
        phi = new
        if done.all():
            break
    return phi


def stage(e, twist: float) -> str:
    """The stage (pre, main, stop) the damper is in at ``twist`` [rad]."""
    if twist > e["drive_stop_angle"] or twist < -e["coast_stop_angle"]:
        return "stop"
    if twist > e["drive_pre_angle"] or twist < -e["coast_pre_angle"]:
        return "main"
    return "pre"


def linearize(e, context) -> LinearSpring:
    """The tangent stiffness at the twist that carries the mean torque, the viscous damping, and
    the hysteresis as an equivalent loss factor at the context's twist amplitude."""
    twist = operating_twist(e, context.torque)
    curve = spring_curve(e)
    k = float(damper_stiffness(twist, curve))
    hysteresis = float(damper_hysteresis(twist, hysteresis_curve(e)))
    loss = 0.0
    if context.damper_twist_amplitude > 0:
        loss = hysteresis_loss_factor(hysteresis, k, context.damper_twist_amplitude)
    return LinearSpring(
        two_node_coupling(e.nodes),
        k,
        e["viscous_damping"],
        loss_factor=loss,
        state=f"{stage(e, twist)} stage, twist {math.degrees(twist):.2f} deg",
    )


def sweep(e, torques, vehicle_speeds, amplitude) -> dict:
    """The tangent stiffness (and loss factor, for a positive ``amplitude``) at each torque."""
    twist = operating_twists(e, torques)
    curve = spring_curve(e)
    k = damper_stiffness(twist, curve)
    columns = {"stiffness": k}
    if amplitude > 0:
        hysteresis = damper_hysteresis(twist, hysteresis_curve(e))
        columns["loss_factor"] = hysteresis_loss_factor(hysteresis, k, amplitude)
    return columns


ELEMENT = ElementType(
    name="damper",
    summary="the staged clutch damper: pre/main/stop stiffness, drive/coast angles, "
    "hysteresis per stage, smoothing, viscous_damping",
    properties={
        "pre_stiffness": Property("N*m/rad", required=True),
        "main_stiffness": Property("N*m/rad", required=True),
        "stop_stiffness": Property("N*m/rad", required=True),
        "drive_pre_angle": Property("rad", required=True),
        "drive_stop_angle": Property("rad", required=True),
        "coast_pre_angle": Property("rad", required=True),
        "coast_stop_angle": Property("rad", required=True),
        "pre_hysteresis": Property("N*m", default=0.0),
        "main_hysteresis": Property("N*m", default=0.0),
        "stop_hysteresis": Property("N*m", default=0.0),
        "smoothing": Property("1/rad", default=1000.0),
        "viscous_damping": Property("N*m*s/rad", default=0.0),
        "hysteresis_speed_scale": Property("rad/s", default=0.1),
    },
    linearize=linearize,
    sweep=sweep,
    kernel_row=lambda values, inertias, step_s: pack(values),
    width=WIDTH,
    energy=lambda y, rows, n: energy(y, rows.idx, rows.par),
)
