"""Gear-mesh element: time-varying stiffness, backlash and oil squeeze on the line of action.

Law (study, "Gear mesh model"; reconstruction 4): potential ½ k(φ) f_b(δ)² with
δ = r_a θ_a − r_b θ_b, f_b the tanh-smoothed backlash dead zone, k(φ) the time-varying mesh
stiffness (a smoothed rectangular wave between ⌊ε⌋ and ⌊ε⌋+1 tooth pairs, mean = the table
value) of the mesh phase φ = z θ_a/2π; mesh damping c δ̇ in contact, oil squeeze μ B H³ δ̇ / h³
inside the backlash (film h = b/2 − |δ|, floored). The kernel evaluates k(φ) and f_b from
cubic tables of these laws (:func:`tabulated_wave`, ``smooth.tabulated_ramp_step``; within
3e-8 of a tooth pair's stiffness and 4e-10/sharpness of the ramp), with their slopes from
the same cubics, so the mesh stays conservative. Linearised (``model.linear``): k r² at the mean
stiffness, past the backlash.

Properties: stiffness [N/m] on the line of action; base_radius_from and base_radius_to [m] (or
ratio = the to/from speed ratio's inverse, r_to/r_from); backlash [m]; damping [N s/m] or
damping_ratio (of the equivalent mass on the line of action); teeth_from; contact ratios; the oil
squeeze: oil_viscosity [Pa s], squeeze_width and squeeze_length [m], min_film_thickness [m].

Kernel slots of a mesh row (``par[i, SLOT]``):
"""

from __future__ import annotations

import math

import numpy as np

from .base import (
    ElementType,
    LinearSpring,
    Property,
    check_one_radius_or_ratio,
    check_positive_stiffness,
    damping_from_ratio,
    derive_gear_radii,
    gear_speed_ratio,
)
from .jit import compiled_law
from .smooth import smooth_step, tabulated_ramp_step

RADIUS_FROM = 0  # base radius r_a [m]
RADIUS_TO = 1  # base radius r_b [m]
STIFFNESS = 2  # mean mesh stiffness [N/m]
DAMPING = 3  # mesh damping [N s/m]
HALF_BACKLASH = 4  # b/2 [m]
TEETH = 5  # teeth z of the driving gear (mesh order of θ_a)
CONTACT_RATIO = 6  # total contact ratio ε
WAVE_SHARPNESS = 7  # tanh sharpness of the tooth-pair change, per mesh period
BACKLASH_SHARPNESS = 8  # tanh sharpness of the dead zone [1/m]
SQUEEZE = 9  # μ B H³ [N s m]
FILM_FLOOR = 10  # smallest squeeze film [m]
# derived (set by :func:`pack`)
WHOLE_PAIRS = 11  # ⌊ε⌋
EXTRA_PAIR = 12  # ε − ⌊ε⌋, the share of the mesh period with one more pair in contact
PER_PAIR = 13  # stiffness of one tooth pair, k / ε [N/m]
PHASE_PER_RAD = 14  # z / 2π, mesh periods per radian of θ_a
WAVE_SHIFT = 15  # exp(−sharpness (ε − ⌊ε⌋)), the shift between the wave's two edges
INV_WAVE_SHIFT = 16  # exp(+sharpness (ε − ⌊ε⌋)) = 1 / WAVE_SHIFT
INV_BACKLASH_SHARPNESS = 17  # 1 / BACKLASH_SHARPNESS [m] (0 without backlash)
SQUEEZE_AT_FLOOR = 18  # μ B H³ / FILM_FLOOR³, the squeeze damping at the floored film [N s/m]
WAVE_SLOPE = 19  # PER_PAIR · WAVE_POINTS · PHASE_PER_RAD: d k/d θ_a per unit of a cell's t
# the stiffness wave tabulated over one mesh period (:func:`wave_table`): from slot WAVE_TABLE,
# 4 cubic coefficients per cell, WAVE_POINTS cells of the wave's offset d in [-1/2, 1/2)
WAVE_TABLE = 20
WAVE_POINTS = 1024
WIDTH = WAVE_TABLE + 4 * WAVE_POINTS

WAVE_SHARPNESS_DEFAULT = 50.0


def squeeze_coefficient(values: dict) -> float:
    return values["oil_viscosity"] * values["squeeze_width"] * values["squeeze_length"] ** 3


def film_floor(values: dict, m_eq: float, step_s: float) -> float:
    """Explicit RK4 is stable for a damper c on m_eq if h c / m_eq < 2.78: the squeeze film floor
    is raised to keep c(h) below m_eq / h (reconstruction 4: clamp h >= ~10 µm)."""
    coef = squeeze_coefficient(values)
    if not coef:
        return 0.0
    return max(values["min_film_thickness"], (coef * step_s / m_eq) ** (1.0 / 3.0))


