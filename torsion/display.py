"""The one number formatter of what the workbench shows (issue 27): console, report, figure labels.

A value is shown to :data:`DIGITS` significant digits, never in exponent notation within the
range engineers read (``20880``, ``413.3``, ``0.4347``), in the parameter's display unit (the unit
its parameter set gives it: Nm/deg, not N*m/rad). A standard error is shown to the decimals of
the value it belongs to (``413.3 ± 12.4``), so both read alike. A missing value is "–".
"""

from __future__ import annotations

import math
from typing import Any

DIGITS = 4
MISSING = "–"


def _finite(value: Any) -> float | None:
    try:
        x = float(value)
    except (TypeError, ValueError):
        return None
    return x if math.isfinite(x) else None


def decimals(value: float, digits: int = DIGITS) -> int:
    """The decimals that show ``value`` to ``digits`` significant digits (0 for large values)."""
    if value == 0:
        return digits - 1
    return max(0, digits - 1 - math.floor(math.log10(abs(value))))


def number(value: Any, digits: int = DIGITS) -> str:
    """``value`` to ``digits`` significant digits: ``20875.8`` -> "20880", ``413.28`` -> "413.3",
    ``0.43472`` -> "0.4347"; exponent notation only below 1e-4 and from 1e9; "–" when missing."""
    x = _finite(value)
    if x is None:
        return MISSING
    if x != 0 and (abs(x) < 1e-4 or abs(x) >= 1e9):
        return f"{x:.{digits - 1}e}"
    if x == 0:
        return "0"
    exponent = math.floor(math.log10(abs(x)))
    rounded = round(x, digits - 1 - exponent)
    if rounded != 0 and math.floor(math.log10(abs(rounded))) > exponent:  # 999.96 -> 1000
        exponent += 1
    return f"{rounded:.{max(0, digits - 1 - exponent)}f}"


def with_sd(value: Any, sd: Any, unit: str = "", digits: int = DIGITS) -> str:
    """ "413.3 ± 12.4 Nm/deg": the value to ``digits`` significant digits, its standard error to
    the same decimals (at least 2 significant digits of it)."""
    x, s = _finite(value), _finite(sd)
    text = number(x, digits)
    if x is not None and s is not None:
        places = decimals(x, digits) if x != 0 else decimals(s, 2)
        if s > 0:
            places = max(places, decimals(s, 2))
        text += f" ± {s:.{places}f}"
    return f"{text} {unit}".rstrip() if unit else text


def change(value: Any, start: Any) -> str:
    """The relative change from ``start`` as a signed percentage to 1 decimal ("+9.0 %")."""
    x, x0 = _finite(value), _finite(start)
    if x is None or not x0:
        return MISSING
    return f"{100.0 * (x / x0 - 1.0):+.1f} %"
