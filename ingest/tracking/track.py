"""Order tracking of a run: colormaps, order cuts, resonances, clutch relative speed.

:func:`track_run` takes a :class:`~ingest.types.Run` (measured or simulated alike) and returns a
:class:`TrackingResult`; :func:`track_speeds` does the same from plain arrays. The pipeline:

1. reference speed = slow trend of the reference channel (flywheel, or CAN engine speed);
   reference angle = its integral (:mod:`.fluctuation`);
2. speed fluctuation of each channel = speed − slow trend (zero-phase 2 Hz Butterworth);
3. tracking points: one per rpm increment (default 5 rpm) in the run's direction (:mod:`.maps`);
4. frequency–rpm map (STFT frames) and order–rpm map (computed order tracking) per channel;
5. order cuts: by ``method="map"`` (RMS band sum on the order map, or the frequency map) or
   ``method="vkf"`` (2nd-generation Vold-Kalman filter, all orders jointly, :mod:`.vkf`);
6. resonance per channel and order (:mod:`.resonance`), overall level against rpm, and the RMS
   of the clutch relative speed fluctuation (flywheel − gearbox input) over the run.

Amplitudes are speed fluctuations in rpm, in the format ``amplitude``: ``peak`` (default),
``rms`` (peak / sqrt 2) or ``pp`` (2 peak). Maps are displayed with ``correction`` (amplitude
correction by default: a tone reads its amplitude at its line); cuts from maps are band sums of
energy-corrected lines (Parseval), see :mod:`.spectrum`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..types import Run
from .errors import TrackingError
from .fluctuation import (
    DEFAULT_TREND_CUTOFF_HZ,
    clutch_relative_speed,
    reference_angle_rev,
    rms,
    speed_trend,
)
from .maps import (
    DEFAULT_FRAME_SPAN_RPM,
    TrackedMap,
    TrackingPoints,
    auto_frame_revolutions,
    auto_frame_s,
    frequency_map,
    order_map,
    samples_per_rev_for,
    sweep_rate_for_frames,
    to_angle_domain,
    tracking_points,
)
from .resonance import Resonance, find_resonance
from .spectrum import AMPLITUDES, CORRECTIONS, WINDOWS, check_choice, format_amplitude
from .vkf import DEFAULT_FILTER_ORDER, VoldKalmanResult, vold_kalman

METHODS = ("map", "vkf")
CUT_SOURCES = ("order", "frequency")
CLUTCH_CHANNELS = ("flywheel", "gearbox_input")


def order_key(order: float) -> str:
    """The JSON key of an order: ``3`` for 3.0, ``3.5`` for 3.5."""
    return f"{float(order):g}"


@dataclass
class OrderTrack:
    """One order of one channel: the cut against rpm and its resonance.

    ``amplitude_rpm`` is in the format ``amplitude`` (peak, rms or pp) at ``rpm`` (ascending, the
    rpm increments; ``time_s`` the instants they were reached). With ``method="vkf"`` also the
    phase against ``order × reference angle`` at those points (``phase_deg``), and on the full
    time base the envelope (``envelope_rpm``, same format) and the order waveform
    (``waveform_rpm``, instantaneous rpm).
    """

    channel: str
    order: float
    method: str
    amplitude: str
    rpm: np.ndarray
    time_s: np.ndarray
    amplitude_rpm: np.ndarray
    resonance: Resonance
    source: str  # "order_map", "frequency_map" or "vkf"
    band: str = ""
    bandwidth_hz: float = math.nan
    phase_deg: np.ndarray | None = None
    envelope_rpm: np.ndarray | None = None
    waveform_rpm: np.ndarray | None = None

    def to_json_dict(self) -> dict:
        d: dict[str, Any] = {
            **self.resonance.to_json_dict(),
            "amplitude": self.amplitude,
            "method": self.method,
            "cut": {"rpm": self.rpm.tolist(), "amplitude_rpm": self.amplitude_rpm.tolist()},
        }
        if self.phase_deg is not None:
            d["cut"]["phase_deg"] = self.phase_deg.tolist()
        if self.method == "vkf":
            d["bandwidth_hz"] = self.bandwidth_hz
        else:
            d["band"] = self.band
        return d


@dataclass
class ChannelTracking:
    """Tracking of one channel: maps, overall level, order tracks."""

    name: str
    fluctuation_rms_rpm: float
    frequency_map: TrackedMap | None
    order_map: TrackedMap | None
    overall_rpm: np.ndarray
    overall_rms_rpm: np.ndarray
    orders: dict[float, OrderTrack] = field(default_factory=dict)


@dataclass
class TrackingResult:
    """Everything :func:`track_run` found; ``to_json_dict`` gives the ``torsion track`` layout."""

    reference: str
    run_name: str
    source: str
    rate_hz: float
    direction: str
    time_s: np.ndarray
    reference_rpm: np.ndarray  # slow trend of the reference, full time base
    channels: dict[str, ChannelTracking]
    clutch_relative_rms_rpm: float | None
    clutch_relative_speed_rpm: np.ndarray | None  # fluctuation, full time base
    settings: dict[str, Any]
    warnings: list[str] = field(default_factory=list)

    def order(self, channel: str, order: float) -> OrderTrack:
        try:
            return self.channels[channel].orders[float(order)]
        except KeyError:
            raise TrackingError(
                f"no order {order_key(order)} of channel {channel!r} in this result "
                f"(channels: {', '.join(self.channels)})"
            ) from None

    def to_json_dict(self) -> dict:
        """``{"reference", "channels": {name: {"orders": {"3": {…}}}}, "clutch_relative_rms_rpm"}``.

        Non-finite numbers become ``null``. Also carries ``settings`` and ``warnings``.
        """
        d = {
            "reference": self.reference,
            "channels": {
                name: {
                    "orders": {
                        order_key(o): track.to_json_dict() for o, track in ch.orders.items()
                    },
                    "fluctuation_rms_rpm": ch.fluctuation_rms_rpm,
                }
                for name, ch in self.channels.items()
            },
            "clutch_relative_rms_rpm": self.clutch_relative_rms_rpm,
            "run": self.run_name,
            "settings": self.settings,
            "warnings": list(self.warnings),
        }
        return _json_clean(d)

    def table(self) -> str:
        """A text table: channel, order, critical rpm, frequency, peak amplitude, −3 dB width."""
        amp = self.settings.get("amplitude", "peak")
        header = (
            f"{'channel':<16} {'order':>5} {'critical [rpm]':>14} {'frequency [Hz]':>14} "
            f"{amp + ' [rpm]':>12} {'-3 dB width [rpm]':>17}  method"
        )
        lines = [header, "-" * len(header)]
        for name, ch in self.channels.items():
            for o, track in ch.orders.items():
                r = track.resonance
                lines.append(
                    f"{name:<16} {order_key(o):>5} {_fmt(r.critical_rpm, 1):>14} "
                    f"{_fmt(r.frequency_hz, 2):>14} {_fmt(r.peak_amplitude_rpm, 2):>12} "
                    f"{_fmt(r.width_3db_rpm, 0):>17}  {track.method}"
                )
        if self.clutch_relative_rms_rpm is not None:
            lines.append(
                f"clutch relative speed (flywheel - gearbox_input): "
                f"RMS {self.clutch_relative_rms_rpm:.2f} rpm over the run"
            )
        return "\n".join(lines)


def _fmt(value: float, digits: int) -> str:
    return "-" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def _json_clean(value: Any) -> Any:
    if isinstance(value, dict):
        return {str(k): _json_clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_json_clean(v) for v in value]
    if isinstance(value, np.ndarray):
        return _json_clean(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def _parse_orders(orders: Any) -> tuple[float, ...]:
    if isinstance(orders, int | float):
        orders = (orders,)
    out = tuple(float(o) for o in orders)
    if not out:
        raise TrackingError("give at least one order to track")
    for o in out:
        if not math.isfinite(o) or o <= 0:
            raise TrackingError(f"orders must be positive numbers, found {o:g}")
    if len(set(out)) != len(out):
        raise TrackingError(f"orders must be distinct, found {[order_key(o) for o in out]}")
    return out


def _vkf_auto_bandwidth(
    fluctuation: np.ndarray,
    rate_hz: float,
    angle_rev: np.ndarray,
    reference_rpm: np.ndarray,
    orders: tuple[float, ...],
    sweep_rpm_per_s: float,
    filter_order: int,
) -> tuple[VoldKalmanResult, np.ndarray]:
    """Vold-Kalman with a bandwidth set from the run: ``4 / τ`` for the resonance passage.

    ``τ`` is half the time the envelope spends above −3 dB of its peak (first pass with
    ``4 sqrt(order sweep rate in Hz/s)``, at least 2 Hz); the band is widened and the filter
    run again (at most twice) until it covers it. Caps: half the order frequency, and three
    times the spacing to the nearest other order, both along the run. Returns the result and
    the band used (Hz, shape ``(K, N)``).
    """
    rev_hz = np.maximum(reference_rpm / 60.0, 1e-6)
    k = len(orders)
    cap = np.empty((k, len(rev_hz)))
    for i, o in enumerate(orders):
        spacing = min((abs(o - p) for p in orders if p != o), default=math.inf)
        cap[i] = np.minimum(0.5 * o, 3.0 * spacing) * rev_hz
    alpha = np.array(orders) * abs(sweep_rpm_per_s) / 60.0  # order frequency rate, Hz/s
    start = np.maximum(4.0 * np.sqrt(alpha), 2.0)
    band = np.minimum(start[:, None], cap)
    result = vold_kalman(
        fluctuation, rate_hz, angle_rev, orders, bandwidth_hz=band, filter_order=filter_order
    )
    for _ in range(2):
        wider = False
        new_band = band.copy()
        for i in range(k):
            amp = result.amplitude_rpm[i]
            target = _band_for_envelope(amp, rate_hz)
            if target is None:
                continue
            here = float(np.median(band[i]))
            if target > 1.1 * here:
                proposed = np.minimum(np.maximum(band[i], target), cap[i])
                if np.any(proposed > 1.05 * band[i]):
                    new_band[i] = proposed
                    wider = True
        if not wider:
            break
        band = new_band
        result = vold_kalman(
            fluctuation, rate_hz, angle_rev, orders, bandwidth_hz=band, filter_order=filter_order
        )
    return result, band


def _band_for_envelope(amp: np.ndarray, rate_hz: float) -> float | None:
    """``4 / τ`` (Hz) for the main peak of an envelope, ``τ`` = half its −3 dB duration."""
    n = len(amp)
    edge = max(1, n // 50)  # the ends of a Vold-Kalman envelope are less certain
    core = amp[edge : n - edge]
    if len(core) < 3:
        return None
    i = int(np.argmax(core))
    if core[i] < 2.0 * np.median(core):
        return None  # no resonance standing out of the envelope: keep the band
    level = core[i] / math.sqrt(2.0)
    left = np.flatnonzero(core[i::-1] < level)
    right = np.flatnonzero(core[i:] < level)
    sides = [int(s[0]) for s in (left, right) if len(s)]
    if not sides:
        return None
    duration_s = (sum(sides) if len(sides) == 2 else 2 * sides[0]) / rate_hz
    return 8.0 / max(duration_s, 1e-9)


def _check_order_limits(run: Run, names, reference: str, orders, ref_rpm) -> None:
    """Refuse orders a pulse sensor cannot resolve: above teeth/2 of its own shaft's speed.

    An engine order k is order k·(reference speed / channel speed) of the channel's shaft (the
    3rd engine order is the 9th of the gearbox output in a ratio-3 gear).
    """
    teeth = run.metadata.get("teeth") or {}
    if not teeth:
        return
    from torsion.ingest.speed import check_order_limit

    for name in names:
        if name not in teeth:
            continue
        speed = np.abs(run.speeds_rpm[name])
        ratio = (
            float(np.median(ref_rpm[speed > 1.0] / speed[speed > 1.0]))
            if np.any(speed > 1.0)
            else 1.0
        )
        for order in orders:
            try:
                check_order_limit(float(order) * ratio, int(teeth[name]))
            except ValueError as exc:
                raise TrackingError(
                    f"run {run.name!r}, channel {name!r}: engine order {order:g} is order "
                    f"{order * ratio:.3g} of this shaft ({ratio:.3g} x slower than {reference}); "
                    f"{exc}"
                ) from None


def track_run(
    run: Run,
    orders: Any = (3.0,),
    method: str = "map",
    rpm_step: float = 5.0,
    amplitude: str = "peak",
    channels: Any = None,
    reference: str | None = None,
    *,
    window: str = "hann",
    correction: str = "amplitude",
    db: bool = False,
    db_reference_rpm: float = 1.0,
    frame_s: float | None = None,
    resolution_hz: float | None = None,
    frame_revolutions: float | None = None,
    frame_span_rpm: float = DEFAULT_FRAME_SPAN_RPM,
    cut_from: str = "order",
    band_orders: float | None = None,
    band_hz: float | None = None,
    bandwidth_hz: float | None = None,
    bandwidth_fraction: float | None = None,
    filter_order: int = DEFAULT_FILTER_ORDER,
    direction: str = "auto",
    trend_cutoff_hz: float = DEFAULT_TREND_CUTOFF_HZ,
    max_map_order: float | None = None,
    maps: bool = True,
    keep_waveforms: bool = True,
) -> TrackingResult:
    """Track ``run`` against its reference speed; see the module doc for the pipeline.

    Parameters
    ----------
    run : Run
        Speeds in rpm on one uniform time base (measured or simulated).
    orders : float or sequence of float
        Orders of the reference shaft to cut (3 = the firing order of a six-cylinder
        four-stroke engine).
    method : {"map", "vkf"}
        Order cuts from the maps (RMS band sum) or by the Vold-Kalman filter (all orders
        jointly; also phase and waveform).
    rpm_step : float
        rpm increment of the tracked spectra and of the cuts (default 5 rpm, as the study).
    amplitude : {"peak", "rms", "pp"}
        Amplitude format of cuts, resonances and the displayed maps (peak = sqrt 2 RMS).
    channels : sequence of str, optional
        Channels to track (default: all speed channels of the run, the reference included).
    reference : str, optional
        Reference channel (default ``run.reference``).
    window, correction : str
        Window (``hann`` default, ``flattop``, ``uniform``) and the correction the maps are
        displayed with (``amplitude`` default, or ``energy``). Cuts always sum energy-corrected
        lines.
    db, db_reference_rpm : bool, float
        Display maps in dB re ``db_reference_rpm`` (cuts stay linear).
    frame_s, resolution_hz : float, optional
        Frequency-map frame (seconds) or its resolution Δf = 1 / frame. Default: the frame over
        which the reference moves by ``frame_span_rpm`` at the run's sweep rate.
    frame_revolutions : float, optional
        Order-map block (revolutions; Δorder = 1 / revolutions). Default from
        ``frame_span_rpm`` at the lowest rpm, 2–32 revolutions.
    cut_from : {"order", "frequency"}
        Map the ``map`` cuts come from (order map by default: constant order resolution and no
        smear of the order across the frame).
    band_orders, band_hz : float, optional
        Full width of the cut band, as an order width or in Hz; default two lines either side
        plus the order's smear over the frame.
    bandwidth_hz, bandwidth_fraction : float, optional
        Vold-Kalman full −3 dB band in Hz, or as a fraction of the order frequency. Default:
        set from the run (``4 / τ`` of the resonance passage, see ``_vkf_auto_bandwidth``).
    filter_order : int
        Vold-Kalman structural order ``s`` (1–3; 2 by default).
    direction : {"auto", "up", "down"}
        Run-up or run-down (auto: from the first and last reference speed).
    trend_cutoff_hz : float
        Cutoff of the slow trend removed from every speed (2 Hz).
    max_map_order : float, optional
        Top of the order map (default ``max(12, 1.5 × highest order)``).
    maps : bool
        Compute the colormaps (needed for ``method="map"``).
    keep_waveforms : bool
        Keep the Vold-Kalman envelopes and waveforms on the full time base.
    """
    check_choice(method, METHODS, "tracking method")
    check_choice(amplitude, AMPLITUDES, "amplitude format")
    check_choice(window, WINDOWS, "window")
    check_choice(correction, CORRECTIONS, "window correction")
    check_choice(cut_from, CUT_SOURCES, "cut source")
    orders = _parse_orders(orders)
    if method == "map" and not maps:
        raise TrackingError("method 'map' cuts orders from the maps: maps=False is not possible")
    if frame_s is not None and resolution_hz is not None:
        raise TrackingError("give the frequency-map frame as frame_s or resolution_hz, not both")
    if resolution_hz is not None:
        if resolution_hz <= 0:
            raise TrackingError(f"resolution must be positive, found {resolution_hz:g} Hz")
        frame_s = 1.0 / resolution_hz
    if bandwidth_hz is not None and bandwidth_fraction is not None:
        raise TrackingError("give the Vold-Kalman band as bandwidth_hz or bandwidth_fraction")

    reference = reference or run.reference
    if reference not in run.speeds_rpm:
        raise TrackingError(
            f"reference channel {reference!r} is not in run {run.name!r}; "
            f"speed channels found: {', '.join(run.speeds_rpm) or 'none'}"
        )
    if channels is None:
        names = list(run.speeds_rpm)
    else:
        names = [channels] if isinstance(channels, str) else list(channels)
        missing = [c for c in names if c not in run.speeds_rpm]
        if missing:
            raise TrackingError(
                f"channel(s) {', '.join(missing)} not in run {run.name!r}; "
                f"speed channels found: {', '.join(run.speeds_rpm)}"
            )
    fs = float(run.rate_hz)
    n = len(run.speeds_rpm[reference])
    for name, values in run.speeds_rpm.items():
        if len(values) != n:
            raise TrackingError(
                f"channel {name!r} has {len(values)} samples, the reference {reference!r} {n}"
            )
        if not np.all(np.isfinite(values)):
            bad = int(np.flatnonzero(~np.isfinite(values))[0])
            raise TrackingError(
                f"channel {name!r} of run {run.name!r} has a non-finite value at sample {bad} "
                f"(t = {run.start_s + bad / fs:.6f} s); fill or cut the gap before tracking"
            )
    warnings: list[str] = []

    ref_rpm = speed_trend(run.speeds_rpm[reference], fs, trend_cutoff_hz)
    if np.min(ref_rpm) <= 0:
        raise TrackingError(
            f"reference {reference!r} falls to {np.min(ref_rpm):.1f} rpm: order tracking needs "
            f"a turning reference shaft; cut the run where it turns"
        )
    rpm_min, rpm_max = float(np.min(ref_rpm)), float(np.max(ref_rpm))
    _check_order_limits(run, names, reference, orders, ref_rpm)
    top = max(orders) * rpm_max / 60.0
    if top >= 0.45 * fs:
        raise TrackingError(
            f"order {order_key(max(orders))} reaches {top:.1f} Hz at {rpm_max:.0f} rpm, above "
            f"45 % of the sample rate {fs:g} Hz: choose lower orders or a faster-sampled run"
        )
    lowest_hz = min(orders) * rpm_min / 60.0
    if trend_cutoff_hz > 0.5 * lowest_hz:
        warnings.append(
            f"trend cutoff {trend_cutoff_hz:g} Hz is not well below the lowest order frequency "
            f"({lowest_hz:.1f} Hz for order {order_key(min(orders))} at {rpm_min:.0f} rpm): "
            f"the order is partly removed with the trend"
        )
    angle_rev = reference_angle_rev(ref_rpm, fs)
    points = tracking_points(ref_rpm, fs, rpm_step, direction)
    sweep = sweep_rate_for_frames(points)
    if len(points.rpm) < 3:
        warnings.append(
            f"the reference covers only {rpm_min:.0f}–{rpm_max:.0f} rpm: "
            f"{len(points.rpm)} tracking points at {rpm_step:g} rpm"
        )

    settings: dict[str, Any] = {
        "reference": reference,
        "rpm_step": rpm_step,
        "direction": points.direction,
        "sweep_rate_rpm_per_s": sweep * (1 if points.direction == "up" else -1),
        "rpm_range": [rpm_min, rpm_max],
        "orders": [float(o) for o in orders],
        "method": method,
        "amplitude": amplitude,
        "window": window,
        "correction": correction,
        "db": db,
        "trend": f"zero-phase 4th-order Butterworth low-pass, {trend_cutoff_hz:g} Hz",
        "trend_cutoff_hz": trend_cutoff_hz,
    }

    if maps:
        if frame_s is None:
            frame_s = auto_frame_s(points, lowest_hz, frame_span_rpm)
        if frame_revolutions is None:
            frame_revolutions = auto_frame_revolutions(points, frame_span_rpm)
        top_order = max_map_order or max(12.0, 1.5 * max(orders))
        spr = samples_per_rev_for(top_order, rpm_min, rpm_max)
        settings.update(
            frame_s=float(round(frame_s * fs) / fs),
            resolution_hz=float(fs / round(frame_s * fs)),
            frame_revolutions=float(frame_revolutions),
            order_resolution=1.0 / float(frame_revolutions),
            samples_per_rev=spr,
            cut_from=cut_from,
        )

    vkf_settings: dict[str, Any] = {}
    results: dict[str, ChannelTracking] = {}
    for name in names:
        speed = np.asarray(run.speeds_rpm[name], dtype=float)
        x = speed - speed_trend(speed, fs, trend_cutoff_hz)
        fmap = omap = None
        overall_rpm = overall = np.zeros(0)
        if maps:
            fmap = frequency_map(x, fs, points, frame_s, window, name)  # type: ignore[arg-type]
            angle_domain = to_angle_domain(x, fs, angle_rev, spr, rpm_min)
            omap = order_map(
                angle_domain,
                angle_rev,
                fs,
                points,
                frame_revolutions,
                window,
                name,  # type: ignore[arg-type]
            )
            overall_rpm, overall = fmap.rpm, fmap.overall_rms()
        ch = ChannelTracking(name, rms(x), fmap, omap, overall_rpm, overall)
        if method == "map":
            source = omap if cut_from == "order" else fmap
            assert source is not None
            for o in orders:
                cut = source.cut(o, band_orders, band_hz, amplitude)
                ch.orders[o] = OrderTrack(
                    channel=name,
                    order=o,
                    method="map",
                    amplitude=amplitude,
                    rpm=source.rpm,
                    time_s=source.time_s,
                    amplitude_rpm=cut,
                    resonance=find_resonance(
                        source.rpm,
                        cut,
                        o,
                        amplitude,
                        time_s=source.time_s,
                        settle_s=_map_settle_s(source),
                    ),
                    source=f"{cut_from}_map",
                    band=_band_text(band_orders, band_hz, source),
                )
        else:
            if bandwidth_hz is None and bandwidth_fraction is None:
                vk, band = _vkf_auto_bandwidth(
                    x, fs, angle_rev, ref_rpm, orders, sweep, filter_order
                )
                band_rows = band
                band_at_peak = [
                    float(band[i, int(np.argmax(vk.amplitude_rpm[i]))]) for i in range(len(orders))
                ]
            else:
                vk = vold_kalman(
                    x, fs, angle_rev, orders, bandwidth_hz, bandwidth_fraction, filter_order
                )
                band_rows = np.array(
                    [
                        np.full(n, float(bandwidth_hz))
                        if bandwidth_hz is not None
                        else bandwidth_fraction * o * ref_rpm / 60.0
                        for o in orders
                    ]
                )
                band_at_peak = [
                    float(bandwidth_hz)
                    if bandwidth_hz is not None
                    else bandwidth_fraction * o * ref_rpm[int(np.argmax(vk.amplitude_rpm[i]))] / 60
                    for i, o in enumerate(orders)
                ]
            vkf_settings[name] = {
                order_key(o): b for o, b in zip(orders, band_at_peak, strict=True)
            }
            at = points.time_s * fs
            sample = np.arange(n, dtype=float)
            step = max(1, vk.decimation)
            for i, o in enumerate(orders):
                env = vk.envelope[i]
                env_pts = np.interp(at, sample, env.real) + 1j * np.interp(at, sample, env.imag)
                peak_env = np.abs(env)
                cut = format_amplitude(np.abs(env_pts) / math.sqrt(2), amplitude)
                env_fmt = format_amplitude(peak_env / math.sqrt(2), amplitude)
                # Resonance from the envelope itself (every retained sample), not the rpm grid.
                # Samples within the filter's settling time of either end are never a peak.
                res = find_resonance(
                    ref_rpm[::step],
                    env_fmt[::step],
                    o,
                    amplitude,
                    time_s=np.arange(0, n, step) / fs,
                    settle_s=_vkf_settle_s(band_rows[i]),
                )
                ch.orders[o] = OrderTrack(
                    channel=name,
                    order=o,
                    method="vkf",
                    amplitude=amplitude,
                    rpm=points.rpm,
                    time_s=points.time_s,
                    amplitude_rpm=cut,
                    resonance=res,
                    source="vkf",
                    bandwidth_hz=band_at_peak[i],
                    phase_deg=np.rad2deg(np.angle(env_pts)),
                    envelope_rpm=env_fmt if keep_waveforms else None,
                    waveform_rpm=vk.waveform_rpm[i] if keep_waveforms else None,
                )
        results[name] = ch

    if method == "vkf":
        settings["vkf"] = {
            "filter_order": filter_order,
            "bandwidth": (
                f"{bandwidth_hz:g} Hz"
                if bandwidth_hz is not None
                else f"{bandwidth_fraction:g} × order frequency"
                if bandwidth_fraction is not None
                else "auto: 4 / (half the -3 dB passage time), capped"
            ),
            "bandwidth_hz_at_peak": vkf_settings,
        }
    if maps and names:
        fm = next(iter(results.values())).frequency_map
        om = next(iter(results.values())).order_map
        assert fm is not None and om is not None
        settings["frame_span_rpm"] = _median(np.abs(fm.frame_span_rpm))
        settings["overlap"] = _median(fm.overlap)
        settings["order_map_span_rpm"] = _median(np.abs(om.frame_span_rpm))
        settings["order_map_overlap"] = _median(om.overlap)
        settings["anti_alias_hz"] = om.anti_alias_hz

    relative_rms = None
    relative = None
    if all(c in run.speeds_rpm for c in CLUTCH_CHANNELS):
        rel = clutch_relative_speed(run.speeds_rpm["flywheel"], run.speeds_rpm["gearbox_input"])
        relative = rel - speed_trend(rel, fs, trend_cutoff_hz)
        relative_rms = rms(relative)
    else:
        warnings.append(
            "no clutch relative speed: the run needs both flywheel and gearbox_input channels"
        )
    time_s = run.start_s + np.arange(n) / fs
    return TrackingResult(
        reference=reference,
        run_name=run.name,
        source=run.source,
        rate_hz=fs,
        direction=points.direction,
        time_s=time_s,
        reference_rpm=ref_rpm,
        channels=results,
        clutch_relative_rms_rpm=relative_rms,
        clutch_relative_speed_rpm=relative,
        settings=settings,
        warnings=list(run.warnings) + warnings,
    )


def _vkf_settle_s(band_hz: np.ndarray) -> float:
    """Settling time of a Vold-Kalman envelope: ``1 / B`` for the narrowest band ``B`` used.

    The envelope is low-passed at ``B / 2`` (see :mod:`.vkf`); its start-up and end transients
    decay within about one period of that cutoff's double, ``1 / B``.
    """
    b = float(np.min(band_hz)) if np.size(band_hz) else math.nan
    return 1.0 / b if b > 0 and math.isfinite(b) else 0.0


def _map_settle_s(source: TrackedMap) -> float:
    """Half the frame at the run's ends: earlier or later frames reach beyond the record."""
    frames = np.asarray(source.frame_s, dtype=float)
    if frames.size == 0:
        return 0.0
    return 0.5 * float(max(frames[0], frames[-1]))


