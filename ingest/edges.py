"""Pulse-sensor signals → edge times: Schmitt triggers with fixed or envelope-following thresholds.

A Schmitt trigger with hysteresis fires when the signal rises through the upper threshold after
having fallen below the lower one; the edge time is the sub-sample (linear) interpolation of the
last upward crossing of the centre level, which for a pickup signal symmetric about that level
does not depend on its amplitude; :class:`EdgeDetector` then refines it by a least-squares cubic
through the flank's samples (:mod:`ingest.edge_refine`; ``refine=False`` keeps the linear time).
The loops are small compiled kernels fed chunk by chunk
(:class:`EdgeDetector`), so a channel larger than memory streams through. numba is imported and
the kernels loaded on the first pulse signal, not with the module: an ingest of counter-card
edges or speed channels never loads it (0.5 s and 60 MB of a fresh process, issue 29).
"""

from __future__ import annotations

import numpy as np

from .edge_refine import FLANK_SAMPLES, EdgeRefiner, flank_fraction
from .errors import IngestError
from .lazy_jit import compiled as _kernel
from .speed_kernels import percentiles

DEFAULT_HYSTERESIS = 0.2  # half-width of the hysteresis band, as a fraction of the half-range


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
    decay = 1.0 - 1.0 / (DECAY_PERIODS * period)  # recomputed only when the period changes
    for i in range(x.shape[0]):
        value = x[i]
        a = abs(value - centre)
        decayed = env * decay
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
                        decay = 1.0 - 1.0 / (DECAY_PERIODS * period)
                    last_edge = last_cross
        elif value <= centre - h * amp:
            state = 0
        previous = value
    return count, state, previous, last_cross, env, period, last_edge


def _head_limits(x: np.ndarray) -> tuple[float, float]:
    """The 1st and 99th percentiles of the signal's first ``INIT_SAMPLES`` samples (numpy's
    numbers, by a compiled selection: :func:`ingest.speed_kernels.percentiles`)."""
    low, high = percentiles(np.asarray(x[:INIT_SAMPLES], dtype=np.float64), (1.0, 99.0))
    return low, high


def _adaptive_start(x: np.ndarray, limits: tuple | None = None) -> tuple[float, float, float]:
    """Centre, first envelope and first tooth period (samples) from the signal's first samples
    (``limits``: their :func:`_head_limits` when known)."""
    head = np.asarray(x[:INIT_SAMPLES], dtype=np.float64)
    low, high = np.percentile(head, [1.0, 99.0]) if limits is None else limits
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
        refine: bool = True,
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
        self._refiner = EdgeRefiner() if refine else None
        self._level = np.nan  # the centre level the edges cross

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
        count, self._state, self._previous, self._last_cross = _kernel(_schmitt_edges)(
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
        self._level = level
        self._keep(chunk, out[:count])

    def _keep(self, chunk: np.ndarray, edges: np.ndarray) -> None:
        """The chunk's edges (refined when complete) kept; the sample count moves on."""
        if self._refiner is not None:
            edges = self._refiner.feed(chunk, self._samples, self._level, edges)
        self._pieces.append(edges.copy())
        self._samples += len(chunk)

    def _feed_adaptive(self, chunk: np.ndarray) -> None:
        adaptive = _kernel(_adaptive_edges)  # imports numba: the start's selection uses it
        if self._samples == 0:
            limits = _head_limits(chunk)
            self._centre, self._env, self._period = _adaptive_start(chunk, limits)
            self._floor = FLOOR_FRACTION * self._env
            if self._refiner is not None and FLANK_SAMPLES == INIT_SAMPLES:
                # the pulse shape from the same samples' percentiles (computed once)
                self._refiner.fraction = flank_fraction(chunk, self._centre, limits)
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
        ) = adaptive(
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
        self._level = self._centre
        self._keep(chunk, out[:count])

    def take_edges(self) -> np.ndarray:
        """The edges [s] complete since the last call, handed out and forgotten (a live
        stream's bounded memory); :meth:`edge_times_s` at the end gives the rest."""
        samples = np.concatenate(self._pieces) if self._pieces else np.empty(0)
        self._pieces = []
        return self.start_s + samples / self.rate_hz

    def edge_times_s(self) -> np.ndarray:
        """Every edge so far [s]; the last few wait for the samples after them until the
        stream ends, so this also finishes the stream's refinement."""
        if self._refiner is not None:
            self._pieces.append(self._refiner.finish(self._level))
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