def pack(values: dict, inertia_from: float, inertia_to: float, floor_step_s: float) -> list[float]:
    """The kernel row of a resolved mesh's SI ``values``; ``floor_step_s`` sets the film floor."""
    m_eq = 1.0 / (
        values["base_radius_from"] ** 2 / inertia_from + values["base_radius_to"] ** 2 / inertia_to
    )
    half = 0.5 * values["backlash"]
    row = [0.0] * WIDTH
    row[RADIUS_FROM] = values["base_radius_from"]
    row[RADIUS_TO] = values["base_radius_to"]
    row[STIFFNESS] = values["stiffness"]
    row[DAMPING] = values["damping"]
    row[HALF_BACKLASH] = half
    row[TEETH] = values["teeth_from"]
    row[CONTACT_RATIO] = values["total_contact_ratio"]
    row[WAVE_SHARPNESS] = WAVE_SHARPNESS_DEFAULT
    row[BACKLASH_SHARPNESS] = 10.0 / half if half > 0 else 0.0
    row[SQUEEZE] = squeeze_coefficient(values)
    row[FILM_FLOOR] = film_floor(values, m_eq, floor_step_s)
    eps = row[CONTACT_RATIO]
    row[WHOLE_PAIRS] = math.floor(eps) if eps > 0 else 0.0
    row[EXTRA_PAIR] = eps - row[WHOLE_PAIRS] if eps > 0 and row[TEETH] > 0 else 0.0
    row[PER_PAIR] = row[STIFFNESS] / eps if eps > 0 else 0.0
    row[PHASE_PER_RAD] = row[TEETH] / (2.0 * math.pi)
    row[WAVE_SHIFT] = math.exp(-row[WAVE_SHARPNESS] * row[EXTRA_PAIR])
    row[INV_WAVE_SHIFT] = math.exp(row[WAVE_SHARPNESS] * row[EXTRA_PAIR])
    row[INV_BACKLASH_SHARPNESS] = 1.0 / row[BACKLASH_SHARPNESS] if half > 0 else 0.0
    floor = row[FILM_FLOOR]
    row[SQUEEZE_AT_FLOOR] = row[SQUEEZE] / (floor * floor * floor) if floor > 0 else 0.0
    row[WAVE_SLOPE] = row[PER_PAIR] * WAVE_POINTS * row[PHASE_PER_RAD]
    row[WAVE_TABLE:] = wave_table(row[EXTRA_PAIR], row[WAVE_SHARPNESS]).ravel().tolist()
    return row


def square_wave(d, extra, sharp):
    """The smoothed tooth-pair wave of :func:`_wave` (its ``square``, between 0 and 1 pair on
    top of the whole pairs) and its derivative d square / d d, at offsets ``d`` in [-1/2, 1/2]
    of a mesh period from the middle of the extra pair's contact (NumPy, exact tanh)."""
    d = np.asarray(d, dtype=float)
    a = np.tanh(sharp * (d + 0.5 * extra))
    b = np.tanh(sharp * (d - 0.5 * extra))
    return 0.5 * (a - b), 0.5 * sharp * ((1.0 - a * a) - (1.0 - b * b))


def wave_table(extra, sharp, points=WAVE_POINTS) -> np.ndarray:
    """(points, 4) cubic coefficients of the wave over d in [-1/2, 1/2): cell j spans
    [-1/2 + j/points, -1/2 + (j+1)/points], square = c0 + t (c1 + t (c2 + t c3)) at its fraction
    t; the cubic Hermite interpolant of the wave's values and slopes at the cells' ends (C¹, the
    wave's own kink at d = ±1/2 at the table's ends). Its error is below 3e-8 of a tooth pair's
    stiffness for the default sharpness (50 per period, 1024 cells; ``tests/model``), and
    the kernel takes d k/d θ from the same cubic, so the mesh stays conservative."""
    if extra <= 0.0:
        return np.zeros((points, 4))
    nodes = -0.5 + np.arange(points + 1) / points
    f, slope = square_wave(nodes, extra, sharp)
    g = slope / points  # slopes per unit of a cell's fraction t
    f0, f1, g0, g1 = f[:-1], f[1:], g[:-1], g[1:]
    return np.stack((f0, g0, 3.0 * (f1 - f0) - 2.0 * g0 - g1, 2.0 * (f0 - f1) + g0 + g1), axis=1)


