"""The physical checks of a parameter's value: finite, the sign its kind must have, inside its
key's physical range (:mod:`torsion.model.ranges`), plausible, and the rules between keys. One
place (issue 25: "physics validated once, in the parameter layer"), called by
:class:`torsion.model.params.ParameterSet` whenever a value is read, set or scaled."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .errors import ParameterError
from .units import UnitError, to_si

if TYPE_CHECKING:
    from .params import Parameter, ParameterSet


# physics at the edge, by the name of the key's last part: a loss (damping, hysteresis, friction)
# cannot be negative; a size, ratio, mass, inertia, stiffness or capacity must be positive
_NON_NEGATIVE_WORDS = ("damping", "hysteresis", "friction", "viscous")
_POSITIVE_WORDS = (
    "radius",
    "ratio",
    "mass",
    "inertia",
    "stiffness",
    "capacity",
    "speed_scale",
    "duration",
)


def physical_sign(key: str) -> str:
    """``"non-negative"``, ``"positive"`` or ``""`` for a parameter key."""
    name = key.rsplit(".", 1)[-1].lower()
    if any(word in name for word in _NON_NEGATIVE_WORDS):
        return "non-negative"
    if any(word in name for word in _POSITIVE_WORDS):
        return "positive"
    return ""


def _scale_of(p: Parameter) -> float:
    """SI per unit of the unit ``p`` was written in (1 for SI or a plain number)."""
    if not p.unit:
        return 1.0
    try:
        return float(to_si(1.0, p.unit, p.si_unit))
    except (UnitError, ValueError):
        return 1.0


def _shown(x: float, p: Parameter) -> str:
    return f"{x / _scale_of(p):g} {p.unit}".rstrip()


def check_value(p: Parameter, where: str) -> None:
    """Finite, and inside the key's physical range (:mod:`torsion.model.ranges`): else an error
    naming the key, the value and the range."""
    from .ranges import range_of

    values = np.atleast_1d(np.asarray(p.value, dtype=float))
    if not np.all(np.isfinite(values)):
        raise ParameterError(f"{where}: expected finite values, found {p.display_value()}")
    sign = physical_sign(p.key)
    allowed = range_of(p.key, p.si_unit, sign)
    if allowed is not None:
        for x in values:
            if not allowed.contains(float(x)):
                raise ParameterError(
                    f"{where}: {p.key} = {_shown(float(x), p)} is outside its physical range: "
                    f"expected {allowed.describe(_scale_of(p), p.unit)}"
                )
    if sign == "non-negative" and np.any(values < 0):
        raise ParameterError(
            f"{where}: a loss cannot be negative (it would feed energy in); found "
            f"{p.display_value()} {p.unit}".rstrip()
        )
    if sign == "positive" and np.any(values <= 0):
        raise ParameterError(
            f"{where}: expected a positive value ({p.si_unit or 'ratio'}), found "
            f"{p.display_value()} {p.unit}".rstrip()
        )
    if p.positive and np.any(values <= 0):
        raise ParameterError(
            f"{where}: expected a positive value ({p.si_unit}), found {p.display_value()} {p.unit}"
        )


def implausible(p: Parameter) -> str | None:
    """A warning when ``p`` is possible but outside its key's plausible range (else None)."""
    from .ranges import range_of

    allowed = range_of(p.key, p.si_unit, physical_sign(p.key))
    if allowed is None:
        return None
    for x in np.atleast_1d(np.asarray(p.value, dtype=float)):
        if not allowed.is_plausible(float(x)):
            scale = _scale_of(p)
            return (
                f"{p.key} = {_shown(float(x), p)} ({p.origin}) is possible but implausible for "
                f"a powertrain (usual range {allowed.describe_plausible(scale, p.unit)})"
                + _angle_unit_hint(float(x), p, allowed)
            )
    return None


def _angle_unit_hint(x: float, p: Parameter, allowed) -> str:
    """``; per degree, not per radian?`` when the value is plausible read with the other angle
    unit (a stiffness typed ``400 Nm/rad`` meant as ``400 Nm/deg`` is 57 times too soft)."""
    per_rad = "/rad" in p.si_unit
    times_rad = "rad" in p.si_unit and not per_rad
    if not (per_rad or times_rad):
        return ""
    deg = math.pi / 180.0
    for factor, typed, meant in ((1 / deg, "rad", "deg"), (deg, "deg", "rad")):
        if per_rad and allowed.is_plausible(x * factor):
            return f"; was the value meant per {meant}, not per {typed}?"
        if times_rad and allowed.is_plausible(x / factor):
            return f"; was the value meant in {meant}, not {typed}?"
    return ""


def check_consistency(params: ParameterSet, where: str) -> None:
    """The rules between keys (:data:`torsion.model.ranges.CONSISTENCY`) that the set holds."""
    from .ranges import CONSISTENCY

    for rule in CONSISTENCY:
        if not all(key in params for key in rule.keys):
            continue
        values = {key: params.value(key) for key in rule.keys}
        if not rule.holds(values):
            shown = ", ".join(f"{key} = {_shown_value(params.parameter(key))}" for key in rule.keys)
            raise ParameterError(f"{where}: {shown}: {rule.text}")


def _shown_value(p: Parameter) -> str:
    value = p.display_value()
    text = f"{[round(v, 6) for v in value]}" if isinstance(value, list) else f"{value:g}"
    return f"{text} {p.unit}".rstrip()
