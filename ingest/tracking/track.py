"""Order tracking of a run: colormaps, order cuts, resonances, clutch relative speed.

:func:`track_run` takes a :class:`~ingest.types.Run` (measured or simulated alike) and a
:class:`~.settings.TrackingSettings` (or keyword overrides of the defaults) and returns a
:class:`~.result.TrackingResult` that carries those settings and can be saved and loaded;
:func:`track_speeds` does the same from plain arrays. The pipeline, one function each:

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

import itertools
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from torsion.ingest.types import Run

from .errors import TrackingError
from .fluctuation import clutch_relative_speed, reference_angle_rev, rms, speed_trend
from .maps import (
    TrackedMap,
    TrackingPoints,
    auto_frame_revolutions,
    auto_frame_s,
    fast_frame_s,
    frequency_map,
    order_map,
    samples_per_rev_for,
    sweep_rate_for_frames,
    to_angle_domain,
    tracking_points,
)
from .resonance import find_resonance
from .result import ChannelTracking, OrderTrack, TrackingResult, order_key
from .settings import TrackingSettings
from .spectrum import AMPLITUDES, CORRECTIONS, WINDOWS, check_choice, format_amplitude
from .vkf import VoldKalmanResult
from .vkf_plan import VkfPlan, vkf_auto_bandwidth, vkf_clustered, vkf_plan

METHODS = ("map", "vkf")
CUT_SOURCES = ("order", "frequency")
CLUTCH_CHANNELS = ("flywheel", "gearbox_input")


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


def resolve_settings(settings: Any = None, **overrides: Any) -> TrackingSettings:
    """The checked :class:`TrackingSettings` of ``settings`` (default: the defaults) with
    ``overrides``; a bare order or sequence of orders in place of ``settings`` is ``orders``."""
    if settings is None:
        settings = TrackingSettings()
    elif not isinstance(settings, TrackingSettings):
        if "orders" in overrides:
            raise TrackingError("orders given twice (positionally and as orders=)")
        overrides["orders"] = settings
        settings = TrackingSettings()
    if isinstance(overrides.get("channels"), str):
        overrides["channels"] = (overrides["channels"],)
    if overrides:
        settings = settings.with_(**overrides)
    s = settings
    check_choice(s.method, METHODS, "tracking method")
    check_choice(s.amplitude, AMPLITUDES, "amplitude format")
    check_choice(s.window, WINDOWS, "window")
    check_choice(s.correction, CORRECTIONS, "window correction")
    check_choice(s.cut_from, CUT_SOURCES, "cut source")
    _parse_orders(s.orders)
    if s.method == "map" and not s.maps:
        raise TrackingError("method 'map' cuts orders from the maps: maps=False is not possible")
    if s.frame_s is not None and s.resolution_hz is not None:
        raise TrackingError(
            "give the frequency map's frame as a length (--frame, frame_s) or as a resolution "
            "(--resolution, resolution_hz), not both"
        )
    if s.resolution_hz is not None and s.resolution_hz <= 0:
        raise TrackingError(f"resolution must be positive, found {s.resolution_hz:g} Hz")
    if s.bandwidth_hz is not None and s.bandwidth_fraction is not None:
        raise TrackingError("give the Vold-Kalman band as bandwidth_hz or bandwidth_fraction")
    return s


@dataclass
class _Context:
    """What every step of tracking one run shares (derived once from the run and settings)."""

    run: Run
    settings: TrackingSettings
    reference: str
    names: list[str]
    fs: float
    n: int
    ref_rpm: np.ndarray
    angle_rev: np.ndarray
    points: TrackingPoints
    sweep: float
    info: dict[str, Any]
    warnings: list[str] = field(default_factory=list)
    frame_s: float | None = None
    frame_revolutions: float | None = None
    samples_per_rev: int = 0
    vkf_plan: VkfPlan | None = None

    @property
    def orders(self) -> tuple[float, ...]:
        return self.settings.orders

    @property
    def information_rate_hz(self) -> float:
        """The rate of the slowest information tracked: the run's sample rate, or a tracked
        channel's lower source rate (:func:`_check_rate_limits`: not the reference's, whose
        speed axis is a trend)."""
        return min([self.fs, *_source_rates(self.run, self.names).values()])

    @property
    def rpm_min(self) -> float:
        return float(np.min(self.ref_rpm))

    @property
    def rpm_max(self) -> float:
        return float(np.max(self.ref_rpm))


def _channel_names(run: Run, s: TrackingSettings) -> list[str]:
    if s.channels is None:
        return list(run.speeds_rpm)
    names = list(s.channels)
    missing = [c for c in names if c not in run.speeds_rpm]
    if missing:
        raise TrackingError(
            f"channel(s) {', '.join(missing)} not in run {run.name!r}; "
            f"speed channels found: {', '.join(run.speeds_rpm)}"
        )
    return names


def _check_samples(run: Run, reference: str, fs: float) -> int:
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
    return n


def _prepare(run: Run, s: TrackingSettings) -> _Context:
    """Reference trend and angle, tracking points, the checks that need the run."""
    reference = s.reference or run.reference
    if reference not in run.speeds_rpm:
        raise TrackingError(
            f"reference channel {reference!r} is not in run {run.name!r}; "
            f"speed channels found: {', '.join(run.speeds_rpm) or 'none'}"
        )
    names = _channel_names(run, s)
    fs = float(run.rate_hz)
    n = _check_samples(run, reference, fs)
    warnings: list[str] = []
    ref_rpm = speed_trend(run.speeds_rpm[reference], fs, s.trend_cutoff_hz)
    if np.min(ref_rpm) <= 0:
        raise TrackingError(
            f"reference {reference!r} falls to {np.min(ref_rpm):.1f} rpm: order tracking needs "
            f"a turning reference shaft; cut the run where it turns"
        )
    rpm_min, rpm_max = float(np.min(ref_rpm)), float(np.max(ref_rpm))
    _check_order_limits(run, names, reference, s.orders, ref_rpm)
    # the tracked channels only: the reference gives the speed axis, its trend below
    # trend_cutoff_hz, which a slow CAN engine speed carries (a pickup tracked against it is fine)
    _check_rate_limits(run, names, s.orders, rpm_max, fs)
    lowest_hz = min(s.orders) * rpm_min / 60.0
    if s.trend_cutoff_hz > 0.5 * lowest_hz:
        warnings.append(
            f"trend cutoff {s.trend_cutoff_hz:g} Hz is not well below the lowest order frequency "
            f"({lowest_hz:.1f} Hz for order {order_key(min(s.orders))} at {rpm_min:.0f} rpm): "
            f"the order is partly removed with the trend"
        )
    points = tracking_points(ref_rpm, fs, s.rpm_step, s.direction)
    sweep = sweep_rate_for_frames(points)
    if len(points.rpm) < 3:
        warnings.append(
            f"the reference covers only {rpm_min:.0f}–{rpm_max:.0f} rpm: "
            f"{len(points.rpm)} tracking points at {s.rpm_step:g} rpm"
        )
    info: dict[str, Any] = {
        "reference": reference,
        "rpm_step": s.rpm_step,
        "direction": points.direction,
        "sweep_rate_rpm_per_s": sweep * (1 if points.direction == "up" else -1),
        "rpm_range": [rpm_min, rpm_max],
        "orders": [float(o) for o in s.orders],
        "method": s.method,
        "amplitude": s.amplitude,
        "window": s.window,
        "correction": s.correction,
        "db": s.db,
        "trend": f"zero-phase 4th-order Butterworth low-pass, {s.trend_cutoff_hz:g} Hz",
        "trend_cutoff_hz": s.trend_cutoff_hz,
    }
    ctx = _Context(
        run,
        s,
        reference,
        names,
        fs,
        n,
        ref_rpm,
        reference_angle_rev(ref_rpm, fs),
        points,
        sweep,
        info,
        warnings,
    )
    if s.maps:
        _setup_maps(ctx, lowest_hz)
    if s.method == "vkf":
        ctx.vkf_plan = vkf_plan(ctx)
    return ctx


def _setup_maps(ctx: _Context, lowest_hz: float) -> None:
    """Frame lengths of the frequency map and order map, and the angle-domain resampling."""
    s, fs = ctx.settings, ctx.fs
    frame_s = 1.0 / s.resolution_hz if s.resolution_hz is not None else s.frame_s
    if frame_s is None:
        frame_s = auto_frame_s(ctx.points, lowest_hz, s.frame_span_rpm)
        frame_s = fast_frame_s(frame_s, fs, ctx.n)
    revolutions = s.frame_revolutions
    if revolutions is None:
        revolutions = auto_frame_revolutions(ctx.points, s.frame_span_rpm)
    top_order = s.max_map_order or max(12.0, 1.5 * max(s.orders))
    spr = samples_per_rev_for(top_order, ctx.rpm_min, ctx.rpm_max)
    ctx.frame_s, ctx.frame_revolutions, ctx.samples_per_rev = frame_s, revolutions, spr
    if s.method == "map" and s.cut_from == "order":
        ctx.warnings += _shared_bands(s.orders, revolutions, s.band_orders)
    ctx.info.update(
        frame_s=float(round(frame_s * fs) / fs),
        resolution_hz=float(fs / round(frame_s * fs)),
        frame_revolutions=float(revolutions),
        order_resolution=1.0 / float(revolutions),
        samples_per_rev=spr,
        cut_from=s.cut_from,
    )


def _shared_bands(orders, revolutions: float, band_orders: float | None) -> list[str]:
    """A warning for each pair of ``orders`` the order map does not separate: one inside the
    other's cut band (default two lines either side, the window's main lobe, of an order map of
    ``revolutions``-revolution blocks: 1/revolutions order per line), so that its cut holds the
    other order's amplitude too (the 3rd and 3.5th orders in 2-revolution blocks)."""
    half = 0.5 * band_orders if band_orders is not None else 2.0 / revolutions
    ordered = sorted(float(o) for o in orders)
    out = []
    for a, b in itertools.pairwise(ordered):
        if b - a <= half + 1e-9:
            out.append(
                f"orders {a:g} and {b:g} are not separated by the order map: each lies in the "
                f"other's cut band (±{half:.3g} order: {revolutions:g}-revolution blocks, "
                f"1/{revolutions:g} order per line), so each cut holds both; use --method vkf, "
                f"or longer blocks (--revolutions {math.floor(2.0 / (b - a)) + 1:d} or more)"
            )
    return out


