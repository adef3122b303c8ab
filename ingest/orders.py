"""Which speed channels of a log can carry which engine orders (issue 14: clear dead ends).

An engine order o at engine speed n is a fluctuation at o·n/60 Hz on every shaft. A speed
channel sampled at f_s carries it while o·n/60 stays below the tracker's limit, 45 % of f_s
(``ingest.tracking.track`` refuses orders above it): a CAN engine speed sent every 10 ms
(100 Hz) carries order 3 up to 900 rpm only. A pickup's speed is computed at the campaign's
rate, but its wheel of N teeth resolves shaft orders up to N/2 (the Nyquist limit of the tooth
sampling, ``ingest.speed``), i.e. engine orders up to (N/2)·r on a shaft turning r times the
engine speed, at any speed.

:func:`order_reach` gives that per channel; :func:`reach_summary` one line per file for the
console and ``summary.json``; :func:`reach_warning` says when no channel of a file carries an
order over the speed range it reaches. A file whose engine speed stays below ``RUNNING_MIN_RPM``
(100 rpm) has no reach: its ``max_order`` is None in ``summary.json``.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

from .samples import sample_rate, series

TRACKING_LIMIT = 0.45  # highest order frequency the tracker takes, as a fraction of the rate
DEFAULT_ORDER = 3.0  # the six-cylinder four-stroke engine's firing order
# below this top speed the engine did not run (a starter cranks a diesel at 150-250 rpm, it
# idles at 500 rpm and more): an order reach at 0 rpm would be an order of infinity
RUNNING_MIN_RPM = 100.0


@dataclass(frozen=True)
class OrderReach:
    """What one speed channel carries: up to ``max_order`` at ``top_rpm`` (engine speed)."""

    channel: str
    rate_hz: float  # the channel's own information rate (logger or CAN message rate) [Hz]
    top_rpm: float  # the highest engine speed of the file [rpm]
    teeth: int | None = None  # pickup wheel teeth (None: a sampled speed)
    shaft_ratio: float | None = None  # shaft speed / engine speed

    @property
    def engine_ran(self) -> bool:
        """Whether the file's top engine speed is a running engine's (``RUNNING_MIN_RPM``)."""
        return self.top_rpm >= RUNNING_MIN_RPM

    @property
    def rate_order_limit(self) -> float:
        """Highest engine order the sample rate carries at ``top_rpm`` (NaN when the engine
        did not run: no order reach)."""
        if not self.engine_ran:
            return math.nan
        return TRACKING_LIMIT * self.rate_hz * 60.0 / self.top_rpm

    @property
    def teeth_order_limit(self) -> float:
        """Highest engine order the tooth wheel resolves (inf for a sampled speed)."""
        if not self.teeth or not self.shaft_ratio:
            return math.inf
        return 0.5 * self.teeth * abs(self.shaft_ratio)

    @property
    def max_order(self) -> float:
        """Highest engine order carried at ``top_rpm``; NaN when the engine did not run."""
        if not self.engine_ran:
            return math.nan
        return min(self.rate_order_limit, self.teeth_order_limit)

    def max_rpm(self, order: float) -> float:
        """Engine speed up to which ``order`` is carried (0 when the wheel cannot resolve it)."""
        if order > self.teeth_order_limit:
            return 0.0
        return TRACKING_LIMIT * self.rate_hz * 60.0 / order

    def to_dict(self) -> dict:
        out = asdict(self)
        out["max_order"] = round(self.max_order, 3) if math.isfinite(self.max_order) else None
        out["order_3_up_to_rpm"] = round(min(self.max_rpm(DEFAULT_ORDER), 1e9), 1)
        return out


def order_reach(
    channel: str,
    rate_hz: float,
    top_rpm: float,
    teeth: int | None = None,
    shaft_ratio: float | None = None,
) -> OrderReach:
    return OrderReach(channel, float(rate_hz), float(top_rpm), teeth, shaft_ratio)


def reach_summary(path: str, reaches: list[OrderReach], order: float = DEFAULT_ORDER) -> str:
    """One line: the highest engine order each channel carries at the file's top speed (its
    rate and wheel), and which carry ``order`` over the whole range."""
    if not reaches:
        return f"{path}: no speed channel (no engine order can be tracked)"
    top = max(r.top_rpm for r in reaches)
    if top < RUNNING_MIN_RPM:
        return (
            f"{path}: the engine did not run (top engine speed {top:.0f} rpm, below "
            f"{RUNNING_MIN_RPM:.0f} rpm): no order reach"
        )
    ranked = sorted(reaches, key=lambda r: -r.max_order)
    parts = ", ".join(
        f"{r.channel} {r.max_order:.3g}"
        + (
            f" ({r.teeth} teeth)"
            if r.teeth
            else f" ({r.rate_hz:.4g} Hz)"
            if r.rate_hz > 0
            else " (no sample rate)"
        )
        for r in ranked
    )
    full = [r.channel for r in ranked if r.max_rpm(order) >= top]
    partial = [r for r in ranked if 0 < r.max_rpm(order) < top]
    carried = [", ".join(full) if len(full) < len(ranked) else "every channel"] if full else []
    carried += [f"{r.channel} only below {r.max_rpm(order):.0f} rpm" for r in partial]
    return f"{path}: highest engine order carried at {top:.0f} rpm: {parts}; order {order:g}: " + (
        "; ".join(carried) if carried else "no channel"
    )


def reach_warning(path: str, reaches: list[OrderReach], order: float = DEFAULT_ORDER) -> str | None:
    """A warning when no channel carries ``order`` over the file's speed range, else None."""
    if not reaches:
        return None
    top = max(r.top_rpm for r in reaches)
    if top < RUNNING_MIN_RPM:
        return None  # no speed range to carry an order over (reach_summary says so)
    best = max(reaches, key=lambda r: r.max_rpm(order))
    if best.max_rpm(order) >= top:
        return None
    if best.max_rpm(order) > 0:
        best_text = (
            f"{best.channel} at {best.rate_hz:.4g} Hz, only below {best.max_rpm(order):.0f} rpm"
        )
    elif not best.teeth and best.rate_hz <= 0:
        best_text = f"{best.channel}, fewer than two distinct time stamps: no sample rate"
    else:
        best_text = f"{best.channel} at {best.rate_hz:.4g} Hz, at no speed"
    return (
        f"{path}: no speed channel carries engine order {order:g} up to the {top:.0f} rpm this "
        f"log reaches (best: {best_text}): order "
        f"{order:g} resonances need pickup or encoder channels (declare them in the manifest's "
        "[[sensors]]), or calibrate on lower orders (--orders)"
    )


