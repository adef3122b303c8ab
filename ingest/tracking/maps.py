"""Tracked colormaps (frequency–rpm and order–rpm) and order cuts from them.

Tracked processing (Testlab's semantics): one spectrum per **rpm increment** of the reference
speed. The frame of each spectrum is centred on the first instant the reference trend reaches
the increment in the direction of the run (rising for a run-up, falling for a run-down), so a
run-down gives the same map as the run-up it mirrors. Frames that would run past either end of
the record are left out. The rpm axis of every map is ascending.

* **Frequency map** (``rpmfreqmap``): frames of ``frame_s`` seconds, Δf = 1 / ``frame_s``.
* **Order map** (``rpmordermap``, computed order tracking): the fluctuation is low-passed (zero
  phase, anti-aliasing below the angle-domain Nyquist at the lowest rpm), resampled at
  ``samples_per_rev`` constant angle increments of the reference shaft (cubic spline), and cut
  into blocks of ``frame_revolutions`` revolutions: Δorder = 1 / ``frame_revolutions``.

**Frame length against sweep rate.** During one frame the reference moves by
``sweep_rate × frame_s`` rpm (reported as ``frame_span_rpm``): every line of the map is an
average over that span (weighted by the squared window, whose spread is 0.14 frame for Hanning),
and an order line is smeared over ``order × span / 60`` Hz. A long frame gives fine frequency
resolution but flattens a resonance crossed quickly (peak under-read by about
``(0.14 span)² / (2 hw²)`` for a −3 dB half-width ``hw`` in rpm); a short frame keeps the peak
but widens each line. The overlap of consecutive frames follows from the increment:
``1 − rpm_step / span`` (reported; 0 when frames do not touch). By default the frame is set from
the run's sweep rate so that the span is ``frame_span_rpm`` (40 rpm), within
[``4 / lowest order frequency``, 1 s] for the frequency map and [2, 32] revolutions for the
order map; the automatic frequency-map frame is then moved to the nearest even sample count
``2^a 3^b 5^c`` when one lies within 3 % (a fast FFT: :func:`fast_frame_s`). A frame or
resolution that is set is used as given.

Values are stored as energy-corrected RMS lines (``rms_lines``, in the channel's unit, rpm) and
displayed in any format with :meth:`TrackedMap.values`. **Order cuts** (``ordertrack`` on a map)
are the RMS sum of the energy-corrected lines in a band centred on the order — the band given as
an order width (``band_orders``, full width) or in Hz (``band_hz``, full width) — converted to
the amplitude format (peak = sqrt 2 RMS).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from .errors import TrackingError
from .fluctuation import butter_sos
from .spectrum import correction_factors, format_amplitude, rms_lines, window_array

DEFAULT_FRAME_SPAN_RPM = 40.0
FAST_FRAME_TOLERANCE = 0.03  # the automatic frame may move this much to a fast FFT length


@dataclass
class TrackingPoints:
    """Instants at which the reference trend reaches each rpm increment, in the run's direction.

    ``rpm`` ascending; ``time_s`` relative to the run start; ``sweep_rate_rpm_per_s`` the slope
    of the reference trend there (negative in a run-down).
    """

    rpm: np.ndarray
    time_s: np.ndarray
    sweep_rate_rpm_per_s: np.ndarray
    direction: str


def run_direction(reference_rpm: np.ndarray) -> str:
    """``up`` when the reference ends higher than it starts, else ``down``."""
    return "up" if reference_rpm[-1] >= reference_rpm[0] else "down"


def tracking_points(
    reference_rpm: np.ndarray, rate_hz: float, rpm_step: float, direction: str = "auto"
) -> TrackingPoints:
    """The rpm increments ``k × rpm_step`` reached by ``reference_rpm`` (a smooth trend, rpm).

    ``direction`` is ``up``, ``down`` or ``auto`` (:func:`run_direction`). Each increment is
    taken at the first instant it is reached moving in that direction (linear interpolation
    between samples), so dips and stalls of the speed do not create repeated columns.
    """
    if rpm_step <= 0:
        raise TrackingError(f"rpm step must be positive, found {rpm_step:g} rpm")
    reference_rpm = np.asarray(reference_rpm, dtype=float)
    if direction == "auto":
        direction = run_direction(reference_rpm)
    if direction not in ("up", "down"):
        raise TrackingError(f"unknown direction {direction!r}: expected up, down or auto")
    sign = 1.0 if direction == "up" else -1.0
    # The running extreme in the run's direction reaches every value at its first crossing.
    envelope = np.maximum.accumulate(sign * reference_rpm)
    lo, hi = envelope[0], envelope[-1]
    k = np.arange(np.ceil(lo / rpm_step), np.floor(hi / rpm_step) + 1)
    targets = k * rpm_step
    idx = np.searchsorted(envelope, targets, side="left")
    idx = np.clip(idx, 1, len(envelope) - 1)
    e0, e1 = envelope[idx - 1], envelope[idx]
    with np.errstate(invalid="ignore", divide="ignore"):
        frac = np.where(e1 > e0, (targets - e0) / (e1 - e0), 0.0)
    frac = np.clip(frac, 0.0, 1.0)
    time_s = (idx - 1 + frac) / rate_hz
    slope = np.gradient(reference_rpm) * rate_hz
    sweep = np.interp(time_s * rate_hz, np.arange(len(slope)), slope)
    rpm = sign * targets
    order = np.argsort(rpm)
    return TrackingPoints(rpm[order], time_s[order], sweep[order], direction)


@dataclass
class TrackedMap:
    """A tracked colormap: one spectrum per rpm increment (rows) against frequency or order.

    ``axis`` holds the line positions (``frequency_hz`` or ``order``); ``rms_lines`` the
    energy-corrected RMS value of each line in the channel's unit (rpm), shape
    ``(len(rpm), len(axis))``. ``amplitude_over_energy`` converts energy- to amplitude-corrected
    lines (1.22 for Hanning). ``frame_s`` is the frame duration of each row (constant for a
    frequency map; ``60 frame_revolutions / rpm`` for an order map).
    """

    kind: str  # "frequency" or "order"
    channel: str
    rpm: np.ndarray
    time_s: np.ndarray
    axis: np.ndarray
    rms_lines: np.ndarray
    window: str
    frame_s: np.ndarray
    frame_span_rpm: np.ndarray
    overlap: np.ndarray
    amplitude_over_energy: float
    resolution: float  # Δf in Hz (frequency map) or Δorder (order map)
    frame_revolutions: float | None = None
    samples_per_rev: int | None = None
    anti_alias_hz: float | None = None
    unit: str = "rpm"
    meta: dict = field(default_factory=dict)

    @property
    def frequency_hz(self) -> np.ndarray:
        if self.kind != "frequency":
            raise TrackingError("an order map has orders, not frequencies: use .order")
        return self.axis

    @property
    def order(self) -> np.ndarray:
        if self.kind != "order":
            raise TrackingError("a frequency map has frequencies, not orders: use .frequency_hz")
        return self.axis

    def values(
        self,
        amplitude: str = "peak",
        correction: str = "amplitude",
        db: bool = False,
        db_reference: float = 1.0,
    ) -> np.ndarray:
        """The map in amplitude format ``amplitude`` (peak, rms, pp) with window ``correction``.

        With ``amplitude`` correction a tone centred on a line reads its amplitude there; with
        ``energy`` correction the RMS sum of the lines of a band reads the band's RMS.
        """
        lines = self.rms_lines
        if correction == "amplitude":
            lines = lines * self.amplitude_over_energy
        elif correction != "energy":
            raise TrackingError(
                f"unknown window correction {correction!r}: expected amplitude or energy"
            )
        return format_amplitude(lines, amplitude, db, db_reference)

    def overall_rms(self) -> np.ndarray:
        """Overall level per row: RMS over all lines except DC (energy-corrected, rpm RMS)."""
        return np.sqrt(np.sum(self.rms_lines[:, 1:] ** 2, axis=1))

    def cut(
        self,
        order: float,
        band_orders: float | None = None,
        band_hz: float | None = None,
        amplitude: str = "peak",
    ) -> np.ndarray:
        """Order cut: RMS sum of the lines within a band centred on ``order``, per row.

        The band is a full width in orders (``band_orders``) or in Hz (``band_hz``); by default
        the Hanning main lobe plus the order's smear over the frame (see the module doc).
        Returned in amplitude format ``amplitude`` (peak = sqrt 2 × band RMS).
        """
        if band_orders is not None and band_hz is not None:
            raise TrackingError("give the order band as an order width or in Hz, not both")
        if self.kind == "order":
            centre = np.full(len(self.rpm), float(order))
            to_axis = np.ones(len(self.rpm))  # band in orders
            hz_per_order = self.rpm / 60.0
        else:
            centre = order * self.rpm / 60.0
            to_axis = self.rpm / 60.0  # Hz per order
            hz_per_order = to_axis
        if band_orders is not None:
            half = 0.5 * band_orders * to_axis
        elif band_hz is not None:
            half = 0.5 * band_hz * to_axis / hz_per_order
        else:
            half = default_half_band(self, order)
        # Lines strictly inside the band, plus the nearest line so that a narrow band is never
        # empty.
        axis = self.axis[None, :]
        inside = np.abs(axis - centre[:, None]) <= half[:, None] + 1e-9 * self.resolution
        nearest = np.argmin(np.abs(axis - centre[:, None]), axis=1)
        inside[np.arange(len(self.rpm)), nearest] = True
        band_rms = np.sqrt(np.sum(np.where(inside, self.rms_lines**2, 0.0), axis=1))
        return format_amplitude(band_rms, amplitude)


def default_half_band(tracked: TrackedMap, order: float) -> np.ndarray:
    """Half-width of the default cut band, in the map's axis unit, for each row.

    Two lines either side (the Hanning main lobe) plus, on a frequency map, half the order's
    frequency change over the frame (``order × frame_span / 60 / 2`` Hz).
    """
    main_lobe = 2.0 * tracked.resolution
    if tracked.kind == "order":
        return np.full(len(tracked.rpm), main_lobe)
    return main_lobe + 0.5 * order * np.abs(tracked.frame_span_rpm) / 60.0


def sweep_rate_for_frames(points: TrackingPoints) -> float:
    """A robust sweep rate of the run (rpm/s): the 90th percentile of ``|slope|`` at the points."""
    if len(points.rpm) == 0:
        return 0.0
    return float(np.percentile(np.abs(points.sweep_rate_rpm_per_s), 90))


def auto_frame_s(
    points: TrackingPoints, lowest_frequency_hz: float, span_rpm: float = DEFAULT_FRAME_SPAN_RPM
) -> float:
    """Default frequency-map frame: ``span_rpm / sweep rate``, within [4 periods, 1 s]."""
    shortest = max(4.0 / max(lowest_frequency_hz, 1e-9), 0.05)
    sweep = sweep_rate_for_frames(points)
    frame = span_rpm / sweep if sweep > 0 else 1.0
    return float(min(max(frame, shortest), max(1.0, shortest)))


def fast_frame_s(frame_s: float, rate_hz: float, n_samples: int) -> float:
    """``frame_s`` moved to the nearest even frame of ``2^a 3^b 5^c`` samples (a fast FFT).

    For the automatic frame only (a frame the user sets is kept): the sweep-rate rule gives
    any sample count, and one with a large prime factor makes the map's FFTs an order of
    magnitude slower (1018 = 2 × 509 samples: 14 ms for a 10 s run's 265 frames, 1024: 0.6 ms).
    The nearest such length within ``FAST_FRAME_TOLERANCE`` (3 %) of the rule's is taken (a
    resolution and span at most 3 % finer or coarser, well inside the rule's own spread: the
    span target is a round 40 rpm); when none lies that close, or it would not fit the run, the
    frame keeps its own length.
    """
    n = round(frame_s * rate_hz)
    n += n % 2
    if n < 8 or _is_fast(n):
        return frame_s
    lengths = []
    p2 = 2
    while p2 <= 2 * n:
        p3 = p2
        while p3 <= 2 * n:
            p5 = p3
            while p5 <= 2 * n:
                lengths.append(p5)
                p5 *= 5
            p3 *= 3
        p2 *= 2
    fitting = [m for m in lengths if m <= n_samples and abs(m - n) <= FAST_FRAME_TOLERANCE * n]
    if not fitting:
        return frame_s
    best = min(fitting, key=lambda m: (abs(m - n), -m))
    return best / rate_hz


def _is_fast(n: int) -> bool:
    for f in (2, 3, 5):
        while n % f == 0:
            n //= f
    return n == 1


def auto_frame_revolutions(
    points: TrackingPoints, span_rpm: float = DEFAULT_FRAME_SPAN_RPM
) -> float:
    """Default order-map block: ``span_rpm`` at the lowest rpm, whole revolutions in [2, 32]."""
    sweep = sweep_rate_for_frames(points)
    if sweep <= 0 or len(points.rpm) == 0:
        return 8.0
    rpm_low = float(np.min(points.rpm))
    revs = np.floor(span_rpm * rpm_low / (60.0 * sweep))
    return float(min(max(revs, 2.0), 32.0))


def _frames(x: np.ndarray, centres: np.ndarray, n: int) -> tuple[np.ndarray, np.ndarray]:
    """Frames of ``n`` samples centred on fractional sample positions; also the kept mask."""
    starts = np.round(centres - n / 2.0).astype(np.int64)
    keep = (starts >= 0) & (starts + n <= len(x))
    starts = starts[keep]
    index = starts[:, None] + np.arange(n)[None, :]
    return x[index], keep


def frequency_map(
    fluctuation: np.ndarray,
    rate_hz: float,
    points: TrackingPoints,
    frame_s: float,
    window: str = "hann",
    channel: str = "",
) -> TrackedMap:
    """Tracked frequency–rpm map of ``fluctuation`` (rpm) with frames of ``frame_s`` seconds."""
    n = round(frame_s * rate_hz)
    n += n % 2
    if n < 8:
        raise TrackingError(f"frame of {frame_s:g} s is only {n} samples at {rate_hz:g} Hz")
    if n > len(fluctuation):
        raise TrackingError(
            f"frame of {frame_s:g} s is longer than the run ({len(fluctuation) / rate_hz:g} s)"
        )
    w = window_array(window, n)
    frames, keep = _frames(np.asarray(fluctuation, dtype=float), points.time_s * rate_hz, n)
    lines = rms_lines(np.fft.rfft(frames * w, axis=1), w, "energy")
    factors = correction_factors(w)
    frame = n / rate_hz
    span = points.sweep_rate_rpm_per_s[keep] * frame
    return TrackedMap(
        kind="frequency",
        channel=channel,
        rpm=points.rpm[keep],
        time_s=points.time_s[keep],
        axis=np.fft.rfftfreq(n, 1.0 / rate_hz),
        rms_lines=lines,
        window=window,
        frame_s=np.full(int(keep.sum()), frame),
        frame_span_rpm=span,
        overlap=_overlap(points, span),
        amplitude_over_energy=factors["amplitude"] / factors["energy"],
        resolution=1.0 / frame,
    )


def _overlap(points: TrackingPoints, span: np.ndarray) -> np.ndarray:
    step = np.median(np.diff(points.rpm)) if len(points.rpm) > 1 else 0.0
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.clip(1.0 - step / np.abs(span), 0.0, 1.0)


@dataclass
class AngleDomain:
    """A signal resampled at constant angle increments of the reference shaft."""

    values: np.ndarray
    samples_per_rev: int
    anti_alias_hz: float | None


def samples_per_rev_for(max_order: float, rpm_min: float, rpm_max: float) -> int:
    """Angle-domain sampling for orders up to ``max_order`` over ``rpm_min``–``rpm_max``.

    The anti-aliasing cutoff is fixed in Hz at 80 % of the angle-domain Nyquist at the lowest
    rpm; it must still pass ``max_order`` at the highest rpm, hence
    ``samples_per_rev ≥ 2.5 max_order rpm_max / rpm_min`` (a power of two, at least 32).
    """
    need = 2.5 * max_order * max(rpm_max, 1e-9) / max(rpm_min, 1e-9)
    return int(max(32, 2 ** int(np.ceil(np.log2(max(need, 1.0))))))


def to_angle_domain(
    fluctuation: np.ndarray,
    rate_hz: float,
    angle_rev: np.ndarray,
    samples_per_rev: int,
    rpm_min: float,
) -> AngleDomain:
    """Resample ``fluctuation`` to ``samples_per_rev`` samples per revolution of ``angle_rev``.

    Anti-aliasing: 8th-order Butterworth low-pass, zero phase, at 80 % of the angle-domain
    Nyquist at ``rpm_min`` (skipped when that lies above 90 % of the time-domain Nyquist).
    Interpolation: cubic spline through the time samples at the instants of constant angle.
    """
    from torsion.dsp import interpolate, signal

    x = np.asarray(fluctuation, dtype=float)
    cutoff = 0.8 * (samples_per_rev / 2.0) * rpm_min / 60.0
    anti_alias_hz = None
    if cutoff < 0.9 * rate_hz / 2.0:
        sos = butter_sos(8, cutoff, rate_hz)
        x = signal.sosfiltfilt(sos, x)
        anti_alias_hz = cutoff
    n_rev = angle_rev[-1] - angle_rev[0]
    grid = angle_rev[0] + np.arange(int(np.floor(n_rev * samples_per_rev)) + 1) / samples_per_rev
    sample_at = np.interp(grid, angle_rev, np.arange(len(angle_rev), dtype=float))
    spline = interpolate.CubicSpline(np.arange(len(x), dtype=float), x)
    return AngleDomain(spline(sample_at), samples_per_rev, anti_alias_hz)


def order_map(
    angle_domain: AngleDomain,
    angle_rev: np.ndarray,
    rate_hz: float,
    points: TrackingPoints,
    frame_revolutions: float,
    window: str = "hann",
    channel: str = "",
) -> TrackedMap:
    """Tracked order–rpm map from an :class:`AngleDomain` signal; Δorder = 1 / revolutions."""
    s = angle_domain.samples_per_rev
    n = round(frame_revolutions * s)
    n += n % 2
    if n > len(angle_domain.values):
        raise TrackingError(
            f"an order-map block of {frame_revolutions:g} revolutions is longer than the run"
        )
    w = window_array(window, n)
    centre_rev = np.interp(points.time_s * rate_hz, np.arange(len(angle_rev)), angle_rev)
    centres = (centre_rev - angle_rev[0]) * s
    frames, keep = _frames(angle_domain.values, centres, n)
    lines = rms_lines(np.fft.rfft(frames * w, axis=1), w, "energy")
    factors = correction_factors(w)
    revs = n / s
    rpm = points.rpm[keep]
    frame_s = 60.0 * revs / rpm
    span = points.sweep_rate_rpm_per_s[keep] * frame_s
    return TrackedMap(
        kind="order",
        channel=channel,
        rpm=rpm,
        time_s=points.time_s[keep],
        axis=np.fft.rfftfreq(n, 1.0 / s),
        rms_lines=lines,
        window=window,
        frame_s=frame_s,
        frame_span_rpm=span,
        overlap=_overlap(points, span),
        amplitude_over_energy=factors["amplitude"] / factors["energy"],
        resolution=1.0 / revs,
        frame_revolutions=revs,
        samples_per_rev=s,
        anti_alias_hz=angle_domain.anti_alias_hz,
    )
