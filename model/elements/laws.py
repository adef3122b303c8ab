"""Laws several elements share, in NumPy (SI units): the tanh smoothing of stage transitions,
a spring in series with a damper, a vehicle mass seen as an inertia.

Plain numpy/math so that the linear model evaluates them at an operating point (or at many at
once); the compiled forms of the smoothing are :mod:`torsion.model.elements.smooth`.
"""

from __future__ import annotations

import math

import numpy as np

LOG2 = math.log(2.0)


def smooth_step(x, sharpness):
    """tanh-smoothed unit step ½(1 + tanh(σx)); the study's smoothing of stage transitions."""
    return 0.5 * (1.0 + np.tanh(sharpness * x))


def smooth_ramp(x, sharpness):
    """Integral of :func:`smooth_step`: ½(x + ln cosh(σx)/σ), a smoothed max(x, 0).

    ``ln cosh z`` is written as ``|z| + ln(1 + e^{-2|z|}) − ln 2`` so it never overflows.
    """
    z = np.abs(sharpness * x)
    return 0.5 * (x + (z + np.log1p(np.exp(-2.0 * z)) - LOG2) / sharpness)


def maxwell_complex_stiffness(stiffness, series_damping, omega):
    """Complex stiffness k·iωc/(k + iωc) of a spring in series with a damper at ``omega``."""
    if math.isinf(series_damping):
        return complex(stiffness)
    z = 1j * omega * series_damping
    return stiffness * z / (stiffness + z)


def vehicle_equivalent_inertia(mass, radius, coordinate_ratio):
    """Vehicle mass as a rotational inertia at a coordinate ``coordinate_ratio`` × wheel speed."""
    return mass * radius**2 / coordinate_ratio**2
