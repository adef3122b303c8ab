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

from dataclasses import dataclass, field, fields, replace

import numpy as np

from . import speed_kernels
from .diagnostics import ChannelDiagnostics, Span, timing_snr_db
from .edge_repair import _check_index, _repair_edges, _repair_warnings, _respace, _sorted_edges
from .edges import (  # noqa: F401  (the edge detectors: their home is ingest.edges)
    ADAPTIVE_HYSTERESIS,
    DEFAULT_HYSTERESIS,
    INIT_SAMPLES,
    EdgeDetector,
    auto_thresholds,
    detect_edges,
)
from .errors import IngestError, OrderLimitError
from .speed_kernels import numba_loaded
from .tooth_spacing import (  # noqa: F401  (re-exported: their home is ingest.tooth_spacing)
    DEFAULT_MAX_ENGINE_ORDER,
    _engine_keep,
    align_measured,
    engine_harmonics,
    estimate_tooth_spacing,
    inseparable_orders,
    measured_positions,
    order_leak,
    shaft_ratio_from_engine,
)
from .wheel_gaps import find_wheel_gaps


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
    diagnostics: ChannelDiagnostics | None = None  # spans, counts, trust (ingest.diagnostics)

    @property
    def start_s(self) -> float:
        return float(self.time_s[0]) if len(self.time_s) else 0.0

    @property
    def max_order(self) -> float:
        """Highest order this channel resolves: teeth/2."""
        return self.teeth / 2.0


@dataclass(frozen=True, eq=False)
class SpeedSettings:
    """How edge times become a speed: the options of :func:`edges_to_speed` (one frozen object).

    Fields (all optional):

    out_rate_hz : output sample rate [Hz]; default the next power of two above the highest edge
        rate, which keeps every order up to teeth/2. Output instants are integer multiples of
        1/out_rate_hz, so channels resampled at one rate share their time base.
    compensate : estimate and remove tooth-spacing (pitch) errors.
    tooth_spacing : the wheel's measured pitch per tooth (any unit, taken relative to its mean):
        ``teeth`` values, or ``teeth - missing`` on a missing-tooth wheel (the gap as one), from
        the reference tooth (the first after the gap, or at the index pulse); without a
        reference it is placed where it correlates best with the run's own pattern
        (:func:`ingest.tooth_spacing.align_measured`). It replaces the estimate, which cannot
        tell a pitch error from vibration at an engine order.
    spacing_offset : the position in ``tooth_spacing`` of the pitch after the first edge, when
        its placement is known (a live stream's rolled spacing); overrides the placement.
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
    median_window : intervals in the running median the intervals are compared with.
    lowpass_hz : optional zero-phase low-pass (4th-order Butterworth) of the output [Hz], to
        average edge-timing jitter; it also attenuates real vibration above that frequency.
    start_s, end_s : limit the output time span [s].
    """

    out_rate_hz: float | None = None
    compensate: bool = True
    tooth_spacing: np.ndarray | None = None
    spacing_offset: int | None = None
    calibration_s: tuple[float, float] | None = None
    keep_orders: tuple[float, ...] | None = None
    shaft_ratio: float | None = None
    engine_speed: tuple[np.ndarray, np.ndarray] | None = None
    max_engine_order: float = DEFAULT_MAX_ENGINE_ORDER
    missing: int = 0
    index_times_s: np.ndarray | None = None
    tolerance: float | None = None
    max_fill: int = 4
    median_window: int = 9
    lowpass_hz: float | None = None
    start_s: float | None = None
    end_s: float | None = None

    def with_(self, **changes) -> SpeedSettings:
        """A copy with ``changes`` (unknown names are an error naming them)."""
        unknown = sorted(set(changes) - {f.name for f in fields(self)})
        if unknown:
            raise IngestError(
                f"unknown speed option(s): {', '.join(unknown)} (known: "
                f"{', '.join(f.name for f in fields(self))})"
            )
        return replace(self, **changes)


