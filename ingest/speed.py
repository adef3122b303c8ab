"""Pulse trains and encoder edges → instantaneous angular speed (IAS).

A pulse sensor on a wheel of N teeth gives N edges per revolution. The speed between two edges is
the tooth pitch divided by the time between them (field conventions, "Torsional measurement with
pulse sensors"). The chain here:

1. **Edges** (:func:`detect_edges`, :class:`EdgeDetector`): a Schmitt trigger with hysteresis fires
   when the signal rises through the upper threshold after having fallen below the lower one; the
   edge time is the sub-sample (linear) interpolation of the last upward crossing of the centre
   level, which for a pickup signal symmetric about that level does not depend on its amplitude.
2. **Missing and extra pulses** (:func:`edges_to_speed`): each interval is compared with the running
   median of its neighbours. A run of irregular intervals that together make M tooth pitches is
   given M - 1 inner edges, placed by the teeth's pitch: an interval of about m + 1 pitches hides
   m missing pulses (dropouts), short intervals that only together make one pitch hold extra
   pulses (noise spikes), and a pulse distorted in time is re-timed. All are reported with their
   times; none turns into a speed spike. A gap of more than ``max_fill`` missing pulses is a signal
   loss: the speed there is NaN.
3. **Tooth-spacing compensation**: unequal tooth pitch makes false orders at multiples of the
   once-per-revolution order. Each interval is divided by one revolution's mean interval centred on
   it (a revolution is the same whatever the pitch errors); averaged per tooth over all
   revolutions this gives each tooth's relative pitch (cf. Resor et al., JSV 286 (2005)). The pitch
   is estimated from the whole record or from a calibration window (``calibration_s``) — use a
   coast-down or motored segment when the shaft carries strong vibration locked to its angle
   (engine orders), which an average over revolutions cannot tell from geometry.
4. **Uniform resampling**: the mean speed of each interval stands at the interval's middle, made
   exact to fourth order by the cell-average correction (:func:`_point_values`); the speed at the
   output instants is a cubic spline through the middles, which keeps a shaft order ``k`` of an
   ``N``-tooth wheel to ``O((πk/N)⁴)`` (linear interpolation lost ``(πk/N)²/3``, 1.6 % at order 9
   of 128 teeth) and does not amplify edge-timing jitter (a cubic through the edge angles did,
   about threefold; this one adds 8 %). Where the output period is longer than the edge
   interval the speed is the angle change over one output period divided by that period (a
   boxcar average), so decimation does not alias tooth-rate noise.

Order limit: N pulses per revolution sample the torsional motion N times per revolution, so no
order above N/2 can be tracked from such a channel (:func:`check_order_limit`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numba import njit

from .errors import IngestError, OrderLimitError

DEFAULT_HYSTERESIS = 0.2  # half-width of the hysteresis band, as a fraction of the half-range
ENGINE_ORDER_STEP = 0.5  # a four-stroke engine excites every half order of its crankshaft
DEFAULT_MAX_ENGINE_ORDER = 12.0  # engine orders of interest: half orders up to this one
RATIO_UNCERTAINTY = 0.005  # relative: a ratio measured over a run (clutch slip, backlash)


def check_order_limit(order: float, teeth: int) -> float:
    """Refuse an order above teeth/2 for a pulse sensor on a wheel with ``teeth`` teeth.

    Returns the limit teeth/2. N pulses per revolution sample the motion N times per revolution:
    like the Nyquist frequency in time, N/2 is the highest order they resolve.
    """
    if teeth is None or teeth <= 0:
        raise IngestError(f"teeth per revolution must be a positive integer, got {teeth!r}")
    limit = teeth / 2.0
    if order > limit:
        raise OrderLimitError(
            f"order {order:g} cannot be tracked from a {teeth}-tooth wheel: {teeth} pulses per "
            f"revolution sample the torsional motion {teeth} times per revolution, so the highest "
            f"valid order is teeth/2 = {limit:g}"
        )
    return limit


# ----------------------------------------------------------------------------------------------
# Edge detection


@njit(cache=True, nogil=True)
def _schmitt_edges(x, lower, upper, level, state, previous, last_cross, first_index, out):
    """Rising edges of ``x`` (Schmitt trigger); returns count and the trigger state to carry on.

    ``state`` 1 = high (waiting to fall below ``lower``), 0 = armed. Edge times are in samples,
    counted from ``first_index`` (the absolute index of x[0]), so chunks can be fed one by one.
    """
    count = 0
    for i in range(x.shape[0]):
        value = x[i]
        if previous < level <= value:
            last_cross = first_index + i - 1 + (level - previous) / (value - previous)
        if state == 0:
            if value >= upper:
                state = 1
                if last_cross == last_cross:  # not NaN
                    out[count] = last_cross
                    count += 1
        elif value <= lower:
            state = 0
        previous = value
    return count, state, previous, last_cross


ADAPTIVE_HYSTERESIS = 0.5  # thresholds at ± this fraction of the local amplitude
DECAY_PERIODS = 2.0  # the envelope decays with this time constant, in tooth periods
INIT_SAMPLES = 8192  # the adaptive detector's start values come from this many first samples
FLOOR_FRACTION = 0.005  # the local amplitude never counts below this part of the first one


@njit(cache=True, nogil=True)
def _adaptive_edges(x, centre, h, floor, state, previous, last_cross, env, period, last_edge,
                    first_index, out):  # fmt: skip
    """Rising edges of ``x`` with thresholds that follow the signal's envelope.

    ``env`` follows ``|x − centre|``: it jumps up to every peak and decays towards the centre
    with a time constant of ``DECAY_PERIODS`` tooth periods (``period`` samples, from the last
    edges); the thresholds are ``centre ± h max(env, floor)``, a Schmitt trigger whose
    hysteresis scales with the local amplitude (a pickup's voltage grows with speed and with
    the air gap's run-out). Edge times as :func:`_schmitt_edges`: the interpolated upward
    crossing of the (fixed) centre level, which does not depend on the amplitude.
    """
    count = 0
    for i in range(x.shape[0]):
        value = x[i]
        a = abs(value - centre)
        decayed = env * (1.0 - 1.0 / (DECAY_PERIODS * period))
        env = a if a > decayed else decayed
        amp = env if env > floor else floor
        if previous < centre <= value:
            last_cross = first_index + i - 1 + (centre - previous) / (value - previous)
        if state == 0:
            if value >= centre + h * amp:
                state = 1
                if last_cross == last_cross:  # not NaN
                    out[count] = last_cross
                    count += 1
                    if last_edge == last_edge:
                        interval = last_cross - last_edge
                        # follow speed changes, but a missing-tooth gap widens it only a little
                        period = interval if interval < 1.5 * period else 1.5 * period
                    last_edge = last_cross
        elif value <= centre - h * amp:
            state = 0
        previous = value
    return count, state, previous, last_cross, env, period, last_edge


def _adaptive_start(x: np.ndarray) -> tuple[float, float, float]:
    """Centre, first envelope and first tooth period (samples) from the signal's first samples."""
    head = np.asarray(x[:INIT_SAMPLES], dtype=np.float64)
    low, high = np.percentile(head, [1.0, 99.0])
    if not high > low:
        raise IngestError(
            "the pulse signal is flat (1st and 99th percentiles equal): no pulses to detect"
        )
    centre = 0.5 * float(low + high)  # mid-range: the median leans towards a tooth gap
    amplitude = 0.5 * float(high - low)
    above = head > centre
    rises = np.flatnonzero(~above[:-1] & above[1:])
    period = float(np.median(np.diff(rises))) if len(rises) > 2 else len(head) / 2.0
    return centre, amplitude, max(period, 2.0)


def auto_thresholds(signal: np.ndarray, hysteresis: float = DEFAULT_HYSTERESIS) -> tuple:
    """(lower, upper) thresholds about the centre of the 1st-99th percentile range of a signal."""
    step = max(1, len(signal) // 400_000)  # a subsample is plenty for percentiles
    low, high = np.percentile(np.asarray(signal[::step], dtype=np.float64), [1.0, 99.0])
    if not high > low:
        raise IngestError(
            "the pulse signal is flat (1st and 99th percentiles equal): no pulses to detect"
        )
    centre, half_range = 0.5 * (low + high), 0.5 * (high - low)
    return centre - hysteresis * half_range, centre + hysteresis * half_range


class EdgeDetector:
    """Streaming edge detection: feed chunks of a pulse signal, collect edge times.

    Memory is the chunk plus the edges (a few per tooth), so files larger than memory can be
    processed chunk by chunk. Given thresholds (``lower``, ``upper``) are fixed for the whole
    stream; without them the thresholds follow the signal's envelope (:func:`_adaptive_edges`,
    hysteresis ``ADAPTIVE_HYSTERESIS`` of the local amplitude about the centre of the first
    samples), so pulses are neither lost nor added when the amplitude changes 50:1 with speed or
    by an air gap's run-out.
    """

    def __init__(
        self,
        rate_hz: float,
        start_s: float = 0.0,
        lower: float | None = None,
        upper: float | None = None,
        hysteresis: float = DEFAULT_HYSTERESIS,
    ):
        if not rate_hz > 0:
            raise IngestError(f"sample rate must be positive, got {rate_hz!r} Hz")
        self.rate_hz = float(rate_hz)
        self.start_s = float(start_s)
        self.lower, self.upper, self.hysteresis = lower, upper, hysteresis
        self.adaptive = lower is None or upper is None
        self._state, self._previous, self._last_cross = 1, np.inf, np.nan
        self._env = self._period = self._centre = self._floor = 0.0
        self._last_edge = np.nan
        self._samples = 0
        self._pieces: list[np.ndarray] = []

    def feed(self, chunk: np.ndarray) -> None:
        chunk = np.asarray(chunk)
        if chunk.dtype not in (np.float32, np.float64):
            chunk = chunk.astype(np.float64)
        if len(chunk) == 0:
            return
        if self.adaptive:
            self._feed_adaptive(chunk)
            return
        if not self.upper > self.lower:
            raise IngestError(
                f"upper threshold {self.upper} must be above the lower threshold {self.lower}"
            )
        level = 0.5 * (self.lower + self.upper)
        if self._samples == 0:
            # start high when the signal starts above the centre: its first rise is not seen whole
            self._state = 1 if chunk[0] >= level else 0
            self._previous = float(chunk[0])
        out = np.empty(len(chunk) // 2 + 2, dtype=np.float64)
        count, self._state, self._previous, self._last_cross = _schmitt_edges(
            chunk,
            float(self.lower),
            float(self.upper),
            level,
            self._state,
            float(self._previous),
            float(self._last_cross),
            float(self._samples),
            out,
        )
        self._pieces.append(out[:count].copy())
        self._samples += len(chunk)

    def _feed_adaptive(self, chunk: np.ndarray) -> None:
        if self._samples == 0:
            self._centre, self._env, self._period = _adaptive_start(chunk)
            self._floor = FLOOR_FRACTION * self._env
            self._state = 1 if chunk[0] >= self._centre else 0
            self._previous = float(chunk[0])
        out = np.empty(len(chunk) // 2 + 2, dtype=np.float64)
        (
            count,
            self._state,
            self._previous,
            self._last_cross,
            self._env,
            self._period,
            self._last_edge,
        ) = _adaptive_edges(
            chunk,
            float(self._centre),
            float(ADAPTIVE_HYSTERESIS),
            float(self._floor),
            self._state,
            float(self._previous),
            float(self._last_cross),
            float(self._env),
            float(self._period),
            float(self._last_edge),
            float(self._samples),
            out,
        )
        self._pieces.append(out[:count].copy())
        self._samples += len(chunk)

    def edge_times_s(self) -> np.ndarray:
        samples = np.concatenate(self._pieces) if self._pieces else np.empty(0)
        return self.start_s + samples / self.rate_hz


def detect_edges(
    signal: np.ndarray,
    rate_hz: float,
    *,
    start_s: float = 0.0,
    threshold: tuple[float, float] | None = None,
    hysteresis: float = DEFAULT_HYSTERESIS,
) -> np.ndarray:
    """Rising-edge times [s] of a pulse signal sampled at ``rate_hz``.

    ``threshold`` is (lower, upper) in the signal's unit, fixed; by default the thresholds follow
    the signal's envelope (:class:`EdgeDetector`). ``threshold="fixed"`` takes fixed ones about
    the centre of the 1st-99th percentile range ± ``hysteresis`` × half that range.
    """
    if isinstance(threshold, str):
        if threshold != "fixed":
            raise IngestError(f"threshold must be (lower, upper) or 'fixed', got {threshold!r}")
        threshold = auto_thresholds(signal, hysteresis)
    lower, upper = threshold if threshold is not None else (None, None)
    detector = EdgeDetector(rate_hz, start_s, lower, upper)
    detector.feed(signal)
    return detector.edge_times_s()


# ----------------------------------------------------------------------------------------------
# Edges → speed


@dataclass
class SpeedResult:
    """Instantaneous angular speed resampled uniformly, and what was found in the pulses.

    ``speed_rpm[i]`` is the speed at ``time_s[i] = start_s + i / rate_hz`` (NaN outside the edges
    and in signal losses). ``dropouts_s`` are the times of inserted (missing) pulses,
    ``extra_pulses_s`` those of removed (noise) pulses, ``edge_times_s`` the edges after repair,
    ``gaps_s`` (start, end) spans of signal loss.
    ``tooth_spacing`` is each tooth's pitch relative to 2π/teeth (mean 1), tooth 0 being the tooth
    that follows the first edge.
    """

    time_s: np.ndarray
    speed_rpm: np.ndarray
    rate_hz: float
    teeth: int
    edge_times_s: np.ndarray
    dropouts_s: np.ndarray
    extra_pulses_s: np.ndarray
    gaps_s: list[tuple[float, float]] = field(default_factory=list)
    tooth_spacing: np.ndarray | None = None
    warnings: list[str] = field(default_factory=list)
    reference_s: np.ndarray | None = None  # once-per-revolution marks: gap ends or index pulses
    reference_tooth: int | None = None  # tooth (index into tooth_spacing) after the mark

    @property
    def start_s(self) -> float:
        return float(self.time_s[0]) if len(self.time_s) else 0.0

    @property
    def max_order(self) -> float:
        """Highest order this channel resolves: teeth/2."""
        return self.teeth / 2.0


def _running_median(values: np.ndarray, size: int) -> np.ndarray:
    from scipy.ndimage import median_filter

    size = min(size, len(values) - (1 - len(values) % 2))
    if size < 3:
        return np.full(len(values), np.median(values))
    return median_filter(values, size=size, mode="nearest")


@dataclass
class _Repair:
    """Edges after repair, and what was changed."""

    times: np.ndarray
    synthetic: np.ndarray  # True for inserted / re-timed edges
    spans: list[tuple[int, int]]  # (first edge index, intervals) of each repaired span
    dropouts: list[float]
    extras: list[float]
    retimed: list[float]
    gaps: list[tuple[float, float]]
    unresolved: list[float]
    span_dropouts: list[list[float]] = field(default_factory=list)  # per span: inserted edges


def _repair_edges(times: np.ndarray, tolerance: float | None, max_fill: int, window: int):
    """Find runs of irregular intervals and replace their edges by evenly spaced ones.

    An interval is irregular when its ratio q to the running median differs from 1 by more than
    the tolerance (default: 8 robust standard deviations of q, within 0.1 … 0.4). A run of
    irregular intervals, widened by one neighbour when needed, whose ratios sum to about an
    integer M is M tooth pitches: its inner edges are replaced by M - 1 edges. More edges than
    before means missing pulses (dropouts), fewer means extra pulses (noise), as many means
    distorted pulses (re-timed).
    """
    intervals = np.diff(times)
    q = intervals / _running_median(intervals, window)
    if tolerance is None:
        spread = 1.4826 * np.median(np.abs(q - 1.0))
        tolerance = float(np.clip(8.0 * spread, 0.1, 0.4))
    irregular = np.abs(q - 1.0) > tolerance
    result = _Repair(times, np.zeros(len(times), bool), [], [], [], [], [], [])
    if not irregular.any():
        return result, tolerance
    edges = np.flatnonzero(np.diff(np.concatenate(([0], irregular.astype(np.int8), [0]))))
    runs = list(zip(edges[::2], edges[1::2], strict=True))  # [start, stop) in intervals
    pieces, flags = [], []
    done = 0  # edges before this index are already placed
    for start, stop in runs:
        chosen = None
        for a, b in ((start, stop), (start - 1, stop), (start, stop + 1), (start - 1, stop + 1)):
            if a < done or a < 0 or b > len(q):
                continue
            total = float(q[a:b].sum())
            pitches = round(total)
            if pitches >= 1 and abs(total - pitches) <= tolerance:
                chosen = (a, b, pitches)
                break
        if chosen is None:
            result.unresolved.append(float(times[start]))
            continue
        a, b, pitches = chosen
        inner = times[a + 1 : b]
        inserted = times[a] + (times[b] - times[a]) * np.arange(1, pitches) / pitches
        pieces.append(times[done : a + 1])
        flags.append(np.zeros(a + 1 - done, dtype=bool))
        first_new = sum(len(p) for p in pieces) - 1
        pieces.append(inserted)
        flags.append(np.ones(len(inserted), dtype=bool))
        result.spans.append((first_new, pitches))
        result.span_dropouts.append(
            list(inserted[: len(inserted) - len(inner)]) if len(inserted) > len(inner) else []
        )
        if len(inserted) > len(inner):
            result.dropouts += list(inserted[: len(inserted) - len(inner)])
        elif len(inserted) < len(inner):
            result.extras += list(inner[: len(inner) - len(inserted)])
        else:
            result.retimed += list(inner)
        if pitches - 1 > max_fill:
            result.gaps.append((float(times[a]), float(times[b])))
        done = b
    pieces.append(times[done:])
    flags.append(np.zeros(len(times) - done, dtype=bool))
    result.times, result.synthetic = np.concatenate(pieces), np.concatenate(flags)
    return result, tolerance


def _respace(times: np.ndarray, spans: list[tuple[int, int]], spacing: np.ndarray) -> None:
    """Place inserted edges by the teeth's pitch and the speed's trend (in place).

    The time of an edge is a smooth function of the shaft angle: a cubic in angle fitted to the
    three real edges either side of a span (by their pitches) gives the inserted edges, so the
    speed keeps its slope across a missing-tooth gap or a dropout instead of standing still
    (constant speed over the span, -0.3 % at each end of a 60-2 gap at 300 rpm/s). Without
    enough neighbours, the edges divide the span by pitch, evenly in time.
    """
    teeth = len(spacing)
    n = len(times)
    for first, pitches in spans:
        idx = first + np.arange(pitches + 1)
        pitch = spacing[(first + np.arange(pitches)) % teeth]
        inner_angle = np.cumsum(pitch)[:-1]
        before = np.arange(max(0, first - 3), first)
        after = np.arange(first + pitches + 1, min(n, first + pitches + 4))
        if len(before) + len(after) >= 3:
            known = np.concatenate((before, [first, first + pitches], after))
            known.sort()
            k = np.arange(known[0], known[-1] + 1)
            angle = np.concatenate(([0.0], np.cumsum(spacing[k[:-1] % teeth])))
            at = dict(zip(k.tolist(), angle.tolist(), strict=True))
            x = np.array([at[j] for j in known]) - at[first]
            y = times[known] - times[first]
            scale = max(float(np.max(np.abs(x))), 1e-12)
            coef = np.polyfit(x / scale, y, min(3, len(known) - 1))
            placed = times[first] + np.polyval(coef, inner_angle / scale)
            if np.all(np.diff(np.concatenate(([times[first]], placed, [times[idx[-1]]]))) > 0):
                times[first + 1 : first + pitches] = placed
                continue
        fraction = inner_angle / pitch.sum()
        t0, t1 = times[first], times[first + pitches]
        times[first + 1 : first + pitches] = t0 + (t1 - t0) * fraction


def shaft_ratio_from_engine(
    edge_times_s: np.ndarray, teeth: int, engine_time_s: np.ndarray, engine_rpm: np.ndarray
) -> float | None:
    """This shaft's speed over the engine's: the median over the run of their ratio.

    Both speeds are means over the same windows of one shaft revolution (``teeth`` intervals:
    free of pitch errors, and of every vibration locked to the revolution, which an
    instantaneous engine speed is not). ``None`` without overlap.
    """
    times = np.asarray(edge_times_s, dtype=np.float64)
    if len(times) <= teeth + 1:
        return None
    rev_time = times[teeth:] - times[:-teeth]
    engine_time_s = np.asarray(engine_time_s, dtype=np.float64)
    engine_rpm = np.asarray(engine_rpm, dtype=np.float64)
    ok = np.isfinite(engine_rpm)
    if ok.sum() < 2:
        return None
    t_e, rpm_e = engine_time_s[ok], np.abs(engine_rpm[ok])
    start, end = times[:-teeth], times[teeth:]
    inside = (start >= t_e[0]) & (end <= t_e[-1])
    if not inside.any():
        return None
    # engine revolutions × 60 (rpm·s) by the trapezoidal integral, then its mean over each window
    turns = np.concatenate(([0.0], np.cumsum(0.5 * (rpm_e[1:] + rpm_e[:-1]) * np.diff(t_e))))
    engine = (np.interp(end[inside], t_e, turns) - np.interp(start[inside], t_e, turns)) / (
        rev_time[inside]
    )
    shaft = 60.0 / rev_time[inside]
    good = np.abs(engine) > 1.0
    if not good.any():
        return None
    return float(np.median(shaft[good] / np.abs(engine[good])))


def engine_harmonics(
    teeth: int,
    shaft_ratio: float,
    revolutions: float,
    max_engine_order: float = DEFAULT_MAX_ENGINE_ORDER,
) -> dict[int, float]:
    """Tooth-pattern harmonics an engine order of interest falls on: ``{harmonic: engine order}``.

    Engine half order ``k`` (0.5, 1, … ``max_engine_order``) turns at ``k × engine speed``,
    i.e. at shaft order ``k / shaft_ratio`` (``shaft_ratio`` = shaft speed / engine speed). The
    pitch-error pattern of a ``teeth`` wheel has harmonics ``m = 1 … teeth / 2`` of the shaft;
    averaged per tooth over ``revolutions`` revolutions, a vibration ``δ`` shaft orders off a
    harmonic leaks into it by ``|sin(π δ R) / (R sin(π δ))|``, so harmonics within
    ``δ < 1.5 / R`` of an engine order cannot be told from it; nor within the uncertainty of a
    measured ratio (``RATIO_UNCERTAINTY`` of the shaft order): they are returned.
    """
    if not shaft_ratio > 0:
        raise IngestError(f"shaft ratio must be positive, got {shaft_ratio!r}")
    base_tol = 1.5 / max(revolutions, 1.0)
    found: dict[int, float] = {}
    steps = int(np.floor(max_engine_order / ENGINE_ORDER_STEP + 1e-9))
    for j in range(1, steps + 1):
        k = j * ENGINE_ORDER_STEP
        shaft_order = k / shaft_ratio
        m = round(shaft_order)
        tol = max(base_tol, RATIO_UNCERTAINTY * shaft_order)
        if 1 <= m <= teeth // 2 and abs(shaft_order - m) < tol:
            found.setdefault(m, k)
    return found


# Leak of an engine order into the per-tooth pitch estimate (see :func:`inseparable_orders`):
# above LOCKED_LEAK the order is angle-locked to the pitch harmonic over the run (keeping the
# harmonic keeps the order whole), below SEPARATED_LEAK the estimate averages it out.
LOCKED_LEAK = 0.9
SEPARATED_LEAK = 0.1


def order_leak(delta_orders: float, revolutions: float) -> float:
    """Share of a vibration ``δ`` shaft orders off a pitch harmonic that the per-tooth average
    over ``revolutions`` revolutions takes for pitch error: ``|sin(π δ R) / (R sin(π δ))|``
    (the Dirichlet kernel; 1 when locked, ``δ = 0``)."""
    r = max(float(revolutions), 1.0)
    x = np.pi * float(delta_orders)
    if abs(np.sin(x)) < 1e-12:
        return 1.0
    return float(abs(np.sin(x * r) / (r * np.sin(x))))


def inseparable_orders(
    teeth: int,
    shaft_ratio: float,
    revolutions: float,
    max_engine_order: float = DEFAULT_MAX_ENGINE_ORDER,
) -> list[tuple[int, float, float, float]]:
    """Engine orders of interest this run cannot separate from a pitch harmonic of this shaft.

    ``[(harmonic m, engine order k, δ = shaft order − m, leak)]`` for the engine half orders
    ``k`` up to ``max_engine_order`` whose shaft order ``k / shaft_ratio`` lies next to a
    harmonic ``m ≤ teeth / 2`` with a leak (:func:`order_leak`) between ``SEPARATED_LEAK`` and
    ``LOCKED_LEAK``. An order locked to the harmonic (engine side, or a gear that maps it onto
    one exactly; also when ``δ`` is within the uncertainty of a measured ratio,
    ``RATIO_UNCERTAINTY`` of the shaft order) is kept whole by leaving the harmonic
    uncompensated; an order far enough off is averaged out of the estimate. In between neither
    is right: compensating removes the leaked share of the order, keeping the harmonic leaves
    its pitch error ``δ`` shaft orders from the order, which tracking over the same run cannot
    tell apart either.
    """
    if not shaft_ratio > 0:
        raise IngestError(f"shaft ratio must be positive, got {shaft_ratio!r}")
    found: list[tuple[int, float, float, float]] = []
    steps = int(np.floor(max_engine_order / ENGINE_ORDER_STEP + 1e-9))
    for j in range(1, steps + 1):
        k = j * ENGINE_ORDER_STEP
        shaft_order = k / shaft_ratio
        m = round(shaft_order)
        if not 1 <= m <= teeth // 2:
            continue
        delta = shaft_order - m
        if abs(delta) <= RATIO_UNCERTAINTY * shaft_order:
            continue  # locked to the harmonic within what the ratio is known to
        leak = order_leak(delta, revolutions)
        if SEPARATED_LEAK < leak < LOCKED_LEAK:
            found.append((m, k, delta, leak))
    return found


def estimate_tooth_spacing(
    edge_times_s: np.ndarray,
    teeth: int,
    weights: np.ndarray | None = None,
    keep_orders: tuple[float, ...] | None = None,
    keep_harmonics: tuple[int, ...] | None = None,
    allow_unmeasured: bool = False,
) -> np.ndarray | None:
    """Relative pitch of each tooth (mean 1) from edges whose tooth index is k mod ``teeth``.

    Each interval over the mean interval of the revolution centred on it, averaged per tooth.
    Returns None with fewer than three revolutions of usable intervals.

    Vibration locked to the shaft angle (engine orders on a crankshaft-speed shaft) repeats every
    revolution exactly as a pitch error does, so the two cannot be told apart from the run itself.
    ``keep_orders`` lists shaft orders (and their multiples) whose harmonics of the estimated
    pattern are left out of the compensation, so real vibration at those orders is not removed;
    the pitch errors' share at those orders then stays (for that, estimate the pattern on a
    segment without such vibration with ``calibration_s``, or give a measured ``tooth_spacing``).
    ``keep_harmonics`` lists harmonics of the pattern to leave out directly (see
    :func:`engine_harmonics`).
    """
    intervals = np.diff(edge_times_s)
    n, count = teeth, len(intervals)
    if count < 3 * n + n:
        return None
    cumulative = np.concatenate(([0.0], np.cumsum(intervals)))
    # revolution time of the N intervals starting at interval i: exact whatever the pitch errors
    revolution = cumulative[n:] - cumulative[:-n]  # index i = window [i, i + n)
    k = np.arange(count)
    if n % 2:
        start = k - (n - 1) // 2
        valid = (start >= 0) & (start + n <= count)
        centred = np.where(valid, revolution[np.clip(start, 0, len(revolution) - 1)], np.nan)
    else:
        start = k - n // 2
        valid = (start >= 0) & (start + 1 + n <= count)
        a = revolution[np.clip(start, 0, len(revolution) - 1)]
        b = revolution[np.clip(start + 1, 0, len(revolution) - 1)]
        centred = np.where(valid, 0.5 * (a + b), np.nan)
    ratio = intervals * n / centred
    usable = valid & np.isfinite(ratio)
    if weights is not None:
        usable &= weights > 0
    tooth = k % n
    sums = np.bincount(tooth[usable], weights=ratio[usable], minlength=n)
    counts = np.bincount(tooth[usable], minlength=n)
    measured = counts >= 3
    if not measured.any() or (not allow_unmeasured and not measured.all()):
        return None
    if measured.all():
        spacing = sums / counts
        spacing = spacing / spacing.mean()
    else:
        # the pitches of a missing-tooth gap are not measured one by one: they are taken as
        # nominal, the measured teeth relative to their own mean (a bias common to every
        # ratio, e.g. from the acceleration, must not pile up on the gap)
        spacing = np.ones(n)
        measured_ratio = sums[measured] / counts[measured]
        spacing[measured] = measured_ratio / measured_ratio.mean()
    if keep_orders or keep_harmonics:
        pattern = np.fft.rfft(spacing - 1.0)
        harmonics = np.arange(len(pattern))
        for order in keep_orders or ():
            if order <= 0:
                raise IngestError(f"keep_orders must be positive shaft orders, got {order!r}")
            multiple = harmonics / order
            pattern[(harmonics > 0) & (np.abs(multiple - np.round(multiple)) < 1e-9)] = 0.0
        for m in keep_harmonics or ():
            if 0 < m < len(pattern):
                pattern[m] = 0.0
        spacing = 1.0 + np.fft.irfft(pattern, n)
    return spacing


def edges_to_speed(
    edge_times_s: np.ndarray,
    teeth: int,
    *,
    out_rate_hz: float | None = None,
    compensate: bool = True,
    tooth_spacing: np.ndarray | None = None,
    calibration_s: tuple[float, float] | None = None,
    keep_orders: tuple[float, ...] | None = None,
    shaft_ratio: float | None = None,
    engine_speed: tuple[np.ndarray, np.ndarray] | None = None,
    max_engine_order: float = DEFAULT_MAX_ENGINE_ORDER,
    missing: int = 0,
    index_times_s: np.ndarray | None = None,
    tolerance: float | None = None,
    max_fill: int = 4,
    median_window: int = 9,
    lowpass_hz: float | None = None,
    start_s: float | None = None,
    end_s: float | None = None,
) -> SpeedResult:
    """Instantaneous speed [rpm] on a uniform time base from edge times [s] of a ``teeth`` wheel.

    Parameters
    ----------
    edge_times_s : one timestamp per tooth edge (same edge polarity), in seconds.
    teeth : teeth (pulses) per revolution.
    out_rate_hz : output sample rate [Hz]; default the next power of two above the highest edge
        rate, which keeps every order up to teeth/2. Output instants are integer multiples of
        1/out_rate_hz, so channels resampled at one rate share their time base.
    compensate : estimate and remove tooth-spacing (pitch) errors.
    tooth_spacing : known relative pitch per tooth (mean 1), tooth 0 following the first edge;
        overrides the estimate.
    calibration_s : (start, end) [s] of the segment the pitch is estimated from (default all).
    keep_orders : shaft orders (with their multiples) left out of the estimated compensation,
        because vibration locked to the shaft angle at them is real (see
        :func:`estimate_tooth_spacing`). Overrides the engine orders below.
    shaft_ratio, engine_speed : this shaft's speed over the engine's, or the engine speed
        ``(time_s, rpm)`` to take it from (the median ratio over the run). With either, the
        estimate leaves alone every engine half order up to ``max_engine_order`` mapped onto
        this shaft (:func:`engine_harmonics`); a warning names the engine orders the run
        cannot separate from a pitch harmonic (:func:`inseparable_orders`).
    max_engine_order : highest engine order of interest (default 12).
    missing : teeth missing from the wheel (a 60−2 wheel: ``teeth=60, missing=2``): the gap,
        once per revolution, is a reference mark, not a dropout; edges are placed in it by the
        tooth pitch so the speed is right across it (``reference_s`` holds the gap ends).
    index_times_s : times of a once-per-revolution index pulse: the reference marks; every
        revolution between two must hold ``teeth`` edges (else a warning names it).
    tolerance : how far an interval's ratio to the running median of intervals may be from 1
        before it is irregular (default from the spread of the ratios, within 0.1 … 0.4).
    max_fill : up to this many consecutive missing pulses are bridged; more is a signal loss (NaN).
    lowpass_hz : optional zero-phase low-pass (4th-order Butterworth) of the output [Hz], to
        average edge-timing jitter; it also attenuates real vibration above that frequency.
    start_s, end_s : limit the output time span [s].
    """
    if teeth is None or int(teeth) != teeth or teeth < 1:
        raise IngestError(f"teeth per revolution must be a positive integer, got {teeth!r}")
    teeth = int(teeth)
    times = np.asarray(edge_times_s, dtype=np.float64)
    warnings: list[str] = []
    if len(times) < 4:
        raise IngestError(f"too few edges to compute a speed: {len(times)} (need at least 4)")
    steps = np.diff(times)
    if np.any(steps <= 0):
        bad = np.flatnonzero(steps <= 0)
        warnings.append(
            f"{len(bad)} edge times not increasing (first at {times[bad[0] + 1]:.6f} s); sorted "
            "and duplicates dropped"
        )
        times = np.unique(times)
    if not 0 <= int(missing) < teeth - 1:
        raise IngestError(f"missing teeth must be 0 … {teeth - 2}, got {missing!r}")
    missing = int(missing)
    index_s = None
    if index_times_s is not None:  # checked on the edges as measured, before any repair
        index_s = _check_index(times, teeth - missing, np.asarray(index_times_s, float), warnings)
    repair, tolerance = _repair_edges(
        times, tolerance, max_fill, max(median_window, 2 * missing + 3)
    )
    reference_s = _reference_gaps(repair, teeth, missing, warnings) if missing else None
    times, synthetic, gaps = repair.times, repair.synthetic, repair.gaps
    if repair.spans:
        _respace(times, repair.spans, np.ones(teeth))  # follow the speed's trend
    dropouts, extra_times = np.asarray(repair.dropouts), np.asarray(repair.extras)
    if len(dropouts):
        warnings.append(
            f"{len(dropouts)} missing pulses (dropouts) bridged, first at {dropouts[0]:.6f} s"
        )
    if len(extra_times):
        warnings.append(
            f"{len(extra_times)} extra pulses (noise) removed, first at {extra_times[0]:.6f} s"
        )
    if repair.retimed:
        warnings.append(
            f"{len(repair.retimed)} distorted pulses re-timed, first at {repair.retimed[0]:.6f} s"
        )
    if repair.unresolved:
        warnings.append(
            f"{len(repair.unresolved)} irregular tooth intervals (more than {tolerance:.0%} off "
            f"the running median) left as measured, first at {repair.unresolved[0]:.6f} s"
        )
    for gap in gaps:
        warnings.append(f"signal loss from {gap[0]:.6f} s to {gap[1]:.6f} s: speed is NaN there")

    spacing = None
    if tooth_spacing is not None:
        spacing = np.asarray(tooth_spacing, dtype=np.float64)
        if spacing.shape != (teeth,):
            raise IngestError(f"tooth_spacing must hold {teeth} values, got {spacing.shape}")
        spacing = spacing / spacing.mean()
    elif compensate and teeth > 1:
        # intervals touching an inserted edge carry no pitch information
        weights = ~(synthetic[:-1] | synthetic[1:])
        if calibration_s is not None:
            middle = 0.5 * (times[:-1] + times[1:])
            weights &= (middle >= calibration_s[0]) & (middle <= calibration_s[1])
        keep_harmonics = _engine_keep(
            times, teeth, keep_orders, shaft_ratio, engine_speed, max_engine_order, warnings
        )
        spacing = estimate_tooth_spacing(
            times, teeth, weights, keep_orders, keep_harmonics, allow_unmeasured=missing > 0
        )
        if spacing is not None and repair.spans:
            _respace(times, repair.spans, spacing)
            dropouts = times[synthetic][: len(dropouts)] if len(dropouts) else dropouts
        if spacing is None:
            warnings.append(
                "fewer than four revolutions of edges: tooth-spacing errors not compensated"
            )
    pitch = (
        2.0
        * np.pi
        / teeth
        * (
            spacing[np.arange(len(times) - 1) % teeth]
            if spacing is not None
            else np.ones(len(times) - 1)
        )
    )
    angle = np.concatenate(([0.0], np.cumsum(pitch)))

    intervals = np.diff(times)
    interval_speed = pitch / intervals  # mean angular speed over each interval [rad/s]
    middle = 0.5 * (times[:-1] + times[1:])

    if out_rate_hz is None:
        highest = 1.0 / np.min(intervals)
        out_rate_hz = float(2.0 ** np.ceil(np.log2(highest)))
    out_rate_hz = float(out_rate_hz)
    if not out_rate_hz > 0:
        raise IngestError(f"output rate must be positive, got {out_rate_hz!r} Hz")
    first = times[0] if start_s is None else max(times[0], start_s)
    last = times[-1] if end_s is None else min(times[-1], end_s)
    i0, i1 = int(np.ceil(first * out_rate_hz - 1e-9)), int(np.floor(last * out_rate_hz + 1e-9))
    out_time = np.arange(i0, i1 + 1) / out_rate_hz
    period = 1.0 / out_rate_hz

    # The mean speed of an interval is the speed at its middle to second order; the fourth-order
    # cell-average correction and a cubic spline between middles keep what a boxcar over one
    # pitch and a linear interpolation took (-1.6 % and -0.8 % at shaft order 9 of 128 teeth).
    speed = _speed_segments(out_time, middle, interval_speed, gaps)
    index = np.clip(np.searchsorted(times, out_time, side="right") - 1, 0, len(intervals) - 1)
    short = intervals[index] < period
    if short.any():
        # decimation: the angle change over one output period (boxcar average)
        lo = np.clip(out_time[short] - period / 2, times[0], times[-1])
        hi = np.clip(out_time[short] + period / 2, times[0], times[-1])
        speed[short] = (np.interp(hi, times, angle) - np.interp(lo, times, angle)) / np.maximum(
            hi - lo, 1e-300
        )
    speed_rpm = speed * 60.0 / (2.0 * np.pi)
    if lowpass_hz is not None and len(speed_rpm) > 30:
        from scipy.signal import butter, sosfiltfilt

        if not 0 < lowpass_hz < out_rate_hz / 2:
            raise IngestError(
                f"lowpass_hz must lie between 0 and half the output rate ({out_rate_hz / 2:g} Hz), "
                f"got {lowpass_hz!r}"
            )
        sos = butter(4, lowpass_hz, fs=out_rate_hz, output="sos")
        speed_rpm = sosfiltfilt(sos, speed_rpm)
    half = 0.5 * float(np.median(intervals))
    for gap_start, gap_end in gaps:
        # also the half intervals at both ends, interpolated towards the gap's mean speed
        speed_rpm[(out_time > gap_start - half) & (out_time < gap_end + half)] = np.nan
    reference_tooth = None
    if index_s is not None:
        reference_s = index_s
    if reference_s is not None and len(reference_s):
        first = int(np.searchsorted(times, reference_s[0] - 1e-9))
        reference_tooth = first % teeth
    return SpeedResult(
        time_s=out_time,
        speed_rpm=speed_rpm,
        rate_hz=out_rate_hz,
        teeth=teeth,
        edge_times_s=times,
        dropouts_s=dropouts,
        extra_pulses_s=extra_times,
        gaps_s=gaps,
        tooth_spacing=spacing,
        warnings=warnings,
        reference_s=reference_s,
        reference_tooth=reference_tooth,
    )


def _reference_gaps(repair: _Repair, teeth: int, missing: int, warnings: list[str]) -> np.ndarray:
    """Take the missing-tooth gaps out of the repaired spans' dropouts: they are the reference.

    A gap is a repaired span of ``missing + 1`` pitches with no edge inside; the gaps of a wheel
    come once per revolution, so they share one position modulo ``teeth`` in the repaired edge
    list (the most common one; spans elsewhere stay dropouts). Returns the times of the first
    edge after each gap.
    """
    candidates = [
        i
        for i, (first, pitches) in enumerate(repair.spans)
        if pitches == missing + 1 and len(repair.span_dropouts[i]) == missing
    ]
    if not candidates:
        warnings.append(
            f"no {missing}-tooth gap found on this {teeth}-{missing} wheel: no reference mark"
        )
        return np.empty(0)
    residues = np.array([repair.spans[i][0] % teeth for i in candidates])
    mode = int(np.bincount(residues, minlength=teeth).argmax())
    gaps = [i for i, r in zip(candidates, residues, strict=True) if r == mode]
    inserted = {t for i in gaps for t in repair.span_dropouts[i]}
    repair.dropouts = [t for t in repair.dropouts if t not in inserted]
    revolutions = (len(repair.times) - 1) / teeth
    if len(gaps) < revolutions - 1.5:
        warnings.append(
            f"the {teeth}-{missing} wheel's gap was found {len(gaps)} times in "
            f"{revolutions:.1f} revolutions"
        )
    return np.array([repair.times[repair.spans[i][0] + repair.spans[i][1]] for i in gaps])


def _check_index(
    times: np.ndarray, teeth: int, index_s: np.ndarray, warnings: list[str]
) -> np.ndarray:
    """Index pulses as reference marks; each revolution between two must hold ``teeth`` edges
    (the teeth present: 58 on a 60-2 wheel)."""
    index_s = np.sort(index_s[(index_s >= times[0]) & (index_s <= times[-1])])
    if len(index_s) < 2:
        warnings.append("fewer than two index pulses within the edges: no revolution check")
        return index_s
    counts = np.diff(np.searchsorted(times, index_s))
    wrong = np.flatnonzero(counts != teeth)
    if len(wrong):
        warnings.append(
            f"{len(wrong)} of {len(counts)} revolutions between index pulses do not hold "
            f"{teeth} edges (first from {index_s[wrong[0]]:.6f} s: {counts[wrong[0]]} edges)"
        )
    return index_s


def _point_values(means: np.ndarray) -> np.ndarray:
    """Speeds at the intervals' middles from their means (cell averages), to fourth order.

    A mean over an interval ``h`` is ``u + h² u'' / 24 + O(h⁴)`` of the value ``u`` at its middle;
    with the second difference of the neighbouring means for ``h² u''``,
    ``u ≈ ū_i − (ū_{i+1} − 2 ū_i + ū_{i−1}) / 24`` (the ends keep their means). A tone at shaft
    order ``k`` of an ``N``-tooth wheel keeps its amplitude to ``O((π k / N)⁴)`` instead of losing
    ``(π k / N)² / 6``; white timing noise grows by 8 % RMS.
    """
    out = means.astype(np.float64, copy=True)
    if len(means) >= 3:
        out[1:-1] -= (means[2:] - 2.0 * means[1:-1] + means[:-2]) / 24.0
    return out


def _speed_segments(out_time, middle, interval_speed, gaps) -> np.ndarray:
    """Point values and spline per stretch between signal losses (a loss is never bridged)."""
    if not gaps:
        return _speed_at(out_time, middle, _point_values(interval_speed))
    lost = np.zeros(len(middle), dtype=bool)
    for a, b in gaps:
        lost |= (middle > a) & (middle < b)
    speed = np.interp(out_time, middle, interval_speed)  # only the lost spans keep this
    bounds = np.flatnonzero(np.diff(np.concatenate(([0], (~lost).astype(np.int8), [0]))))
    for lo, hi in zip(bounds[::2], bounds[1::2], strict=True):
        m, v = middle[lo:hi], _point_values(interval_speed[lo:hi])
        here = (out_time >= m[0]) & (out_time <= m[-1])
        speed[here] = _speed_at(out_time[here], m, v)
    return speed


def _speed_at(out_time: np.ndarray, middle: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Cubic spline through ``(middle, values)`` at ``out_time`` (clamped to the ends)."""
    if len(middle) < 4:
        return np.interp(out_time, middle, values)
    from scipy.interpolate import CubicSpline

    spline = CubicSpline(middle, values, bc_type="natural", extrapolate=False)
    return spline(np.clip(out_time, middle[0], middle[-1]))


def _engine_keep(
    times: np.ndarray,
    teeth: int,
    keep_orders,
    shaft_ratio: float | None,
    engine_speed,
    max_engine_order: float,
    warnings: list[str],
) -> tuple[int, ...] | None:
    """Harmonics of the pitch pattern the engine orders fall on (None: not known or overridden)."""
    if keep_orders:
        return None  # the user's override
    if shaft_ratio is None and engine_speed is not None:
        shaft_ratio = shaft_ratio_from_engine(times, teeth, engine_speed[0], engine_speed[1])
        if shaft_ratio is None:
            warnings.append(
                "no overlap with the engine speed: its orders cannot be mapped onto this shaft, "
                "and the tooth-spacing estimate may take them for pitch errors (give keep_orders)"
            )
            return None
    if shaft_ratio is None:
        return None
    revolutions = (len(times) - 1) / teeth
    found = engine_harmonics(teeth, shaft_ratio, revolutions, max_engine_order)
    # each tooth's pitch is averaged over the revolutions whose centred window fits: one less
    clashes = inseparable_orders(teeth, shaft_ratio, max(revolutions - 1.0, 1.0), max_engine_order)
    if clashes:
        # only what cannot be separated: orders locked to a harmonic (kept whole) or far
        # enough off it (averaged out) are the compensation working as designed
        pairs = "; ".join(
            f"engine order {k:g} = shaft order {m + d:.4g}, next to pitch harmonic {m} "
            f"({leak:.0%} of it would be taken for pitch error)"
            for m, k, d, leak in clashes
        )
        warnings.append(
            f"engine orders this run cannot separate from tooth-pitch harmonics of this shaft "
            f"(speed {shaft_ratio:.4g} x engine, {teeth}-tooth wheel, {revolutions:.0f} "
            f"revolutions): {pairs}. Those harmonics are left uncompensated, so their pitch "
            f"errors stay next to the orders; give a measured tooth_spacing, or a calibration_s "
            f"window without engine vibration, to separate them"
        )
    return tuple(sorted(found))


def pulses_to_speed(
    signal: np.ndarray,
    rate_hz: float,
    teeth: int,
    *,
    out_rate_hz: float | None = None,
    start_s: float = 0.0,
    threshold: tuple[float, float] | None = None,
    hysteresis: float = DEFAULT_HYSTERESIS,
    **options,
) -> SpeedResult:
    """Instantaneous speed [rpm] from a sampled pulse-sensor signal (e.g. a magnetic pickup, V).

    ``signal`` sampled at ``rate_hz`` [Hz] from ``start_s`` [s]; ``teeth`` pulses per revolution.
    Edges as :func:`detect_edges`, then :func:`edges_to_speed` with ``out_rate_hz`` and
    ``options`` (compensation, dropout detection, calibration window …).
    """
    edges = detect_edges(
        signal, rate_hz, start_s=start_s, threshold=threshold, hysteresis=hysteresis
    )
    if len(edges) < 4:
        raise IngestError(
            f"only {len(edges)} pulses found in {len(signal)} samples: check the thresholds "
            f"({threshold or 'automatic'}) and the signal"
        )
    return edges_to_speed(edges, teeth, out_rate_hz=out_rate_hz, **options)


def channel_to_speed(channel, teeth: int | None = None, **options) -> SpeedResult:
    """Speed of a :class:`SampledChannel` (unit V: pulses) or :class:`EdgeChannel`.

    ``teeth`` defaults to the channel's sensor metadata ``meta["teeth"]``.
    """
    teeth = teeth if teeth is not None else channel.meta.get("teeth")
    if teeth is None:
        raise IngestError(
            f"channel {channel.name!r}: teeth per revolution unknown (give it in the manifest's "
            "sensors or the test log's sensor metadata)"
        )
    if hasattr(channel, "edge_times_s"):
        return edges_to_speed(channel.edge_times_s, int(teeth), **options)
    return pulses_to_speed(
        channel.data, channel.rate_hz, int(teeth), start_s=channel.start_s, **options
    )


def stream_speed(
    chunks, teeth: int, *, threshold: tuple[float, float] | None = None, **options
) -> SpeedResult:
    """Speed from a pulse signal given as an iterable of :class:`SampledChannel` pieces.

    Memory holds one chunk and the edges, so a channel larger than memory can be processed, e.g.
    ``stream_speed(ingest.testlog.iter_channel_chunks(path, "flywheel"), 60)``. Without
    ``threshold`` the thresholds come from the first chunk.
    """
    detector = None
    for piece in chunks:
        if detector is None:
            lower, upper = threshold if threshold is not None else (None, None)
            detector = EdgeDetector(piece.rate_hz, piece.start_s, lower, upper)
        detector.feed(piece.data)
    if detector is None:
        raise IngestError("no samples to compute a speed from")
    return edges_to_speed(detector.edge_times_s(), teeth, **options)
