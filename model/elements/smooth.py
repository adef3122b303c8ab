"""Scalar tanh smoothing used by the compiled element laws (numba; the numpy forms for the
linear model are :func:`torsion.model.elements.smooth_step` and ``smooth_ramp``)."""

from __future__ import annotations

import math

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


@compiled_law(inline="always")
def smooth_ramp(x, s):
    """½(x + ln cosh(s x)/s): a smoothed max(x, 0), the integral of :func:`smooth_step`."""
    z = abs(s * x)
    if z > 20.0:  # ln(1 + e^-40) = 4e-18
        return 0.5 * (x + (z - LOG2) / s)
    return 0.5 * (x + (z + math.log1p(math.exp(-2.0 * z)) - LOG2) / s)
