"""Checks of a command's options before any work: ranges, and the size of what it would allocate.

:func:`check` runs after parsing and before the command (``torsion.cli.main``). Options out of
their range are an :class:`~torsion.errors.InputError` naming the option. A grid, simulation or
output series is estimated first (points and bytes) and refused beyond ``--max-points`` /
``--max-memory``, naming the option to raise. Nothing heavy is imported here.
"""

from __future__ import annotations

import argparse
import math
import os
import re

from torsion.errors import InputError, ResourceError

DEFAULT_MAX_POINTS = 5e7
# the step rate of the simulation's sample grid (model.nonlinear.SAMPLE_RATE_HZ): the default
# step is 1 / (51200 × a whole number)
SAMPLE_RATE_HZ = 51200.0
# the span of engine speeds a tracking grid can cover (a heavy diesel stays below 3000 rpm)
TRACK_RPM_SPAN = 5000.0
TRACK_FREQUENCY_BINS = 1024  # nominal columns of a frequency / order map row
SIM_SERIES = 48  # output series of a simulation (speeds, twists, torques …), float64


def _physical_memory() -> float:
    try:
        return float(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):  # pragma: no cover - non-POSIX
        return 8e9


def default_max_memory() -> float:
    return min(4e9, 0.5 * _physical_memory())


_SIZE = re.compile(r"^\s*([0-9.eE+-]+)\s*([kKmMgGtT]?i?[bB]?)\s*$")
_FACTORS = {"": 1, "k": 1e3, "m": 1e6, "g": 1e9, "t": 1e12}


def parse_size(text: str, option: str = "--max-memory") -> float:
    """``"2GB"``, ``"500 MB"``, ``"4GiB"`` or a number of bytes."""
    found = _SIZE.match(str(text))
    if not found:
        raise InputError(f"{option} {text!r}: expected a size such as 2GB or 500MB")
    value, unit = found.groups()
    try:
        number = float(value)
    except ValueError:
        raise InputError(f"{option} {text!r}: expected a size such as 2GB or 500MB") from None
    unit = unit.lower()
    binary = "i" in unit
    factor = _FACTORS[unit[:1] if unit[:1] in _FACTORS else ""]
    if binary:
        factor = 1024 ** {"k": 1, "m": 2, "g": 3, "t": 4}[unit[0]]
    size = number * factor
    if not math.isfinite(size) or size <= 0:
        raise InputError(f"{option} {text!r}: expected a positive size")
    return size


def add_limit_options(parser: argparse.ArgumentParser) -> None:
    group = parser.add_argument_group("resource limits")
    group.add_argument(
        "--max-memory",
        metavar="SIZE",
        help="refuse work estimated to need more memory (default: 4GB or half the RAM)",
    )
    group.add_argument(
        "--max-points",
        type=float,
        metavar="N",
        help=f"refuse grids, steps or output series longer than N (default {DEFAULT_MAX_POINTS:g})",
    )


def _limits(args) -> tuple[float, float]:
    memory = getattr(args, "max_memory", None)
    points = getattr(args, "max_points", None)
    max_memory = parse_size(memory) if memory is not None else default_max_memory()
    if points is not None and not (math.isfinite(points) and points >= 1):
        raise InputError(f"--max-points {points:g}: expected a positive count")
    return max_memory, (points if points is not None else DEFAULT_MAX_POINTS)


def _finite_positive(value, option: str, unit: str = "", allow_zero: bool = False) -> None:
    if value is None:
        return
    ok = math.isfinite(value) and (value >= 0 if allow_zero else value > 0)
    if not ok:
        need = "zero or more" if allow_zero else "a positive, finite number"
        raise InputError(f"{option} {value:g}: expected {need}{f' [{unit}]' if unit else ''}")