def edges_to_speed(
    edge_times_s: np.ndarray, teeth: int, settings: SpeedSettings | None = None, **options
) -> SpeedResult:
    """Instantaneous speed [rpm] on a uniform time base from edge times [s] of a ``teeth`` wheel.

    ``edge_times_s``: one timestamp per tooth edge (same edge polarity), in seconds; ``teeth``:
    teeth (pulses) per revolution. How: ``settings`` (:class:`SpeedSettings`), with ``options``
    (its field names as keywords, e.g. ``out_rate_hz=4096, compensate=False``) overriding it.
    """
    s = (settings or SpeedSettings()).with_(**options) if options else settings or SpeedSettings()
    if teeth is None or int(teeth) != teeth or teeth < 1:
        raise IngestError(f"teeth per revolution must be a positive integer, got {teeth!r}")
    teeth = int(teeth)
    warnings: list[str] = []
    times = _sorted_edges(edge_times_s, warnings)
    if not 0 <= int(s.missing) < teeth - 1:
        raise IngestError(f"missing teeth must be 0 … {teeth - 2}, got {s.missing!r}")
    missing = int(s.missing)
    index_s = None
    if s.index_times_s is not None:  # checked on the edges as measured, before any repair
        index_s = _check_index(times, teeth - missing, np.asarray(s.index_times_s, float), warnings)
    wheel = _WheelFill(times, teeth, missing, warnings) if missing else None
    if wheel is not None:
        times = wheel.times
    repair, tolerance = _repair_edges(times, s.tolerance, s.max_fill, s.median_window)
    times = repair.times
    spans, synthetic = list(repair.spans), repair.synthetic.copy()
    if wheel is not None:
        wheel.mark(times, spans, synthetic, repair)
    dropout_index = np.searchsorted(times, repair.dropouts)  # they move when re-spaced
    if spans:
        _respace(times, spans, np.ones(teeth))  # follow the speed's trend
    _repair_warnings(repair, tolerance, warnings)
    reference = _reference_edge(times, wheel, index_s)
    spacing = _pitch(times, teeth, spans, synthetic, s, warnings, reference)
    lost = sorted(repair.gaps + (wheel.missed_s if wheel is not None else []))
    # half the median interval: how far a span without speed reaches past its edges (computed
    # once for the resampling and the diagnostics)
    half = 0.5 * float(speed_kernels.median(np.diff(times)))
    out_time, speed_rpm, rate = _resampled_speed(times, teeth, spacing, lost, s, half)
    reference_s = wheel.reference_s if wheel is not None else None
    reference_tooth = None
    if index_s is not None:
        reference_s = index_s
    if reference_s is not None and len(reference_s):
        first = int(np.searchsorted(times, reference_s[0] - 1e-9))
        reference_tooth = first % teeth
    return SpeedResult(
        time_s=out_time,
        speed_rpm=speed_rpm,
        rate_hz=rate,
        teeth=teeth,
        edge_times_s=times,
        dropouts_s=times[dropout_index] if len(dropout_index) else np.empty(0),
        extra_pulses_s=np.asarray(repair.extras),
        gaps_s=lost,
        tooth_spacing=spacing,
        warnings=warnings,
        reference_s=reference_s,
        reference_tooth=reference_tooth,
        diagnostics=channel_diagnostics(times, teeth, missing, spacing, repair, wheel, half),
    )