@compiled_law(inline="always")
def tabulated_wave(theta_a, par, i):
    """(k, d k/d θ_a) of mesh row ``i`` from its tabulated wave (:func:`wave_table`): the
    kernel's stiffness, a cell look-up and a cubic instead of :func:`_wave`'s exponential."""
    extra = par[i, EXTRA_PAIR]
    if extra <= 0.0:
        return par[i, STIFFNESS], 0.0
    phase = par[i, PHASE_PER_RAD] * theta_a
    # float floors (np.floor, np.trunc: the values of math.floor and int, without the int ->
    # float round trip on the way to the fraction)
    d = phase - np.floor(phase) - 0.5 * extra
    if d >= 0.5:
        d -= 1.0
    elif d < -0.5:
        d += 1.0
    u = (d + 0.5) * WAVE_POINTS
    cell = np.trunc(u)
    if cell >= WAVE_POINTS:  # d a rounding below 1/2
        cell = WAVE_POINTS - 1.0
    elif cell < 0.0:
        cell = 0.0
    t = u - cell
    j = int(cell)
    at = WAVE_TABLE + 4 * j
    c1 = par[i, at + 1]
    c2 = par[i, at + 2]
    c3 = par[i, at + 3]
    square = par[i, at] + t * (c1 + t * (c2 + t * c3))
    dsquare = c1 + t * (2.0 * c2 + 3.0 * t * c3)
    return par[i, PER_PAIR] * (par[i, WHOLE_PAIRS] + square), par[i, WAVE_SLOPE] * dsquare


@compiled_law(inline="always")
def stiffness(theta_a, teeth, eps, k_mean, sharp):
    """Time-varying mesh stiffness and its derivative d k / d θ_a."""
    if teeth <= 0.0 or eps <= 0.0:
        return k_mean, 0.0
    whole = math.floor(eps)
    extra = eps - whole
    return _wave(
        theta_a,
        whole,
        extra,
        k_mean / eps,
        teeth / (2.0 * math.pi),
        k_mean,
        sharp,
        math.exp(-sharp * extra),
        math.exp(sharp * extra),
    )


@compiled_law(inline="always")
def _wave(theta_a, whole, extra, per_pair, per_rad, k_mean, sharp, shift, inv_shift):
    if extra <= 0.0:
        return k_mean, 0.0
    phase = per_rad * theta_a
    d = phase - math.floor(phase) - 0.5 * extra
    if d >= 0.5:
        d -= 1.0
    elif d < -0.5:
        d += 1.0
    if sharp * (1.0 + extra) < 300.0:
        # both steps ½(1 + tanh z) = 1/(1 + e^{-2z}) of z = sharp (d ± extra/2) from one
        # exponential, e^{-2z} = e^{-2 sharp d} e^{∓ sharp extra}, and one division: 2/p_a and
        # 2/p_b as p_b (2/(p_a p_b)) and p_a (2/(p_a p_b)) (the product stays below e^600)
        common = math.exp(-2.0 * sharp * d)
        pa = 1.0 + common * shift
        pb = 1.0 + common * inv_shift
        two_over = 2.0 / (pa * pb)
        a = pb * two_over - 1.0
        b = pa * two_over - 1.0
    else:
        a = 2.0 * smooth_step(d + 0.5 * extra, sharp) - 1.0
        b = 2.0 * smooth_step(d - 0.5 * extra, sharp) - 1.0
    square = 0.5 * (a - b)
    dsquare = 0.5 * sharp * ((1.0 - a * a) - (1.0 - b * b))
    k = per_pair * (whole + square)
    dk = per_pair * dsquare * per_rad
    return k, dk


@compiled_law(inline="always")
def _row(theta_a, theta_b, omega_a, omega_b, par, i):
    """Mesh row ``i`` at the angles and speeds of its two inertias: (torque taken from a, torque
    given to b, contact damping power, squeeze power)."""
    ra = par[i, RADIUS_FROM]
    rb = par[i, RADIUS_TO]
    c = par[i, DAMPING]
    delta = ra * theta_a - rb * theta_b
    rate = ra * omega_a - rb * omega_b
    half = par[i, HALF_BACKLASH]
    kmesh, dk = tabulated_wave(theta_a, par, i)
    if half > 0.0:
        sb = par[i, BACKLASH_SHARPNESS]
        inv_sb = par[i, INV_BACKLASH_SHARPNESS]
        r1, s1 = tabulated_ramp_step(delta - half, sb, inv_sb)
        r2, s2 = tabulated_ramp_step(-delta - half, sb, inv_sb)
        fb = r1 - r2
        contact = s1 + s2
    else:
        fb = delta
        contact = 1.0
    force = kmesh * fb * contact + c * contact * rate
    p_contact = c * contact * rate * rate
    p_squeeze = 0.0
    squeeze = par[i, SQUEEZE]
    if squeeze > 0.0 and half > 0.0 and contact != 1.0:
        # (in full contact the squeeze term is c_sq (1 − contact) = 0: skipped)
        film = half - abs(delta)
        if film < par[i, FILM_FLOOR]:
            c_sq = par[i, SQUEEZE_AT_FLOOR] * (1.0 - contact)
        else:
            c_sq = squeeze / (film * film * film) * (1.0 - contact)
        force += c_sq * rate
        p_squeeze = c_sq * rate * rate
    return force * ra + 0.5 * dk * fb * fb, force * rb, p_contact, p_squeeze