def _channel_maps(ctx: _Context, name: str, x: np.ndarray) -> ChannelTracking:
    """Frequency and order maps of one channel's fluctuation (when the settings want maps)."""
    s = ctx.settings
    fmap = omap = None
    overall_rpm = overall = np.zeros(0)
    if s.maps:
        assert ctx.frame_s is not None and ctx.frame_revolutions is not None
        fmap = frequency_map(x, ctx.fs, ctx.points, ctx.frame_s, s.window, name)
        angle_domain = to_angle_domain(x, ctx.fs, ctx.angle_rev, ctx.samples_per_rev, ctx.rpm_min)
        omap = order_map(
            angle_domain, ctx.angle_rev, ctx.fs, ctx.points, ctx.frame_revolutions, s.window, name
        )
        overall_rpm, overall = fmap.rpm, fmap.overall_rms()
    return ChannelTracking(name, rms(x), fmap, omap, overall_rpm, overall)


def _map_orders(ctx: _Context, ch: ChannelTracking) -> None:
    """Order cuts of one channel from its order map (or frequency map) and their resonances."""
    s = ctx.settings
    source = ch.order_map if s.cut_from == "order" else ch.frequency_map
    assert source is not None
    for o in s.orders:
        cut = source.cut(o, s.band_orders, s.band_hz, s.amplitude)
        ch.orders[o] = OrderTrack(
            channel=ch.name,
            order=o,
            method="map",
            amplitude=s.amplitude,
            rpm=source.rpm,
            time_s=source.time_s,
            amplitude_rpm=cut,
            resonance=find_resonance(
                source.rpm,
                cut,
                o,
                s.amplitude,
                time_s=source.time_s,
                settle_s=_map_settle_s(source),
            ),
            source=f"{s.cut_from}_map",
            band=_band_text(s.band_orders, s.band_hz, source),
        )