def _budget(what: str, points: float, nbytes: float, limits: tuple[float, float], hint: str):
    max_memory, max_points = limits
    if points > max_points:
        raise ResourceError(
            f"{what} would hold about {points:.3g} points, beyond --max-points {max_points:.3g}; "
            f"{hint}, or raise --max-points"
        )
    if nbytes > max_memory:
        raise ResourceError(
            f"{what} would need about {nbytes / 1e9:.3g} GB, beyond --max-memory "
            f"{max_memory / 1e9:.3g} GB; {hint}, or raise --max-memory"
        )


def _rpm_range(text: str) -> tuple[float, float] | None:
    try:
        lo, hi = (float(v) for v in str(text).split(":"))
    except ValueError:
        return None  # the command's own parser names the problem
    return lo, hi


# the ranges of options every command shares (issue 25: finite, in range, non-empty)
MAX_ENGINE_RPM = 10000.0  # beyond any reciprocating engine's speed
MAX_ORDER = 100.0  # engine orders (as calib.target_types.as_orders)
MAX_DAMPER_AMPLITUDE_DEG = 45.0  # beyond the damper's stops (about 10 deg) the twist is a stop's
FRAME_RANGE_S = (1e-3, 600.0)  # a map frame: at least a few samples, at most a long log
REVOLUTIONS_RANGE = (0.5, 1e4)
BAND_ORDERS_MAX = 10.0
BAND_HZ_MAX = 2000.0


def _in_range(value, option: str, low: float, high: float, unit: str = "", open_low=True) -> None:
    """``value`` finite and in (low, high] (``open_low``) or [low, high]; else an error."""
    if value is None:
        return
    above = value > low if open_low else value >= low
    if not (math.isfinite(value) and above and value <= high):
        left = "(" if open_low else "["
        raise InputError(
            f"{option} {value:g}: expected a finite value in {left}{low:g}, {high:g}]"
            + (f" [{unit}]" if unit else "")
        )


def _number_list(text, option: str, low: float, high: float, unit: str = "") -> list[float]:
    """A comma-separated list of numbers, non-empty, each finite and in (low, high]."""
    if text is None:
        return []
    parts = [p for p in str(text).replace(";", ",").replace(" ", ",").split(",") if p.strip()]
    if not parts:
        raise InputError(f"{option} {text!r}: expected one number or more, e.g. 3,6,9")
    values = []
    for part in parts:
        try:
            values.append(float(part))
        except ValueError:
            raise InputError(
                f"{option} {text!r}: {part!r} is not a number (expected e.g. 3,6,9)"
            ) from None
    for value in values:
        if not (math.isfinite(value) and low < value <= high):
            raise InputError(
                f"{option} {text!r}: {value:g} is outside (0, {high:g}]"
                + (f" [{unit}]" if unit else "")
            )
    return values


def _throttle_option(value, option: str = "--throttle") -> None:
    if value is None:
        return
    text = str(value).strip().lower()
    if text in ("wot", "pot"):
        return
    try:
        number = float(text)
    except ValueError:
        raise InputError(f"{option} {value!r}: expected wot, pot or a number 0-1") from None
    if not (math.isfinite(number) and 0.0 <= number <= 1.0):
        raise InputError(
            f"{option} {value!r}: expected a throttle from 0 to 1 (1 = full load), "
            f"found {number:.4g} ({number:.0%})"
        )


def _band_option(text, option: str, bandwidth: bool = False) -> None:
    """``--band`` (orders, or Hz with a suffix) and ``--bandwidth`` (Hz, or N% of the order
    frequency): finite, positive, not wider than the map."""
    if text is None:
        return
    t = str(text).strip().lower().replace(" ", "")
    if t.endswith("%") and bandwidth:
        unit, number_text, high = "%", t[:-1], 100.0
    elif t.endswith("hz"):
        unit, number_text, high = "Hz", t[:-2], BAND_HZ_MAX
    elif bandwidth:
        unit, number_text, high = "Hz", t, BAND_HZ_MAX
    else:
        unit, number_text, high = (
            "orders",
            t.removesuffix("orders").removesuffix("order"),
            (BAND_ORDERS_MAX),
        )
    try:
        number = float(number_text)
    except ValueError:
        return  # the command's own parser names the format
    if not (math.isfinite(number) and 0 < number <= high):
        raise InputError(f"{option} {text!r}: expected a width in (0, {high:g}] {unit}")