def _median(values: np.ndarray) -> float:
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    return float(np.median(values)) if len(values) else math.nan


def _band_text(band_orders: float | None, band_hz: float | None, source: TrackedMap) -> str:
    if band_orders is not None:
        return f"{band_orders:g} orders full width"
    if band_hz is not None:
        return f"{band_hz:g} Hz full width"
    res = f"{source.resolution:.3g} {'orders' if source.kind == 'order' else 'Hz'}"
    smear = " plus the order's smear over the frame" if source.kind == "frequency" else ""
    return f"±2 lines ({res} per line){smear}"


def track_speeds(
    time_s: np.ndarray,
    speeds_rpm: dict[str, np.ndarray],
    reference: str = "flywheel",
    name: str = "speeds",
    **kwargs: Any,
) -> TrackingResult:
    """:func:`track_run` on plain arrays: ``time_s`` uniform (s), ``speeds_rpm`` name → rpm."""
    time_s = np.asarray(time_s, dtype=float)
    if time_s.ndim != 1 or len(time_s) < 16:
        raise TrackingError("time_s must be a 1-D array of at least 16 samples")
    step = np.diff(time_s)
    rate = (len(time_s) - 1) / (time_s[-1] - time_s[0]) if time_s[-1] > time_s[0] else 0.0
    if rate <= 0 or np.any(step <= 0):
        raise TrackingError("time_s must increase strictly")
    if np.max(np.abs(time_s - (time_s[0] + np.arange(len(time_s)) / rate))) > 0.5 / rate:
        raise TrackingError("time_s must be uniformly sampled (resample before tracking)")
    run = Run(
        name=name,
        start_s=float(time_s[0]),
        rate_hz=float(rate),
        speeds_rpm={k: np.asarray(v, dtype=float) for k, v in speeds_rpm.items()},
        reference=reference,
        source="arrays",
    )
    return track_run(run, reference=reference, **kwargs)


__all__ = [
    "ChannelTracking",
    "OrderTrack",
    "TrackingPoints",
    "TrackingResult",
    "order_key",
    "track_run",
    "track_speeds",
]