def _vkf_filter(ctx: _Context, x: np.ndarray) -> tuple[VoldKalmanResult, np.ndarray]:
    """The Vold-Kalman filter of one channel with the settings' band; returns it and the band
    used (Hz, shape ``(K, N)``)."""
    s = ctx.settings
    orders = s.orders
    if s.bandwidth_hz is None and s.bandwidth_fraction is None:
        return vkf_auto_bandwidth(ctx, x)
    joint = ctx.vkf_plan.joint if ctx.vkf_plan is not None else ()
    vk = vkf_clustered(ctx, x, joint, s.bandwidth_hz, s.bandwidth_fraction)
    if s.bandwidth_hz is not None:
        band = np.full((len(orders), ctx.n), float(s.bandwidth_hz))
    else:
        band = np.array([s.bandwidth_fraction * o * ctx.ref_rpm / 60.0 for o in orders])
    return vk, band


def _vkf_orders(ctx: _Context, ch: ChannelTracking, x: np.ndarray) -> dict[str, float]:
    """Vold-Kalman cuts of one channel and their resonances; returns the band at each peak."""
    s, fs, n = ctx.settings, ctx.fs, ctx.n
    vk, band = _vkf_filter(ctx, x)
    at = ctx.points.time_s * fs
    sample = np.arange(n, dtype=float)
    step = max(1, vk.decimation)
    band_at_peak: dict[str, float] = {}
    waveforms = vk.waveform_rpm if s.keep_waveforms else None
    for i, o in enumerate(s.orders):
        env = vk.envelope[i]
        env_pts = np.interp(at, sample, env.real) + 1j * np.interp(at, sample, env.imag)
        cut = format_amplitude(np.abs(env_pts) / math.sqrt(2), s.amplitude)
        env_fmt = format_amplitude(np.abs(env) / math.sqrt(2), s.amplitude)
        # Resonance from the envelope itself (every retained sample), not the rpm grid;
        # samples within the filter's settling time of either end are never a peak.
        res = find_resonance(
            ctx.ref_rpm[::step],
            env_fmt[::step],
            o,
            s.amplitude,
            time_s=np.arange(0, n, step) / fs,
            settle_s=_vkf_settle_s(band[i]),
        )
        peak_at = int(np.argmax(vk.amplitude_rpm[i]))
        band_at_peak[order_key(o)] = float(band[i, peak_at])
        ch.orders[o] = OrderTrack(
            channel=ch.name,
            order=o,
            method="vkf",
            amplitude=s.amplitude,
            rpm=ctx.points.rpm,
            time_s=ctx.points.time_s,
            amplitude_rpm=cut,
            resonance=res,
            source="vkf",
            bandwidth_hz=band_at_peak[order_key(o)],
            phase_deg=np.rad2deg(np.angle(env_pts)),
            envelope_rpm=env_fmt if s.keep_waveforms else None,
            waveform_rpm=waveforms[i] if waveforms is not None else None,
            joint_orders=ctx.vkf_plan.joint if ctx.vkf_plan is not None else (),
        )
    return band_at_peak