def _check_shared(args) -> None:
    """Options several commands share: workers, throttle, orders, speed, load, band."""
    workers = getattr(args, "workers", None)
    if isinstance(workers, int | float) and not isinstance(workers, bool) and workers < 1:
        raise InputError(f"--workers {workers}: expected 1 or more processes")
    population = getattr(args, "population", None)
    if isinstance(population, int) and population < 1:
        raise InputError(f"--population {population}: expected 1 or more")
    if hasattr(args, "throttle"):
        _throttle_option(args.throttle)
    if isinstance(getattr(args, "orders", None), str):
        _number_list(args.orders, "--orders", 0.0, MAX_ORDER, "engine orders")
    if isinstance(getattr(args, "natural_frequencies", None), str):
        _number_list(args.natural_frequencies, "--natural-frequencies", 0.0, 1e5, "Hz")
    load = getattr(args, "load", None)
    if isinstance(load, str) and load.strip().lower() not in ("empty", "full", "all"):
        try:
            mass = float(load)
        except ValueError:
            mass = None  # a quantity ("30 t"): the parameter layer converts and checks it
        if mass is not None and not (math.isfinite(mass) and 0 < mass <= 1e7):
            raise InputError(
                f"--load {load!r}: expected empty, full or a vehicle mass in (0, 1e7] kg"
            )
    if hasattr(args, "band"):  # track's band in orders (live's --band is band_pct, its own)
        _band_option(args.band, "--band")
    if hasattr(args, "bandwidth"):
        _band_option(args.bandwidth, "--bandwidth", bandwidth=True)


def check(args: argparse.Namespace) -> None:
    """Range and size checks of the parsed options of ``args.command``."""
    command = getattr(args, "command", None)
    limits = _limits(args)
    _check_shared(args)
    if command in ("campbell", "response"):
        _finite_positive(args.rpm_step, "--rpm-step", "rpm")
        span = _rpm_range(args.rpm_range)
        if span is not None:
            lo, hi = span
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo < hi <= MAX_ENGINE_RPM):
                raise InputError(
                    f"--rpm-range {args.rpm_range!r}: need 0 < LO < HI <= {MAX_ENGINE_RPM:g} [rpm]"
                )
            n = (hi - lo) / args.rpm_step + 1
            if n < 2:
                raise InputError(
                    f"--rpm-step {args.rpm_step:g}: wider than --rpm-range {args.rpm_range} "
                    f"({hi - lo:g} rpm), so the table would have one speed; give a step of at "
                    f"most {hi - lo:g} rpm"
                )
            # per speed: the modes and responses of 16 coordinates, complex, per order
            _budget(
                f"--rpm-range {args.rpm_range} at --rpm-step {args.rpm_step:g}",
                n,
                n * 16 * 16 * 16,
                limits,
                "narrow the range or give a coarser --rpm-step",
            )
    if command == "modes":
        _in_range(getattr(args, "rpm", None), "--rpm", 0.0, MAX_ENGINE_RPM, "rpm")
        _in_range(
            getattr(args, "damper_amplitude", None),
            "--damper-amplitude",
            0.0,
            MAX_DAMPER_AMPLITUDE_DEG,
            "deg",
        )
        torque = getattr(args, "torque", None)
        if torque is not None and not math.isfinite(torque):
            raise InputError(f"--torque {torque}: expected a finite torque [N m]")
    if command == "simulate":
        _check_simulate(args, limits)
    if command == "track":
        _in_range(args.rpm_step, "--rpm-step", 0.0, TRACK_RPM_SPAN, "rpm")
        _in_range(getattr(args, "frame", None), "--frame", *FRAME_RANGE_S, "s", open_low=False)
        low_hz, high_hz = 1.0 / FRAME_RANGE_S[1], 1.0 / FRAME_RANGE_S[0]
        _in_range(getattr(args, "resolution", None), "--resolution", low_hz, high_hz, "Hz", False)
        _in_range(
            getattr(args, "revolutions", None), "--revolutions", *REVOLUTIONS_RANGE, "", False
        )
        rows = TRACK_RPM_SPAN / args.rpm_step
        _budget(
            f"--rpm-step {args.rpm_step:g} (about {TRACK_RPM_SPAN:g} rpm of engine speed)",
            rows,
            2 * rows * TRACK_FREQUENCY_BINS * 8,
            limits,
            "give a coarser --rpm-step",
        )