ENGINE_SPEED_SPN = 190  # J1939 EEC1 engine speed


def log_reach(log, speeds: dict, signals, sensors: dict, speed_rate_hz: float) -> list[OrderReach]:
    """Every speed channel of one ingested log with what it carries: ``speeds`` the speeds
    ingest computed (name → object with ``time_s`` and ``speed_rpm``), ``log`` the log they came
    from (a sampled rpm channel keeps its own rate), ``signals`` its run-detection rows (CAN
    engine speed, SPN 190, at its message rate), ``sensors`` the manifest's ``[[sensors]]``."""
    # the CAN engine speed (samples.Samples, or the streamed ingest's series read from disk)
    can_engine = series(signals, ENGINE_SPEED_SPN)
    means = {
        name: float(np.nanmean(s.speed_rpm))
        for name, s in speeds.items()
        if np.isfinite(np.asarray(s.speed_rpm, dtype=float)).any()
    }
    engine = next((n for n in ("flywheel", "engine", "crank", "engine_speed") if n in means), None)
    tops = [float(np.nanmax(speeds[engine].speed_rpm))] if engine else []
    if can_engine.any_finite():
        tops.append(can_engine.nanmax())
    top = max(tops) if tops else 2200.0
    engine_mean = (
        means.get(engine) if engine else (can_engine.nanmean() if can_engine.any_finite() else None)
    )
    out = []
    for name, speed in speeds.items():
        channel = log.channels.get(name) or log.edges.get(name)
        meta = {**sensors.get(name, {}), **(getattr(channel, "meta", None) or {})}
        teeth = meta.get("teeth")
        if teeth is None and getattr(channel, "unit", "") == "rpm":
            rate = float(getattr(channel, "rate_hz", 0.0) or sample_rate(speed.time_s))
        else:
            rate = float(speed_rate_hz)
        ratio = (
            means[name] / engine_mean if engine_mean and name in means and engine_mean > 0 else None
        )
        out.append(order_reach(name, rate, top, int(teeth) if teeth else None, ratio))
    if len(can_engine) and "engine_speed" not in speeds:
        out.append(order_reach("engine_speed (CAN)", can_engine.rate(), top))
    return out