def _track_channel(ctx: _Context, name: str) -> tuple[ChannelTracking, dict[str, float] | None]:
    """Maps, order cuts and resonances of one channel."""
    s = ctx.settings
    speed = np.asarray(ctx.run.speeds_rpm[name], dtype=float)
    # the reference's trend is the one _prepare computed (the same call on the same samples)
    trend = ctx.ref_rpm if name == ctx.reference else speed_trend(speed, ctx.fs, s.trend_cutoff_hz)
    x = speed - trend
    ch = _channel_maps(ctx, name, x)
    if s.method == "map":
        _map_orders(ctx, ch)
        return ch, None
    return ch, _vkf_orders(ctx, ch, x)


def _describe(
    ctx: _Context, results: dict[str, ChannelTracking], bands: dict[str, dict[str, float]]
) -> None:
    """Add what the maps and the Vold-Kalman filter used to ``ctx.info``."""
    s, info = ctx.settings, ctx.info
    if s.method == "vkf":
        info["vkf"] = {
            "filter_order": s.filter_order,
            "bandwidth": (
                f"{s.bandwidth_hz:g} Hz"
                if s.bandwidth_hz is not None
                else f"{s.bandwidth_fraction:g} × order frequency"
                if s.bandwidth_fraction is not None
                else "auto: 4 / (half the -3 dB passage time), capped by the engine half orders; "
                "8 / (pi x that time) at a peak, neighbours held stiff there"
            ),
            "bandwidth_hz_at_peak": bands,
        }
        plan = ctx.vkf_plan
        if plan is not None:
            info["vkf"].update(
                joint_orders=list(plan.joint),
                engine_half_order=plan.half_order,
                engine_ratio=plan.engine_ratio,
                half_orders_distinguishable=plan.distinguishable,
                band_cap_orders={
                    order_key(o): c for o, c in zip(s.orders, plan.cap_orders, strict=True)
                },
            )
            if not plan.distinguishable and s.joint_neighbours:
                ctx.warnings.append(
                    f"the sweep ({abs(ctx.sweep):.0f} rpm/s) is too fast to separate the engine "
                    f"half orders next to {', '.join(order_key(o) for o in s.orders)} at "
                    f"{ctx.rpm_min:.0f} rpm: they are not tracked jointly and may leak in"
                )
    if s.maps and results:
        first = next(iter(results.values()))
        fm, om = first.frequency_map, first.order_map
        assert fm is not None and om is not None
        info["frame_span_rpm"] = _median(np.abs(fm.frame_span_rpm))
        info["overlap"] = _median(fm.overlap)
        info["order_map_span_rpm"] = _median(np.abs(om.frame_span_rpm))
        info["order_map_overlap"] = _median(om.overlap)
        info["anti_alias_hz"] = om.anti_alias_hz


