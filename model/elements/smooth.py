"""Scalar tanh smoothing used by the compiled element laws (numba; the numpy forms for the
linear model are :func:`torsion.model.elements.smooth_step` and ``smooth_ramp``)."""

from __future__ import annotations

import math

import numpy as np

from .jit import compiled_law

LOG2 = math.log(2.0)


@compiled_law(inline="always")
def smooth_step(x, s):
    """½(1 + tanh(s x)), with the exact saturated value beyond |s x| > 20 (tanh(20) = 1 − 8e-18)."""
    z = s * x
    if z > 20.0:
        return 1.0
    if z < -20.0:
        return 0.0
    # ½(1 + tanh z) = 1 / (1 + e^{-2z}): one exponential, cheaper than tanh
    return 1.0 / (1.0 + math.exp(-2.0 * z))


@compiled_law(inline="always")
def smooth_ramp_step(x, s, inv_s):
    """(:func:`smooth_ramp`, :func:`smooth_step`) of the same argument from one exponential:
    with e = exp(−2|s x|), tanh|s x| = (1 − e)/(1 + e) and
    ln cosh(s x) = |s x| + ln(1 + e) − ln 2. ``inv_s`` = 1/s (precomputed: no division)."""
    z = s * x
    if z > 20.0:
        return 0.5 * (x + (z - LOG2) * inv_s), 1.0
    if z < -20.0:
        return 0.5 * (x + (-z - LOG2) * inv_s), 0.0
    az = abs(z)
    e = math.exp(-2.0 * az)
    inv = 1.0 / (1.0 + e)
    step = inv if z >= 0.0 else e * inv  # ½(1 + tanh z)
    return 0.5 * (x + (az + math.log1p(e) - LOG2) * inv_s), step


# ln(1 + e^{-2a}) of a = |s x| <= 20 tabulated for :func:`tabulated_ramp_step` (issue 29): cubic
# Hermite cells of 1/SOFTPLUS_CELLS_PER_UNIT from the function's values and slopes; the ramp's
# slope (the step) is the derivative of the same cubic, so a law built from the pair stays
# conservative. Error: below 4e-10 in ln(1 + e^{-2a}) and 1e-7 in the step (``tests/model``).
SOFTPLUS_CELLS_PER_UNIT = 64
SOFTPLUS_RANGE = 20.0


def softplus_table(cells_per_unit=SOFTPLUS_CELLS_PER_UNIT, end=SOFTPLUS_RANGE) -> np.ndarray:
    """(cells, 4) cubic coefficients of ln(1 + e^{-2a}) over a in [0, ``end``]: cell j spans
    [j, j + 1]/cells_per_unit, the value c0 + t (c1 + t (c2 + t c3)) at its fraction t."""
    cells = round(end * cells_per_unit)
    a = np.arange(cells + 1) / cells_per_unit
    e = np.exp(-2.0 * a)
    f = np.log1p(e)
    g = -2.0 * e / (1.0 + e) / cells_per_unit  # slope per unit of a cell's fraction
    f0, f1, g0, g1 = f[:-1], f[1:], g[:-1], g[1:]
    table = np.stack((f0, g0, 3.0 * (f1 - f0) - 2.0 * g0 - g1, 2.0 * (f0 - f1) + g0 + g1), axis=1)
    return np.ascontiguousarray(table)


SOFTPLUS = softplus_table()
_SOFTPLUS_CELLS = SOFTPLUS.shape[0]


@compiled_law(inline="always")
def tabulated_ramp_step(x, s, inv_s):
    """:func:`smooth_ramp_step` from one table look-up (the gear meshes' backlash):
    with a = |s x|, ln cosh(s x) = a + ln(1 + e^{-2a}) − ln 2 and tanh a = 1 + d/da ln(1 + e^{-2a}),
    ln(1 + e^{-2a}) from the cubic cells of :data:`SOFTPLUS` (no exp, no log1p, no division;
    within 4e-10/s of the exact ramp and 1e-7 of the exact step). Saturated beyond |s x| > 20
    (ln(1 + e^-40) = 4e-18). ``inv_s`` = 1/s (precomputed)."""
    z = s * x
    if z > 20.0:
        return 0.5 * (x + (z - LOG2) * inv_s), 1.0
    if z < -20.0:
        return 0.5 * (x + (-z - LOG2) * inv_s), 0.0
    az = abs(z)
    u = az * SOFTPLUS_CELLS_PER_UNIT
    cell = np.trunc(u)  # int(u) as a float: the fraction without an int -> float round trip
    if cell >= _SOFTPLUS_CELLS:
        cell = _SOFTPLUS_CELLS - 1.0
    t = u - cell
    j = int(cell)
    c1 = SOFTPLUS[j, 1]
    c2 = SOFTPLUS[j, 2]
    c3 = SOFTPLUS[j, 3]
    f = SOFTPLUS[j, 0] + t * (c1 + t * (c2 + t * c3))
    tanh_a = 1.0 + (c1 + t * (2.0 * c2 + 3.0 * t * c3)) * SOFTPLUS_CELLS_PER_UNIT
    step = 0.5 * (1.0 + tanh_a) if z >= 0.0 else 0.5 * (1.0 - tanh_a)  # ½(1 + tanh z)
    return 0.5 * (x + (az + f - LOG2) * inv_s), step


@compiled_law(inline="always")
def smooth_ramp(x, s):
    """½(x + ln cosh(s x)/s): a smoothed max(x, 0), the integral of :func:`smooth_step`."""
    z = abs(s * x)
    if z > 20.0:  # ln(1 + e^-40) = 4e-18
        return 0.5 * (x + (z - LOG2) / s)
    return 0.5 * (x + (z + math.log1p(math.exp(-2.0 * z)) - LOG2) / s)