@compiled_law()
def row_law(theta_a, theta_b, omega_a, omega_b, par, i):
    """:func:`_row` compiled once, not inlined: the kernel specialised to a network
    (:mod:`torsion.model.specialised_kernel`) calls it for each of its meshes (one compiled
    copy of the law instead of one inlined per mesh: compile time)."""
    return _row(theta_a, theta_b, omega_a, omega_b, par, i)


@compiled_law(inline="always")
def evaluate(y, n, idx, par, torque):
    """Add every mesh's torques to ``torque``; returns the viscous and squeeze power."""
    p_visc = 0.0
    for i in range(idx.shape[0]):
        a = idx[i, 0]
        b = idx[i, 1]
        taken, given, p_contact, p_squeeze = _row(y[a], y[b], y[n + a], y[n + b], par, i)
        p_visc += p_contact
        p_visc += p_squeeze
        torque[a] -= taken
        torque[b] += given
    return p_visc


def energy(y, idx, par) -> float:
    """Stored energy ½ k(φ) f_b(δ)² of every mesh [J]."""
    total = 0.0
    for (a, b), p in zip(idx, par, strict=True):
        delta = p[RADIUS_FROM] * y[a] - p[RADIUS_TO] * y[b]
        half = p[HALF_BACKLASH]
        # the kernel's own call, from Python (the compiled law is inlined into the kernel and
        # is not compiled on its own: no extra compile for an energy check)
        kmesh, _ = tabulated_wave.py_func(float(y[a]), p[None, :], 0)
        if half > 0:
            sb = p[BACKLASH_SHARPNESS]
            # the kernel's tabulated ramp (tabulated_ramp_step), the same potential its force has
            inv_sb = p[INV_BACKLASH_SHARPNESS]
            r1, _ = tabulated_ramp_step.py_func(delta - half, sb, inv_sb)
            r2, _ = tabulated_ramp_step.py_func(-delta - half, sb, inv_sb)
            fb = r1 - r2
        else:
            fb = delta
        total += 0.5 * kmesh * fb * fb
    return total


def derive(values: dict, inertias: list[float], where: str) -> None:
    """Both base radii and the ratio; stiffness positive; damping from a damping ratio of the
    equivalent mass on the line of action, 1/m = r_from²/J_from + r_to²/J_to."""
    derive_gear_radii(values, where)
    check_positive_stiffness(values, where)
    damping_from_ratio(
        values,
        lambda: (
            1.0
            / (
                values["base_radius_from"] ** 2 / inertias[0]
                + values["base_radius_to"] ** 2 / inertias[1]
            )
        ),
        where,
    )


def linearize(e, context) -> LinearSpring:
    """The mean mesh stiffness along the line of action, teeth in contact (backlash closed):
    deformation r_from θ_from − r_to θ_to (both in the drive sense)."""
    coupling = {e.nodes[0]: e["base_radius_from"], e.nodes[1]: -e["base_radius_to"]}
    return LinearSpring(coupling, e["stiffness"], e["damping"])


ELEMENT = ElementType(
    name="mesh",
    summary="stiffness [N/m] on the line of action; base_radius_from and base_radius_to [m] (or "
    "ratio = to/from speed ratio); backlash; damping or damping_ratio; teeth_from; contact ratios",
    properties={
        "stiffness": Property("N/m", required=True),
        "base_radius_from": Property("m", required=True),
        "base_radius_to": Property("m"),
        "ratio": Property(""),
        "backlash": Property("m", default=0.0),
        "damping": Property("N*s/m"),
        "damping_ratio": Property(""),
        "teeth_from": Property("", default=0.0),
        "total_contact_ratio": Property("", default=0.0),
        "transverse_contact_ratio": Property("", default=0.0),
        "oil_viscosity": Property("Pa*s", default=0.0),
        "squeeze_width": Property("m", default=0.0),
        "squeeze_length": Property("m", default=0.0),
        "min_film_thickness": Property("m", default=1e-6),
    },
    check=check_one_radius_or_ratio,
    derive=derive,
    speed_ratio=gear_speed_ratio,
    linearize=linearize,
    kernel_row=lambda values, inertias, step_s: pack(values, inertias[0], inertias[1], step_s),
    width=WIDTH,
    energy=lambda y, rows, n: energy(y, rows.idx, rows.par),
)