def _clutch(ctx: _Context) -> tuple[float | None, np.ndarray | None]:
    """RMS and fluctuation of the clutch relative speed (flywheel − gearbox input)."""
    run = ctx.run
    if not all(c in run.speeds_rpm for c in CLUTCH_CHANNELS):
        ctx.warnings.append(
            "no clutch relative speed: the run needs both flywheel and gearbox_input channels"
        )
        return None, None
    rel = clutch_relative_speed(run.speeds_rpm["flywheel"], run.speeds_rpm["gearbox_input"])
    relative = rel - speed_trend(rel, ctx.fs, ctx.settings.trend_cutoff_hz)
    return rms(relative), relative


def track_run(
    run: Run, settings: TrackingSettings | None = None, **overrides: Any
) -> TrackingResult:
    """Track ``run`` against its reference speed; see the module doc for the pipeline.

    ``settings`` is a :class:`~.settings.TrackingSettings` (default: its defaults);
    ``overrides`` are field names of it (``track_run(run, orders=(3,), method="vkf")``). The
    result carries the settings as ``result.tracking``. Each field's meaning and default is
    documented on :class:`~.settings.TrackingSettings`.
    """
    from torsion.dsp import compiled_filters

    s = resolve_settings(settings, **overrides)
    # the Vold-Kalman solver loads numba: the low-passes use its compiled recursion too
    with compiled_filters(s.method == "vkf"):
        ctx = _prepare(run, s)
        results: dict[str, ChannelTracking] = {}
        bands: dict[str, dict[str, float]] = {}
        for name in ctx.names:
            results[name], band = _track_channel(ctx, name)
            if band is not None:
                bands[name] = band
        _describe(ctx, results, bands)
        relative_rms, relative = _clutch(ctx)
    return TrackingResult(
        reference=ctx.reference,
        run_name=run.name,
        source=run.source,
        rate_hz=ctx.fs,
        direction=ctx.points.direction,
        time_s=run.start_s + np.arange(ctx.n) / ctx.fs,
        reference_rpm=ctx.ref_rpm,
        channels=results,
        clutch_relative_rms_rpm=relative_rms,
        clutch_relative_speed_rpm=relative,
        settings=ctx.info,
        warnings=list(run.warnings) + ctx.warnings,
        tracking=s,
    )


def _source_rates(run: Run, names) -> dict[str, float]:
    """The source rates [Hz] ingest recorded for those of ``names`` that have one."""
    sources = run.metadata.get("source_rate_hz") or {}
    return {n: float(sources[n]) for n in dict.fromkeys(names) if n in sources}


def _check_rate_limits(run: Run, names, orders, rpm_max: float, fs: float) -> None:
    """Refuse orders above 45 % of the rate of the slowest information among ``names``: the
    run's sample rate ``fs``, or a channel's own source rate (``metadata["source_rate_hz"]``,
    written by ingest: a CAN engine speed sent every 20 ms is put on the run's 100 Hz grid but
    carries only 50 Hz, and an order above 22.5 Hz in it is an alias, not a resonance)."""
    top = max(orders) * rpm_max / 60.0
    own = _source_rates(run, names)
    slowest = min(own, key=own.get) if own else None
    if slowest is not None and own[slowest] < fs and top >= 0.45 * own[slowest]:
        raise TrackingError(
            f"run {run.name!r}: order {order_key(max(orders))} reaches {top:.1f} Hz at "
            f"{rpm_max:.0f} rpm, above 45 % of the {own[slowest]:.4g} Hz source rate of channel "
            f"{slowest!r} (resampled onto the run's {fs:g} Hz grid, it holds only aliases above "
            f"{0.45 * own[slowest]:.4g} Hz); choose orders up to "
            f"{0.45 * own[slowest] * 60.0 / rpm_max:.3g}, or channels sampled faster"
        )
    if top >= 0.45 * fs:
        raise TrackingError(
            f"order {order_key(max(orders))} reaches {top:.1f} Hz at {rpm_max:.0f} rpm, above "
            f"45 % of the sample rate {fs:g} Hz: choose lower orders or a faster-sampled run"
        )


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
    settings = kwargs.pop("settings", None)
    if settings is not None and "reference" not in kwargs:
        kwargs["reference"] = settings.reference or reference
    else:
        kwargs.setdefault("reference", reference)
    return track_run(run, settings, **kwargs)


__all__ = [
    "ChannelTracking",
    "OrderTrack",
    "TrackingPoints",
    "TrackingResult",
    "TrackingSettings",
    "order_key",
    "resolve_settings",
    "track_run",
    "track_speeds",
]
