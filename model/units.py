"""Quantities with units at the edges of the workbench; SI inside.

Parameter files and the command line accept labelled engineering units (``379 Nm/deg``,
``3.5 deg``, ``77.5 mm``, ``650 rpm``). They are parsed with pint, in a registry where the angle is
a dimension of its own: in plain SI (and plain pint) a radian is dimensionless, so ``379 Nm``
would pass for a torsional stiffness and ``650 Hz`` for an engine speed. Here they do not.

Inside, angles are radians, angular speeds rad/s, torsional stiffness N m/rad and so on; the
expected SI unit of every parameter is written with the angle explicit (``N*m/rad``).
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass
from functools import lru_cache

from torsion.errors import TorsionError

# Spellings engineers write, mapped onto the registry's names. Angles get their own dimension.
_ALIASES = {
    "deg": "angle_degree",
    "degree": "angle_degree",
    "degrees": "angle_degree",
    "°": "angle_degree",
    "rad": "angle_radian",
    "radian": "angle_radian",
    "radians": "angle_radian",
    "rev": "angle_revolution",
    "revolution": "angle_revolution",
    "revolutions": "angle_revolution",
    "rpm": "(angle_revolution/minute)",
    "Nm": "(newton*meter)",
    "Nms": "(newton*meter*second)",
    "kNm": "(kilonewton*meter)",
    "t": "tonne",
    "pct": "percent",
    "%": "percent",
}
_TOKEN = re.compile(r"[A-Za-zµμ°%_][A-Za-z0-9µμ°%_]*")
_NUMBER = re.compile(
    r"^\s*(?P<number>[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?|[+-]?(?:inf|nan))\s*(?P<unit>.*?)\s*$",
    re.IGNORECASE,
)


class UnitError(TorsionError, ValueError):
    """A quantity whose number or unit cannot be read, or whose unit has the wrong dimension."""


@lru_cache(maxsize=1)
def registry():
    import pint

    ureg = pint.UnitRegistry(autoconvert_offset_to_baseunit=True)
    ureg.define("angle_radian = [angle]")
    ureg.define("angle_degree = pi / 180 * angle_radian")
    ureg.define("angle_revolution = 2 * pi * angle_radian")
    return ureg


def _normalise(unit_text: str) -> str:
    text = unit_text.strip().replace("·", "*").replace("²", "^2").replace("³", "^3")
    # "kg m2" -> "kg m^2" (the exponent written without a caret)
    text = re.sub(r"(?<=[A-Za-z])(\d+)", r"^\1", text)

    def swap(match: re.Match) -> str:
        word = match.group(0)
        return _ALIASES.get(word, word)

    return _TOKEN.sub(swap, text)


@lru_cache(maxsize=512)
def _unit(unit_text: str):
    """(factor to SI-with-radians, dimensionality) of a unit written by a user."""
    ureg = registry()
    if not unit_text.strip():
        return 1.0, ureg.dimensionless.dimensionality
    try:
        q = ureg.parse_expression(_normalise(unit_text))
    except Exception as exc:  # pint raises several types for a bad unit
        raise UnitError(f"unknown unit {unit_text!r} ({exc})") from None
    if not hasattr(q, "to_base_units"):
        raise UnitError(f"{unit_text!r} is a number, not a unit")
    base = q.to_base_units()
    return float(base.magnitude), base.dimensionality


def dimension_text(unit_text: str) -> str:
    """A readable dimension of a unit, for error messages (``[mass] * [length] ** 2 / …``)."""
    return str(_unit(unit_text)[1])


def same_dimension(unit_a: str, unit_b: str) -> bool:
    if unit_a == unit_b:  # the same text (an SI unit of a resolved set): no unit registry
        return True
    return _unit(unit_a)[1] == _unit(unit_b)[1]


def to_si(value: float, unit_text: str, si_unit: str) -> float:
    """Convert ``value`` in ``unit_text`` to the SI unit ``si_unit`` (which must be coherent SI)."""
    factor, dim = _unit(unit_text)
    si_factor, si_dim = _unit(si_unit)
    if dim != si_dim:
        raise UnitError(
            f"unit {unit_text or '(none)'!r} has dimension {dim or 'dimensionless'}, "
            f"expected a unit of {si_unit or 'no dimension'} ({si_dim or 'dimensionless'})"
        )
    return value * factor / si_factor


def from_si(value: float, si_unit: str, unit_text: str) -> float:
    return value / to_si(1.0, unit_text, si_unit)


@dataclass(frozen=True)
class Quantity:
    value: float
    unit: str  # as written


def parse_quantity(text: str) -> Quantity:
    """``"379 Nm/deg"`` -> Quantity(379.0, "Nm/deg"). The number must be finite."""
    match = _NUMBER.match(str(text))
    if not match:
        raise UnitError(f"expected a number followed by a unit, like '379 Nm/deg'; found {text!r}")
    value = float(match.group("number"))
    if not math.isfinite(value):
        raise UnitError(f"expected a finite number; found {text!r}")
    unit = match.group("unit")
    if unit:
        _unit(unit)  # raises UnitError for an unknown unit
    return Quantity(value, unit)


def quantity_to_si(text: str, si_unit: str) -> tuple[float, str]:
    """Parse ``text`` and convert it to ``si_unit``; returns (SI value, unit as written).

    A quantity of a dimensioned key must carry its unit: ``379`` for a stiffness is refused rather
    than guessed.
    """
    match = _NUMBER.match(str(text))
    if match and si_unit and match.group("unit") == si_unit:  # already SI: no unit registry
        value = float(match.group("number"))
        if math.isfinite(value):
            return value, si_unit
    q = parse_quantity(text)
    if not q.unit and not _unit(si_unit)[1] == _unit("")[1]:
        raise UnitError(f"{text!r} has no unit; expected a unit of {si_unit}")
    return to_si(q.value, q.unit, si_unit), q.unit