def _order_harmonics(orders, teeth: int) -> tuple[int, ...]:
    """Harmonics of a ``teeth`` wheel's pattern that the shaft orders ``orders`` and their
    multiples fall on."""
    if not orders:
        return ()
    return tuple(
        m
        for m in range(1, teeth // 2 + 1)
        if any(abs(m / o - round(m / o)) < 1e-9 for o in orders if o > 0)
    )


def _reference_edge(times: np.ndarray, wheel, index_s) -> int | None:
    """Index of the first reference tooth's edge: after a missing-tooth gap, or the first edge
    at or after an index pulse (None without either)."""
    marks = wheel.reference_s if wheel is not None else index_s
    if marks is None or not len(marks):
        return None
    return int(np.searchsorted(times, marks[0] - 1e-9))


class _WheelFill:
    """A missing-tooth wheel's gaps found (:func:`ingest.wheel_gaps.find_wheel_gaps`) and
    filled with ``missing`` edges each, so that every revolution holds ``teeth`` edges; the
    revolutions whose gap was not found are spans without speed (``missed_s``)."""

    def __init__(self, times: np.ndarray, teeth: int, missing: int, warnings: list[str]):
        found = find_wheel_gaps(times, teeth, missing)
        self.found, self.missing = found, missing
        starts = np.asarray(found.found, dtype=np.int64)
        self.reference_s = times[starts + 1] if len(starts) else np.empty(0)
        self.gap_start_s = times[starts] if len(starts) else np.empty(0)
        last = len(times) - 1
        self.missed_s = [(float(times[a]), float(times[min(b, last)])) for a, b in found.missed]
        inner = np.arange(1, missing + 1) / (missing + 1)
        if len(starts):
            width = times[starts + 1] - times[starts]
            fill = (times[starts][:, None] + width[:, None] * inner[None, :]).ravel()
            self.times = np.sort(np.concatenate((times, fill)))
        else:
            self.times = times
        wheel = f"{teeth}-{missing}"
        if not len(starts):
            warnings.append(f"no gap found on this {wheel} wheel: no reference mark, no speed")
        elif found.missed:
            warnings.append(
                f"the {wheel} wheel's gap was found on {len(starts)} of {found.expected} "
                f"revolutions ({found.found_fraction:.1%}); the {len(found.missed)} without it "
                f"have no speed, first from {self.missed_s[0][0]:.6f} s"
            )
        if found.shifted:
            warnings.append(
                f"{len(found.shifted)} revolutions of the {wheel} wheel did not hold "
                f"{teeth - missing} edges (dropouts or extra pulses), first gap after it at "
                f"{times[found.shifted[0]]:.6f} s"
            )

    def mark(self, times: np.ndarray, spans: list, synthetic: np.ndarray, repair) -> None:
        """The filled gaps as repaired spans of ``times`` (the edges after repair) and their
        inserted edges as synthetic; dropouts bridged inside a revolution without its gap are
        that revolution's, not dropouts."""
        first = np.searchsorted(times, self.gap_start_s)
        for i in first:
            spans.append((int(i), self.missing + 1))
            synthetic[i + 1 : i + 1 + self.missing] = True
        spans.sort()
        if self.missed_s:
            inside = [any(a <= t <= b for a, b in self.missed_s) for t in repair.dropouts]
            repair.dropouts = [t for t, x in zip(repair.dropouts, inside, strict=True) if not x]


def _pitch(
    times: np.ndarray,
    teeth: int,
    spans: list[tuple[int, int]],
    synthetic: np.ndarray,
    s: SpeedSettings,
    warnings: list[str],
    reference: int | None = None,
) -> np.ndarray | None:
    """Relative pitch per tooth (measured, estimated or ``None``) for interval ``j`` at
    ``[j % teeth]``; the edges inserted in ``spans`` (dropouts, a wheel's gaps) are re-spaced by
    it (in place). ``reference``: the index of the edge a measured spacing starts at."""
    if s.tooth_spacing is None and not (s.compensate and teeth > 1):
        return None
    # intervals touching an inserted edge carry no pitch information
    weights = ~(synthetic[:-1] | synthetic[1:])
    if s.calibration_s is not None:
        middle = 0.5 * (times[:-1] + times[1:])
        weights &= (middle >= s.calibration_s[0]) & (middle <= s.calibration_s[1])
    keep_harmonics = _engine_keep(
        times, teeth, s.keep_orders, s.shaft_ratio, s.engine_speed, s.max_engine_order, warnings
    )
    spacing = None
    if s.tooth_spacing is not None:
        positions = measured_positions(s.tooth_spacing, teeth, s.missing)
        if s.spacing_offset is not None:
            spacing = np.roll(positions, -int(s.spacing_offset))
        else:
            vibration = keep_harmonics or _order_harmonics(s.keep_orders, teeth)
            spacing = align_measured(
                positions, times, weights, reference, vibration, warnings, s.missing > 0
            )
    if spacing is None and s.compensate and teeth > 1:
        spacing = estimate_tooth_spacing(
            times, teeth, weights, s.keep_orders, keep_harmonics, allow_unmeasured=s.missing > 0
        )
    if spacing is not None and spans:
        _respace(times, spans, spacing)
    if spacing is None:
        warnings.append(
            "fewer than four revolutions of edges: tooth-spacing errors not compensated"
        )
    return spacing


def _resampled_speed(
    times: np.ndarray,
    teeth: int,
    spacing: np.ndarray | None,
    gaps: list[tuple[float, float]],
    s: SpeedSettings,
    half: float | None = None,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Output instants, speed [rpm] (NaN in signal losses) and rate [Hz] from the edges;
    ``half``: half the median interval (computed here when not given)."""
    # without a signal loss and with numba loaded, the middles and point speeds in one
    # compiled pass (ingest.speed_kernels.interval_speeds: the same numbers)
    fused = not gaps and len(times) > 4 and numba_loaded() and times.dtype == np.float64
    if fused:
        middle, point, shortest = _point_speeds(times, teeth, spacing)
        intervals = None
    else:
        pitch = _pitches(times, teeth, spacing)
        intervals = np.diff(times)
        interval_speed = pitch / intervals  # mean angular speed over each interval [rad/s]
        middle = 0.5 * (times[:-1] + times[1:])
        shortest = np.min(intervals)

    out_rate_hz = s.out_rate_hz
    if out_rate_hz is None:
        highest = 1.0 / shortest
        out_rate_hz = float(2.0 ** np.ceil(np.log2(highest)))
    out_rate_hz = float(out_rate_hz)
    if not out_rate_hz > 0:
        raise IngestError(f"output rate must be positive, got {out_rate_hz!r} Hz")
    first = times[0] if s.start_s is None else max(times[0], s.start_s)
    last = times[-1] if s.end_s is None else min(times[-1], s.end_s)
    i0, i1 = int(np.ceil(first * out_rate_hz - 1e-9)), int(np.floor(last * out_rate_hz + 1e-9))
    period = 1.0 / out_rate_hz
    plain = s.lowpass_hz is None and not shortest < period  # no decimation nor low-pass
    if fused and plain:
        # the grid, the spline on it and rpm in one compiled pass: the same numbers
        done = _grid_speed_rpm(middle, point, i0, i1 + 1 - i0, out_rate_hz, True)
        if done is not None:
            return done[0], done[1], out_rate_hz
    out_time = np.arange(i0, i1 + 1) / out_rate_hz

    # The mean speed of an interval is the speed at its middle to second order; the fourth-order
    # cell-average correction and a cubic spline between middles keep what a boxcar over one
    # pitch and a linear interpolation took (-1.6 % and -0.8 % at shaft order 9 of 128 teeth).
    if fused:
        speed = _speed_at(out_time, middle, point)
    else:
        speed = _speed_segments(out_time, middle, interval_speed, gaps)
    short = np.zeros(0, dtype=bool)
    if shortest < period:  # else no output period holds a whole interval
        if intervals is None:
            pitch, intervals = _pitches(times, teeth, spacing), np.diff(times)
        index = np.searchsorted(times, out_time, side="right") - 1
        short = intervals[np.clip(index, 0, len(intervals) - 1)] < period
    if short.any():
        # decimation: the angle change over one output period (boxcar average)
        angle = np.concatenate(([0.0], np.cumsum(pitch)))
        lo = np.clip(out_time[short] - period / 2, times[0], times[-1])
        hi = np.clip(out_time[short] + period / 2, times[0], times[-1])
        speed[short] = (np.interp(hi, times, angle) - np.interp(lo, times, angle)) / np.maximum(
            hi - lo, 1e-300
        )
    speed_rpm = speed * 60.0 / (2.0 * np.pi)
    lowpass_hz = s.lowpass_hz
    if lowpass_hz is not None and len(speed_rpm) > 30:
        from scipy.signal import butter, sosfiltfilt

        if not 0 < lowpass_hz < out_rate_hz / 2:
            raise IngestError(
                f"lowpass_hz must lie between 0 and half the output rate ({out_rate_hz / 2:g} Hz), "
                f"got {lowpass_hz!r}"
            )
        sos = butter(4, lowpass_hz, fs=out_rate_hz, output="sos")
        speed_rpm = sosfiltfilt(sos, speed_rpm)
    if half is None:
        half = 0.5 * float(speed_kernels.median(np.diff(times)))
    for gap_start, gap_end in gaps:
        # also the half intervals at both ends, interpolated towards the gap's mean speed
        speed_rpm[(out_time > gap_start - half) & (out_time < gap_end + half)] = np.nan
    return out_time, speed_rpm, out_rate_hz


def _pitches(times: np.ndarray, teeth: int, spacing: np.ndarray | None) -> np.ndarray:
    """The angle [rad] of each edge interval ``j``: 2π/teeth times ``spacing[j % teeth]``."""
    # spacing[j % teeth] for every interval j
    per_tooth = np.resize(spacing, len(times) - 1) if spacing is not None else 1.0
    return 2.0 * np.pi / teeth * np.broadcast_to(per_tooth, (len(times) - 1,))


def _point_speeds(times: np.ndarray, teeth: int, spacing: np.ndarray | None):
    """The intervals' middles, the speeds there (:func:`_point_values` of their means [rad/s])
    and the shortest interval [s], by :func:`ingest.speed_kernels.interval_speeds`."""
    count = len(times) - 1
    middle, point = np.empty(count), np.empty(count)
    use = spacing is not None
    pitch = np.ascontiguousarray(spacing, dtype=np.float64) if use else np.ones(1)
    shortest = speed_kernels.kernel("interval_speeds")(
        times, pitch, use, int(teeth), 2.0 * np.pi / teeth, middle, point
    )
    return middle, point, shortest


def channel_diagnostics(
    times, teeth, missing, spacing, repair, wheel, half: float | None = None
) -> ChannelDiagnostics:
    """The spans and counts of :class:`ingest.diagnostics.ChannelDiagnostics` from the repair
    of the edges and, for a missing-tooth wheel, its gaps (the channel name is set by the
    caller that knows it); ``half``: half the median interval (computed here when not given)."""
    # a span without speed reaches half an interval past its edges (see _resampled_speed)
    if half is None:
        half = 0.5 * float(np.median(np.diff(times)))
    spans = [Span("signal_lost", a - half, b + half) for a, b in repair.gaps]
    spans += [Span("dropout", t, t) for t in repair.dropouts]
    spans += [Span("extra_pulse", t, t) for t in repair.extras]
    spans += [Span("retimed", t, t) for t in repair.retimed]
    spans += [Span("irregular", t, t) for t in repair.unresolved]
    if wheel is not None:
        spans += [Span("gap_not_found", a - half, b + half) for a, b in wheel.missed_s]
    spans.sort(key=lambda x: (x.start_s, x.kind))
    return ChannelDiagnostics(
        channel="",
        wheel=f"{teeth}-{missing}" if missing else f"{teeth}",
        start_s=float(times[0]),
        end_s=float(times[-1]),
        revolutions=(len(times) - 1) / teeth,
        gaps_expected=wheel.found.expected if wheel is not None else None,
        gaps_found=len(wheel.found.found) if wheel is not None else None,
        timing_snr_db=timing_snr_db(times, teeth, spacing),
        spans=spans,
        gap_times_s=wheel.gap_start_s if wheel is not None else None,
    )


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
    if numba_loaded():  # one compiled pass, clamping included (ingest.speed_kernels)
        out = _compiled_spline(middle, values, out_time, middle[0], middle[-1], True)
        if out is not None:
            return out
    return natural_spline(middle, values, np.clip(out_time, middle[0], middle[-1]))


def _compiled_spline(x, y, at, lo=-np.inf, hi=np.inf, ascending=None) -> np.ndarray | None:
    """:func:`ingest.speed_kernels.spline_at` (None: unsorted outputs, a singular system or a
    repeated knot, left to numpy); ``ascending``: ``at`` is sorted (None: find out)."""
    x = np.ascontiguousarray(x, dtype=np.float64)
    y = np.ascontiguousarray(y, dtype=np.float64)
    at = np.ascontiguousarray(at, dtype=np.float64)
    if ascending is None:
        ascending = bool(np.all(at[1:] >= at[:-1]))  # False with a NaN
    if not ascending:  # the kernel walks sorted outputs only
        return None
    out = np.empty(len(at))
    try:
        done = speed_kernels.kernel("spline_at")(x, y, at, float(lo), float(hi), 0, 0.0, False, out)
    except ZeroDivisionError:  # a repeated knot
        return None
    return out if done else None


def _grid_speed_rpm(middle, values, first: int, count: int, rate: float, to_rpm: bool):
    """The output grid ``np.arange(first, first + count) / rate`` and the spline through
    ``(middle, values)`` on it, clamped to the middles (rpm with ``to_rpm``), in one compiled
    pass (:func:`ingest.speed_kernels.spline_at`); None when that cannot be done."""
    if len(middle) < 4 or count < 1:
        return None
    out_time, out = np.empty(count), np.empty(count)
    try:
        done = speed_kernels.kernel("spline_at")(
            middle, values, out_time, middle[0], middle[-1], first, rate, to_rpm, out
        )
    except ZeroDivisionError:  # a repeated knot
        return None
    return (out_time, out) if done else None


def natural_spline(x: np.ndarray, y: np.ndarray, at: np.ndarray) -> np.ndarray:
    """The natural cubic spline through ``(x, y)`` (``x`` increasing, at least 3 points) at
    ``at`` (inside ``[x[0], x[-1]]``): the numbers of ``scipy.interpolate.CubicSpline(x, y,
    bc_type="natural")(at)``, computed as it does (the knot slopes from the same tridiagonal
    system by LAPACK's ``gtsv``, the same Hermite coefficients, each piece summed as
    ``_ppoly.evaluate`` sums it), without importing :mod:`scipy.interpolate` (0.3-0.5 s and
    20 MB of a fresh ingest, issue 29); once numba is loaded, in one compiled pass
    (:func:`ingest.speed_kernels.spline_at`). Checked against scipy in
    ``tests/ingest/test_speed.py`` and ``tests/ingest/test_speed_kernels.py``.
    """
    if numba_loaded() and len(x) >= 3:
        # the same numbers in one compiled pass (ingest.speed_kernels.spline_at)
        out = _compiled_spline(x, y, at)
        if out is not None:
            return out
    from scipy.linalg import solve_banded  # gtsv; scipy.linalg is light beside interpolate

    x = np.asarray(x, dtype=np.float64)
    y = np.asarray(y, dtype=np.float64)
    n = len(x)
    dx = np.diff(x)
    slope = np.diff(y) / dx
    # the knot slopes s: the tridiagonal system of CubicSpline, natural ends (y'' = 0)
    band = np.zeros((3, n))
    band[1, 1:-1] = 2 * (dx[:-1] + dx[1:])
    band[0, 2:] = dx[:-1]
    band[-1, :-2] = dx[1:]
    rhs = np.empty(n)
    rhs[1:-1] = 3 * (dx[1:] * slope[:-1] + dx[:-1] * slope[1:])
    band[1, 0], band[0, 1] = 2 * dx[0], dx[0]
    rhs[0] = -0.5 * 0.0 * dx[0] ** 2 + 3 * (y[1] - y[0])
    band[1, -1], band[-1, -2] = 2 * dx[-1], dx[-1]
    rhs[-1] = 0.5 * 0.0 * dx[-1] ** 2 + 3 * (y[-1] - y[-2])
    s = solve_banded(
        (1, 1), band, rhs[:, None], overwrite_ab=True, overwrite_b=True, check_finite=False
    )[:, 0]
    # CubicHermiteSpline's coefficients, highest power first
    t = (s[:-1] + s[1:] - 2 * slope) / dx
    c0, c1 = t / dx, (slope - s[:-1]) / dx - t
    piece = _pieces(x, np.asarray(at, dtype=np.float64))
    h = at - x[piece]
    h2 = h * h
    return y[:-1][piece] + s[:-1][piece] * h + c1[piece] * h2 + c0[piece] * (h2 * h)


def _pieces(x: np.ndarray, at: np.ndarray) -> np.ndarray:
    """The piece of each of ``at``: ``i`` with ``x[i] <= at < x[i+1]`` (the last piece from
    ``x[-2]`` to ``x[-1]`` inclusive; the end pieces outside), as ``np.searchsorted(x, at,
    "right") - 1`` clipped to ``0 … n-2``, in half its time on sorted ``at``: ``np.interp`` onto
    the knot numbers finds each one from the last (a binary search with a guess), its floor is
    the piece or, rounded up at a knot, the next one, put back by one comparison."""
    n = len(x)
    piece = np.interp(at, x, np.arange(n, dtype=np.float64)).astype(np.intp)
    np.clip(piece, 0, n - 2, out=piece)
    piece -= at < x[piece]
    np.maximum(piece, 0, out=piece)
    return piece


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
