"""Small numerical routines on the standard library alone, where importing scipy would cost more
than the work (issue 16, light start-up).

:func:`brentq` is scipy's ``scipy.optimize.brentq`` (Brent's method as in scipy's
``Zeros/brentq.c``: inverse quadratic interpolation or the secant, safeguarded by bisection),
transcribed step for step, so it takes the same steps and returns the same root to the last bit
(checked against scipy in ``tests/startup/test_numerics.py``). Importing scipy.optimize costs
0.2–0.6 s; the modal model needs one root of a damper curve.
"""

from __future__ import annotations

import math

_RTOL = 4 * 2.220446049250313e-16  # scipy's default: 4 machine epsilons


def brentq(f, a, b, args=(), xtol=2e-12, rtol=_RTOL, maxiter=100, disp=True):
    """A root of ``f`` in ``[a, b]`` (``f(a)`` and ``f(b)`` of opposite signs), as scipy's
    ``brentq`` (its ``full_output`` left out: for the root's convergence record, call scipy's)."""
    if not isinstance(args, tuple):
        args = (args,)
    if xtol <= 0:
        raise ValueError(f"xtol too small ({xtol:g} <= 0)")
    if rtol < _RTOL:
        raise ValueError(f"rtol too small ({rtol:g} < {_RTOL:g})")

    def call(x):
        value = float(f(x, *args))
        if math.isnan(value):
            raise ValueError(f"The function value at x={x:f} is NaN; solver cannot continue.")
        return value

    xpre, xcur = float(a), float(b)
    xblk = fblk = spre = scur = 0.0
    fpre, fcur = call(xpre), call(xcur)
    if fpre == 0:
        return xpre
    if fcur == 0:
        return xcur
    if math.copysign(1.0, fpre) == math.copysign(1.0, fcur):
        raise ValueError("f(a) and f(b) must have different signs")
    for _ in range(maxiter):
        if fpre != 0 and fcur != 0 and math.copysign(1.0, fpre) != math.copysign(1.0, fcur):
            xblk, fblk = xpre, fpre
            spre = scur = xcur - xpre
        if abs(fblk) < abs(fcur):
            xpre, xcur, xblk = xcur, xblk, xcur
            fpre, fcur, fblk = fcur, fblk, fcur
        delta = (xtol + rtol * abs(xcur)) / 2
        sbis = (xblk - xcur) / 2
        if fcur == 0 or abs(sbis) < delta:
            return xcur
        if abs(spre) > delta and abs(fcur) < abs(fpre):
            if xpre == xblk:  # interpolate
                stry = -fcur * (xcur - xpre) / (fcur - fpre)
            else:  # extrapolate
                dpre = (fpre - fcur) / (xpre - xcur)
                dblk = (fblk - fcur) / (xblk - xcur)
                stry = -fcur * (fblk * dblk - fpre * dpre) / (dblk * dpre * (fblk - fpre))
            if 2 * abs(stry) < min(abs(spre), 3 * abs(sbis) - delta):  # good short step
                spre, scur = scur, stry
            else:  # bisect
                spre = scur = sbis
        else:  # bisect
            spre = scur = sbis
        xpre, fpre = xcur, fcur
        if abs(scur) > delta:
            xcur += scur
        else:
            xcur += delta if sbis > 0 else -delta
        fcur = call(xcur)
    if disp:
        raise RuntimeError(f"Failed to converge after {maxiter} iterations.")
    return xcur
