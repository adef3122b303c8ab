"""Pulses → speed as they arrive: edges on a ring buffer, the tooth spacing learned then frozen.

Per channel, :class:`LiveSpeed` finds the edges of each pulse chunk with the streaming
:class:`~torsion.ingest.edges.EdgeDetector` (the same detector ``torsion ingest`` streams a
large file with; its first ``INIT_SAMPLES`` are gathered before it starts, as ingest does), or
takes the edge times of a counter card, and keeps the last ``ring_s`` seconds of edges in a ring
buffer (memory bounded whatever the duration). Over the first ``learn_revolutions`` revolutions
it estimates the tooth spacing (:func:`~torsion.ingest.speed.edges_to_speed`, ingest's own
estimate, with the sensor's ``keep_orders``) and then freezes it: it is reported in the summary
and used for every later speed, rolled to each window's first tooth by correlating the window's
normalised intervals with it (so a dropout before the window does not shift the teeth).

:meth:`LiveSpeed.update` turns the edges that arrived into speed samples on the grid of
integer multiples of ``1 / rate_hz`` (the campaign's speed rate) — ingest's pulse-to-speed on a
window reaching ``CONTEXT_REVOLUTIONS`` back, the output starting where the last one stopped and
ending ``END_INTERVALS`` tooth intervals before the newest edge. That end is the speed's own
latency: three tooth intervals (2 ms on a 132-tooth flywheel at 650 rpm), plus the wait for
``update_s`` of data (:class:`~.session.LiveSettings`).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

CONTEXT_REVOLUTIONS = 2.0
LEARN_REVOLUTIONS = 40
# the output stops this many tooth intervals before the newest edge: the spline's natural end
# condition errs near its last point (0.3 rpm of a 20 rpm order there), not 3 intervals in
END_INTERVALS = 3.0
MAX_RPM = 3000.0  # the ring of edges holds ring_s seconds of a shaft turning this fast


class EdgeRing:
    """The last ``capacity`` edge times [s] in a preallocated array; ``total`` ever added."""

    def __init__(self, capacity: int):
        self.capacity = int(capacity)
        # written once now, so that the memory is taken at the start, not as the ring fills
        self._data = np.full(self.capacity, np.nan, dtype=np.float64)
        self.total = 0

    def add(self, times: np.ndarray) -> None:
        times = np.asarray(times, dtype=np.float64)
        if len(times) >= self.capacity:
            times = times[-self.capacity :]
            self.total += len(times)
            self._data[:] = times
            self._start = 0
            return
        start = self.total % self.capacity
        end = start + len(times)
        if end <= self.capacity:
            self._data[start:end] = times
        else:
            cut = self.capacity - start
            self._data[start:] = times[:cut]
            self._data[: end - self.capacity] = times[cut:]
        self.total += len(times)

    def __len__(self) -> int:
        return min(self.total, self.capacity)

    def window(self, first_s: float = -np.inf, last_s: float = np.inf) -> np.ndarray:
        """The edges held with ``first_s <= t <= last_s``, in time order (a copy of those
        only: a full ring is two sorted segments, searched in place, never copied whole)."""
        n = len(self)
        if n == 0:
            return np.empty(0)
        start = (self.total - n) % self.capacity
        if start + n <= self.capacity:
            segments = (self._data[start : start + n],)
        else:  # the oldest edges at the end of the array, the newest from its start
            segments = (self._data[start:], self._data[: start + n - self.capacity])
        pieces = []
        for segment in segments:
            lo = np.searchsorted(segment, first_s)
            hi = np.searchsorted(segment, last_s, "right")
            if hi > lo:
                pieces.append(segment[lo:hi])
        if not pieces:
            return np.empty(0)
        return pieces[0].copy() if len(pieces) == 1 else np.concatenate(pieces)

    def last(self) -> float:
        return float(self._data[(self.total - 1) % self.capacity]) if self.total else -np.inf


def spacing_roll(times: np.ndarray, spacing: np.ndarray) -> int:
    """The roll of the frozen ``spacing`` (tooth 0 after the learning set's first edge) that
    fits the window of edges ``times`` best: ``np.roll(spacing, -roll)[j]`` is the pitch after
    the window's j-th edge. Each interval over the mean of the revolution around it, folded per
    tooth, is circularly correlated with the spacing (a revolution's mean hides the pitch)."""
    teeth = len(spacing)
    intervals = np.diff(times)
    if len(intervals) < 2 * teeth:
        return -1
    kernel = np.ones(teeth) / teeth
    mean = np.convolve(intervals, kernel, mode="same")
    valid = slice(teeth // 2, len(intervals) - teeth // 2)
    ratio = intervals[valid] / mean[valid]
    index = np.arange(len(intervals))[valid] % teeth
    folded = np.bincount(index, ratio, teeth) / np.maximum(np.bincount(index, None, teeth), 1)
    # correlation of folded[j] with spacing[(j + roll) % teeth] for every roll (by FFT)
    a, b = folded - folded.mean(), spacing - spacing.mean()
    corr = np.fft.irfft(np.conj(np.fft.rfft(a)) * np.fft.rfft(b), teeth)
    return int(np.argmax(corr))


@dataclass
class SpeedUpdate:
    """New speed samples of one channel and what the edge repair found in them."""

    time_s: np.ndarray
    speed_rpm: np.ndarray
    dropouts: int = 0
    extra_pulses: int = 0
    warnings: list[str] = field(default_factory=list)


@dataclass(frozen=True)
class LiveWheel:
    """One pulse wheel as the stream's speed needs it (a channel's ``[[sensors]]`` metadata).

    teeth : teeth per revolution of the full wheel; missing : teeth missing (a 60−2 wheel:
    ``teeth=60, missing=2``); keep_orders : shaft orders left out of the estimated tooth
    spacing; shaft_ratio : this shaft's speed over the engine's, when known; tooth_spacing : the
    wheel's measured pitch per tooth from its reference tooth (it replaces the estimate).
    """

    teeth: int
    missing: int = 0
    keep_orders: tuple[float, ...] | None = None
    shaft_ratio: float | None = None
    tooth_spacing: tuple[float, ...] | None = None

    @classmethod
    def from_meta(cls, meta: dict, shaft_ratio: float | None = None) -> LiveWheel:
        """The wheel of a channel's sensor metadata (``teeth`` required); its ``shaft_ratio``
        (the log's or the manifest's) over the one given, as ingest takes it."""
        spacing = meta.get("tooth_spacing")
        orders = meta.get("keep_orders")
        if meta.get("shaft_ratio") is not None:
            shaft_ratio = float(meta["shaft_ratio"])
        return cls(
            teeth=int(meta["teeth"]),
            missing=int(meta.get("missing") or 0),
            keep_orders=tuple(orders) if orders else None,
            shaft_ratio=shaft_ratio,
            tooth_spacing=None if spacing is None else tuple(float(v) for v in spacing),
        )


class LiveSpeed:
    """One pulse or edge channel's speed, computed as the data arrives (module doc).

    ``wheel`` describes the pulse wheel (:class:`LiveWheel`); ``rate_hz`` is the output grid's
    rate [Hz]; the ring of edges holds ``ring_s`` seconds of the shaft at ``max_rpm``; the tooth
    spacing is learned over ``learn_revolutions`` revolutions, then frozen.
    """

    def __init__(
        self,
        name: str,
        wheel: LiveWheel,
        rate_hz: float,
        *,
        ring_s: float = 180.0,
        learn_revolutions: int = LEARN_REVOLUTIONS,
        max_rpm: float = MAX_RPM,
    ):
        self.name, self.wheel, self.rate_hz = name, wheel, float(rate_hz)
        self.teeth = int(wheel.teeth)
        self.keep_orders = tuple(wheel.keep_orders) if wheel.keep_orders else None
        self.shaft_ratio = wheel.shaft_ratio
        self.ratio_from = None if wheel.shaft_ratio is None else "given"
        # (first_s, last_s) -> (time_s, engine rpm) or None: the engine's speed the shaft ratio
        # is measured against when it is not given (set by the session, as ingest measures it)
        self.engine_speed = None
        self.warnings: list[str] = []  # the session's, once each (the learning's)
        self.missing = int(wheel.missing or 0)
        # the wheel's measured spacing (from its reference tooth), placed on the learning edges
        spacing = wheel.tooth_spacing
        self.given = None if spacing is None else np.asarray(spacing, dtype=float)
        self.learn_revolutions = int(learn_revolutions)
        # ring_s of edges at max_rpm of this shaft (a slower shaft holds more seconds)
        self.ring = EdgeRing(int(ring_s * max_rpm / 60.0 * self.teeth))
        self.spacing: np.ndarray | None = None
        # a missing-tooth wheel's spacing from the first tooth after its gap: placed by the gap
        self.positions: np.ndarray | None = None
        self.spacing_learned_s: tuple[float, float] | None = None
        self.spacing_report: dict | None = None  # what was learned, and whether it is applied
        self._learn: list[np.ndarray] = []
        self._detector = None
        self._head: list[np.ndarray] = []
        self._head_start = 0.0
        self._next_index: int | None = None  # next output sample: index of the rate's grid
        self.dropouts = 0
        self.extra_pulses = 0

    # ---- input
    def feed_pulses(self, start_s: float, rate_hz: float, data: np.ndarray) -> None:
        from torsion.ingest.edges import INIT_SAMPLES, EdgeDetector

        if self._detector is None:
            if not self._head:
                self._head_start, self._head_rate = start_s, rate_hz
            self._head.append(np.asarray(data))
            if sum(len(h) for h in self._head) < INIT_SAMPLES:
                return
            self._detector = EdgeDetector(rate_hz, self._head_start)
            data, self._head = np.concatenate(self._head), []
        self._detector.feed(data)
        # the new edges leave the detector at once: its own list stays empty (bounded memory)
        self.feed_edges(self._detector.take_edges())

    def flush_head(self) -> None:
        """At the end of the stream: detect what a stream shorter than the detector's start
        holds, and hand out the last edges, which waited for the samples after them."""
        if self._detector is None and self._head:
            from torsion.ingest.edges import EdgeDetector

            self._detector = EdgeDetector(self._head_rate, self._head_start)
            data, self._head = np.concatenate(self._head), []
            self._detector.feed(data)
        if self._detector is not None:
            self.feed_edges(self._detector.edge_times_s())
            self._detector._pieces = []

    def feed_edges(self, times: np.ndarray) -> None:
        times = np.asarray(times, dtype=np.float64)
        if not len(times):
            return
        last = self.ring.last()
        times = times[times > last]
        self.ring.add(times)
        if self.spacing_report is None:
            self._learn.append(times)
            count = sum(len(t) for t in self._learn)
            if count > self.learn_revolutions * (self.teeth - self.missing):
                self._freeze(np.concatenate(self._learn))

    def _freeze(self, edges: np.ndarray) -> None:
        from torsion.ingest.speed import edges_to_speed

        edges = edges[: self.learn_revolutions * (self.teeth - self.missing) + 1]
        options = {"keep_orders": self.keep_orders} if self.keep_orders else {}
        self._measure_ratio(edges)
        if self.shaft_ratio is not None:
            options["shaft_ratio"] = self.shaft_ratio
        if self.missing:
            options["missing"] = self.missing
        given = {"tooth_spacing": self.given} if self.given is not None else {}
        result = edges_to_speed(edges, self.teeth, out_rate_hz=self.rate_hz, **options, **given)
        self._learn = []
        self.spacing_learned_s = (float(edges[0]), float(edges[-1]))
        if result.tooth_spacing is None:
            return
        notes = [w for w in result.warnings if "tooth_spacing" in w]
        if self.given is not None and not any("cannot be placed" in w for w in notes):
            # the measured spacing, placed on these edges: applied as it is
            self.spacing_report = {
                "learned_from_s": list(self.spacing_learned_s),
                "given": True,
                "applied": True,
                "spacing": [float(v) for v in result.tooth_spacing],
                "warnings": notes,
            }
            self._apply(result)
            return
        # repeatability: the two halves' estimates (same tooth 0); the mean of the halves errs
        # by about half their difference. A spacing not well above that is noise (vibration
        # locked to the angle over so few revolutions): learned, reported, not applied.
        half = (self.learn_revolutions // 2) * (self.teeth - self.missing)  # whole revolutions
        spread = float(np.std(result.tooth_spacing))
        first = edges_to_speed(edges[: half + 1], self.teeth, **options).tooth_spacing
        second = edges_to_speed(edges[half:], self.teeth, **options).tooth_spacing
        noise = (
            float(np.sqrt(np.mean((first - second) ** 2)) / 2)
            if first is not None and second is not None
            else np.inf
        )
        applied = bool(spread > 3.0 * noise)
        # the engine orders are left out of the estimate only where they fall on this shaft
        # (ingest's rule: keep_orders, or the shaft's ratio to the engine); without either,
        # any harmonic of the pattern may be an engine order taken for pitch error
        unknown = not self.keep_orders and self.shaft_ratio is None and self.given is None
        if unknown and applied:
            applied = False
            self.warnings.append(
                f"channel {self.name!r}: its shaft's speed ratio to the engine is not known (no "
                "shaft_ratio or keep_orders in the sensor metadata or the manifest, and no "
                "engine pickup to measure it against), so its learned tooth spacing (rms pitch "
                f"error {spread:.3g}) may be engine orders taken for pitch error: not applied"
            )
        self.spacing_report = {
            "learned_from_s": list(self.spacing_learned_s),
            "revolutions": self.learn_revolutions,
            "pitch_error_rms": spread,
            "repeatability_rms": noise,
            "shaft_ratio": self.shaft_ratio,
            "shaft_ratio_from": self.ratio_from,
            "applied": applied,
            "spacing": [float(v) for v in result.tooth_spacing],
        }
        if self.given is not None:
            self.spacing_report["given"] = False  # it did not fit the wheel: the warning says
            self.spacing_report["warnings"] = notes
        if self.spacing_report["applied"]:
            self._apply(result)

    def _measure_ratio(self, edges: np.ndarray) -> None:
        """Without a given ratio (and kept orders, which override it): this shaft's speed over
        the engine's, measured over the learning edges with ingest's
        :func:`~torsion.ingest.tooth_spacing.shaft_ratio_from_engine` (one revolution holds
        ``teeth - missing`` intervals)."""
        if self.shaft_ratio is not None or self.keep_orders or self.engine_speed is None:
            return
        from torsion.ingest.tooth_spacing import shaft_ratio_from_engine

        engine = self.engine_speed(float(edges[0]), float(edges[-1]))
        if engine is None:
            return
        ratio = shaft_ratio_from_engine(edges, self.teeth - self.missing, *engine)
        if ratio is not None and ratio > 0:
            self.shaft_ratio, self.ratio_from = ratio, "measured"

    def _apply(self, result) -> None:
        """Use the frozen spacing: from the reference tooth on a missing-tooth wheel (its gap
        places it in every window), else from the learning set's first edge (rolled onto each
        window by :func:`spacing_roll`)."""
        spacing = np.asarray(result.tooth_spacing, dtype=float)
        if self.missing and result.reference_tooth is not None:
            self.positions = np.roll(spacing, -int(result.reference_tooth))
        elif not self.missing:
            self.spacing = spacing

    # ---- output
    def speed_over(self, first_s: float, last_s: float, start_s=None, end_s=None):
        """Ingest's pulse-to-speed of the held edges between ``first_s`` and ``last_s``, with
        the frozen spacing (uncompensated before it is learned); output limited to
        ``start_s … end_s``. None when too few edges."""
        from torsion.ingest.errors import IngestError
        from torsion.ingest.speed import edges_to_speed

        edges = self.ring.window(first_s, last_s)
        if len(edges) < 8:
            return None
        options: dict = {"out_rate_hz": self.rate_hz, "start_s": start_s, "end_s": end_s}
        if self.missing:
            # the gap is each window's reference: the spacing from it is placed by it
            options["missing"] = self.missing
            if self.positions is not None:
                options["tooth_spacing"] = self.positions
            else:
                options["compensate"] = False
        else:
            roll = spacing_roll(edges, self.spacing) if self.spacing is not None else -1
            if roll >= 0:
                options["tooth_spacing"], options["spacing_offset"] = self.spacing, roll
            else:
                options["compensate"] = False
        try:
            return edges_to_speed(edges, self.teeth, **options)
        except IngestError:
            return None

    def update(self, final: bool = False) -> SpeedUpdate | None:
        """The speed samples the edges received so far allow beyond the last ones given
        (``final``: the stream has ended, the output reaches half an interval from the last
        edge, as ingest's does)."""
        last = self.ring.last()
        if not np.isfinite(last) or len(self.ring) < 2 * self.teeth:
            return None
        recent = self.ring.window(last - 1.0, last)
        interval = float(np.median(np.diff(recent))) if len(recent) > 2 else 0.0
        end_s = last - (0.5 if final else END_INTERVALS) * interval
        if self._next_index is None:
            first_edge = self.ring.window()[0]
            self._next_index = int(np.ceil(first_edge * self.rate_hz - 1e-9))
        start_s = self._next_index / self.rate_hz
        if end_s < start_s:
            return None
        context = CONTEXT_REVOLUTIONS * self.teeth * max(interval, 1e-6)
        result = self.speed_over(start_s - context, last, start_s, end_s)
        if result is None or not len(result.time_s):
            return None
        keep = result.time_s >= start_s - 1e-12
        t, v = result.time_s[keep], result.speed_rpm[keep]
        if not len(t):
            return None
        self._next_index = round(t[-1] * self.rate_hz) + 1
        drop = int(np.sum(result.dropouts_s >= start_s)) if len(result.dropouts_s) else 0
        extra = int(np.sum(result.extra_pulses_s >= start_s)) if len(result.extra_pulses_s) else 0
        self.dropouts += drop
        self.extra_pulses += extra
        return SpeedUpdate(t, v, drop, extra, list(result.warnings))