def _check_simulate(args, limits) -> None:
    _finite_positive(args.rate, "--rate", "Hz")
    _finite_positive(args.step, "--step", "s")
    _finite_positive(args.end_time, "--end-time", "s")
    _in_range(args.end_rpm, "--end-rpm", 0.0, MAX_ENGINE_RPM, "rpm")
    _in_range(args.start_rpm, "--start-rpm", 0.0, MAX_ENGINE_RPM, "rpm")
    _finite_positive(args.ramp, "--ramp", "s", allow_zero=True)
    _finite_positive(getattr(args, "delay", None), "--delay", "s", allow_zero=True)
    step_rate = 1.0 / args.step if args.step else SAMPLE_RATE_HZ
    if args.rate > step_rate * (1 + 1e-9):
        raise InputError(
            f"--rate {args.rate:g} Hz: above the integration rate {step_rate:g} Hz (1/step); "
            "give --rate at most that, or a smaller --step"
        )
    ratio = step_rate / args.rate
    if abs(ratio - round(ratio)) > 1e-6 * ratio:
        low, high = step_rate / math.ceil(ratio), step_rate / math.floor(ratio)
        raise InputError(
            f"--rate {args.rate:g} Hz: not a whole fraction of the integration rate "
            f"{step_rate:g} Hz, so it cannot be honoured exactly; nearest: {low:g} or {high:g} Hz"
        )
    samples = args.end_time * args.rate
    if samples < 2:
        raise InputError(
            f"--rate {args.rate:g} Hz with --end-time {args.end_time:g} s gives {samples:.3g} "
            "output samples; expected at least 2 (raise --rate or --end-time)"
        )
    step = args.step or 1.0 / SAMPLE_RATE_HZ
    if args.step is not None and not 1e-8 <= args.step <= 1e-3:
        raise InputError(
            f"--step {args.step:g} s: outside 1e-8 to 1e-3 s (the default is the stability "
            "limit of the stiffest element on the 51.2 kHz grid)"
        )
    steps = args.end_time / step
    _budget(
        f"--end-time {args.end_time:g} s at --step {step:.3g} s ({steps:.3g} steps)",
        steps,
        0.0,
        limits,
        "shorten --end-time or give a larger --step",
    )
    pulses = args.end_time * SAMPLE_RATE_HZ * 5 if getattr(args, "pulses", False) else 0.0
    _budget(
        f"--end-time {args.end_time:g} s at --rate {args.rate:g} Hz",
        samples,
        (samples * SIM_SERIES + pulses) * 8,
        limits,
        "lower --rate or shorten --end-time",
    )


def clutch_capacity_warning(params, torque: float) -> str | None:
    """A mean torque beyond the clutch's static capacity: the linear model assumes it stuck."""
    if "clutch.static_capacity" not in params:
        return None
    capacity = float(params.value("clutch.static_capacity"))
    if abs(torque) <= capacity:
        return None
    return (
        f"mean torque {torque:.4g} N m is beyond the clutch's static capacity {capacity:.4g} N m "
        "(clutch.static_capacity): the clutch would slip, and the linear model's stuck clutch, "
        "damper twist and modes do not hold there"
    )
