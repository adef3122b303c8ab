"""Argument types of the ``torsion`` command: numbers with or without their unit, and throttles.

``--rpm 1200``, ``--rpm "1200 rpm"`` and ``--rpm "125.7 rad/s"`` are the same engine speed;
``--end-time 0.3`` and ``--end-time 300ms`` the same time. A plain number is in the option's own
unit (the one its help names); a unit of another dimension (``--rpm "20 s"``) or a throttle
outside 0-1 is an argparse error naming the option, so a typo fails before any work. Units are
parsed by :mod:`torsion.model.units` (pint), which is imported only when a unit is written.
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Callable


def quantity(unit: str, *, positive: bool = False, non_negative: bool = False) -> Callable:
    """An argparse ``type``: a number in ``unit``, or a number with any unit of its dimension,
    converted to ``unit``; finite; ``positive`` (> 0) or ``non_negative`` (>= 0) when asked."""

    def parse(text: str) -> float:
        text = str(text).strip()
        try:
            value = float(text)
        except ValueError:
            value = _with_unit(text, unit)
        if not math.isfinite(value):
            raise argparse.ArgumentTypeError(f"{text!r}: expected a finite number")
        if positive and not value > 0.0:
            raise argparse.ArgumentTypeError(f"{text!r}: expected a value above 0 {unit}")
        if non_negative and value < 0.0:
            raise argparse.ArgumentTypeError(f"{text!r}: expected a value of 0 {unit} or more")
        return value

    parse.__name__ = f"quantity in {unit}"  # argparse names the type in its own errors
    return parse


def _with_unit(text: str, unit: str) -> float:
    from torsion.model.units import UnitError, from_si, parse_quantity, to_si

    try:
        q = parse_quantity(text)
        if not q.unit:
            raise UnitError(f"expected a number, optionally with a unit like '{unit}'")
        si = _si_of(unit)
        return from_si(to_si(q.value, q.unit, si), si, unit)
    except UnitError as exc:
        raise argparse.ArgumentTypeError(f"{text!r}: not a value in {unit} ({exc})") from None


# the coherent SI unit of each unit an option is given in (torsion.model.units converts)
_SI = {"rpm": "rad/s", "s": "s", "Hz": "Hz", "N*m": "N*m", "deg": "rad", "kg": "kg"}


def _si_of(unit: str) -> str:
    return _SI.get(unit, unit)


def throttle(text: str) -> float:
    """An argparse ``type``: ``wot`` (1), ``pot`` (0.5), a fraction 0-1 or a percentage
    (``"70 %"``)."""
    from torsion.vocabulary import throttle_fraction

    try:
        return throttle_fraction(str(text).replace(" ", ""))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r}: expected wot, pot, a fraction 0-1 or a percentage like '70 %'"
        ) from None
