"""What one tracked run gives a calibration: the resonances of each order per place
(:class:`Peak`, with the fit's own scatter), the clutch RMS, a tip-in's shuffle, the run's rate
and teeth — a :class:`RunTargets`; tracked once with the campaign's settings (or loaded where a
result saved with the same settings exists)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from torsion.vocabulary import PLACES

from .target_types import TRACKING_RPM_STEP


def shuffle_frequency(
    time_s,
    speeds_rpm: dict,
    band_hz: tuple[float, float] = (1.5, 8.0),
    window_s: float = 3.0,
    places: tuple[str, ...] = ("gearbox_output", "middle_axle", "rear_axle", "gearbox_input"),
    prominence: float = 4.0,
) -> tuple[float, float] | None:
    """Shuffle frequency [Hz] at the start of a run-up, and its uncertainty, or None.

    The shuffle shows as a low-frequency oscillation of the driveline behind the clutch at the
    beginning of an acceleration (study, Figures 8 and 14: 3.4 Hz measured). The first
    ``window_s`` of the first channel of ``places`` present, less a quadratic trend (the
    run-up), Hann-windowed and zero-padded 16×: the largest line in ``band_hz``, refined by a
    parabola through the log-magnitudes of its neighbours. Present when that line stands
    ``prominence`` times above the band's median; uncertainty 1/(4 T) Hz over a window of T s
    (a quarter of the line spacing, the accuracy of an interpolated peak on a clean tone).
    """
    import numpy as np

    time_s = np.asarray(time_s, dtype=float)
    place = next((p for p in places if p in speeds_rpm), None)
    if place is None or len(time_s) < 16:
        return None
    rate = (len(time_s) - 1) / (time_s[-1] - time_s[0])
    n = min(len(time_s), max(16, round(window_s * rate)))
    t = time_s[:n] - time_s[0]
    y = np.asarray(speeds_rpm[place], dtype=float)[:n]
    y = y - np.polyval(np.polyfit(t, y, 2), t)
    duration = n / rate
    if duration * band_hz[0] < 2.0:
        return None  # fewer than two cycles of the lowest frequency: nothing to read
    w = np.hanning(n)
    pad = 16 * int(2 ** math.ceil(math.log2(n)))
    spectrum = np.abs(np.fft.rfft(y * w, pad))
    freqs = np.fft.rfftfreq(pad, 1.0 / rate)
    inside = np.flatnonzero((freqs >= band_hz[0]) & (freqs <= band_hz[1]))
    if len(inside) < 3:
        return None
    i = inside[int(np.argmax(spectrum[inside]))]
    coarse = np.abs(np.fft.rfft(y * w))[
        (np.fft.rfftfreq(n, 1.0 / rate) >= band_hz[0])
        & (np.fft.rfftfreq(n, 1.0 / rate) <= band_hz[1])
    ]
    floor = float(np.median(coarse)) if len(coarse) else 0.0
    if i in (inside[0], inside[-1]) or spectrum[i] < prominence * max(floor, 1e-12):
        return None
    a, b, c = np.log(np.maximum(spectrum[i - 1 : i + 2], 1e-300))
    denom = a - 2 * b + c
    shift = 0.5 * (a - c) / denom if denom < 0 else 0.0
    frequency = float(freqs[i] + shift * (freqs[1] - freqs[0]))
    return frequency, 1.0 / (4.0 * duration)


EDGE_STEPS = 3  # rpm increments from either end of a run within which a maximum is an edge
BROAD_STEPS = 20  # a maximum this many increments inside the run needs only its upper -3 dB point


@dataclass(frozen=True)
class Peak:
    """One order's resonance at one place of one run: critical engine speed [rpm], frequency
    [Hz], peak amplitude [rpm], and the resonance fit's own scatter on the cut (jackknife sds of
    the critical speed and the peak, :func:`calib.measurement.jackknife_resonance`; nan when
    fewer than five samples enter the fit)."""

    critical_rpm: float
    frequency_hz: float
    amplitude_rpm: float
    sd_critical_rpm: float = math.nan
    sd_amplitude_rpm: float = math.nan


@dataclass
class RunTargets:
    """What one tracked run gives the calibration (a tip-in: its ``shuffle`` estimate)."""

    run: str
    path: str
    kind: str = "run_up"
    peaks: dict = field(default_factory=dict)  # order -> {place: Peak}
    not_resonant: dict = field(default_factory=dict)  # order -> [places without a resonance]
    needed_rpm: float = 0.0  # a prediction of its peaks needs the run to here (0: all of it)
    clutch_relative_rms_rpm: float | None = None
    channels: tuple[str, ...] = ()
    teeth: tuple[tuple[str, int], ...] = ()
    rpm_range: object = None
    resolved: dict = field(default_factory=dict)  # the frames the tracking resolved
    rate_hz: float = 0.0
    duration_s: float = 0.0
    rpm_step: float = TRACKING_RPM_STEP
    shuffle: object = None
    warnings: list[str] = field(default_factory=list)
    error: str = ""
    # channels whose sensor ingest did not trust (ingest.diagnostics: gaps not found, dropouts
    # bridged, irregular intervals): channel -> the sentence saying why
    weak: dict = field(default_factory=dict)

    def order_peaks(self, order: float) -> dict:
        return self.peaks.get(order, {})


def weak_channels(folder, name: str) -> dict[str, str]:
    """``{channel: why}`` of the run's channels whose sensor diagnostics fall below
    :data:`torsion.ingest.diagnostics.WEAK_TRUST` (none for a run without a sidecar, or one
    written before the diagnostics)."""
    from torsion.ingest.diagnostics import RunSensors
    from torsion.ingest.errors import IngestError

    path = getattr(folder, "sensors_json", None)
    if path is None:
        return {}
    try:
        return RunSensors.load(path(name)).weak()
    except IngestError:
        return {}


def without_gaps(run, path: str):
    """The run without its channels that have gaps (NaN spans ingest left where a sensor lost
    its signal), and a warning per channel left out: the targets use what is valid, a campaign
    is never refused for a channel with a gap (the run without a reference channel is)."""
    import numpy as np
    from torsion.ingest.errors import SpeedFileError

    gaps = run.metadata.get("gaps") or {}
    bad = [name for name, v in run.speeds_rpm.items() if np.isnan(v).any()]
    if not bad:
        return run, []
    if run.reference in bad:
        run.require_finite([run.reference])  # raises, naming the file, line and column
    warnings = [
        f"{path}: channel {name} has gaps (first at {gaps.get(name) or 'a NaN sample'}): left "
        "out of this run's targets"
        for name in bad
    ]
    kept = {k: v for k, v in run.speeds_rpm.items() if k not in bad}
    if not kept:
        raise SpeedFileError(f"{path}: every speed channel has gaps")
    from dataclasses import replace

    return replace(run, speeds_rpm=kept), warnings


def tip_in_targets(folder, row) -> RunTargets:
    """The shuffle of one tip-in run (:func:`torsion.ingest.shuffle.shuffle_estimate`):
    ``folder`` an :class:`~torsion.ingest.folder.IngestFolder`, ``row`` its ``RunRow``."""
    from torsion.ingest.shuffle import shuffle_estimate

    path = folder.run_csv(row.run)
    run, warnings = without_gaps(folder.run(row.run), str(path))
    ramp = row.ramp_s if math.isfinite(row.ramp_s) else 0.0
    t = run.time_s
    onset = row.onset_s
    # the ringing from the end of the pedal ramp (from its onset, when ingest found it)
    begin = onset + ramp if math.isfinite(onset) and t[0] - 0.1 <= onset <= t[-1] else t[0] + ramp
    est = shuffle_estimate(t, run.speeds_rpm, begin, t[-1], warnings=warnings, where=str(path))
    return RunTargets(
        row.run,
        str(path),
        kind="tip_in",
        shuffle=est,
        warnings=warnings,
        rate_hz=(len(t) - 1) / (t[-1] - t[0]),
        duration_s=float(t[-1] - t[0]),
        teeth=tuple(sorted(folder.sensors(row.run).items())),
        channels=tuple(sorted(run.speeds_rpm)),
    )


FIT_FLOOR = 0.6  # the resonance fit's lowest sample (ingest.tracking.resonance.FIT_FLOOR)


def _needed_rpm(rpm, amplitude, r) -> float:
    """How far a prediction must run for this resonance: where the cut falls below the fit's
    floor above the peak, plus a margin for a peak that moves with the parameters (15 % of the
    critical speed, at least 150 rpm); ``inf`` when it never falls that low in the run."""
    import numpy as np

    x = np.asarray(rpm, dtype=float)
    a = np.asarray(amplitude, dtype=float)
    above = np.flatnonzero((x > r.critical_rpm) & (a < FIT_FLOOR * r.peak_amplitude_rpm))
    if not len(above):
        return math.inf
    return float(x[above[0]]) + max(150.0, 0.15 * r.critical_rpm)


def track_run_targets(folder, row, settings, saved: str | Path | None = None) -> RunTargets:
    """Track one run of ``folder`` (an :class:`~torsion.ingest.folder.IngestFolder`; ``row`` its
    ``RunRow``) with the campaign's ``settings`` (or load its result saved at ``saved`` when it
    was tracked with the same settings): per engine order, the clutch-mode resonance and the
    peaks per place; the clutch RMS."""
    from torsion.ingest.folder import saved_tracking
    from torsion.ingest.tracking import track_run

    path = str(folder.run_csv(row.run))
    run, warnings = without_gaps(folder.run(row.run), path)
    result = saved_tracking(saved, settings) or track_run(run, **settings.kwargs())
    warnings += list(result.warnings)
    t = run.time_s
    peaks, not_resonant, needed = {}, {}, []
    for o in settings.orders:
        found, edge_places = {}, []
        for place in run.speeds_rpm:
            if place not in PLACES:
                continue
            peak = _order_peak(result.order(place, o), place, o, path, warnings)
            if peak is None:
                edge_places.append(place)
                continue
            found[place], need = peak
            needed.append(need)
        peaks[o], not_resonant[o] = found, edge_places
    return RunTargets(
        row.run,
        path,
        peaks=peaks,
        not_resonant=not_resonant,
        needed_rpm=max(needed) if needed and all(math.isfinite(v) for v in needed) else 0.0,
        clutch_relative_rms_rpm=result.clutch_relative_rms_rpm,
        channels=tuple(sorted(run.speeds_rpm)),
        teeth=tuple(sorted(folder.sensors(row.run).items())),
        rpm_range=result.settings.get("rpm_range"),
        resolved={
            k: result.settings[k]
            for k in ("frame_s", "frame_revolutions")
            if result.settings.get(k) is not None
        },
        rate_hz=(len(t) - 1) / (t[-1] - t[0]) if len(t) > 1 else 0.0,
        duration_s=float(t[-1] - t[0]) if len(t) > 1 else 0.0,
        rpm_step=float(settings.rpm_step),
        warnings=warnings,
        weak=weak_channels(folder, row.run),
    )


def fitted_resonance(track, order: float):
    """The resonance fit of one order cut without the 3 dB rise-and-fall rule (the tracker's
    estimator, :func:`torsion.ingest.tracking.resonance.find_resonance`): how a cut just short
    of the rule is estimated, alike in the measurement and in its predictions."""
    from torsion.ingest.tracking.resonance import find_resonance

    return find_resonance(
        track.rpm,
        track.amplitude_rpm,
        order,
        track.amplitude,
        time_s=track.time_s,
        settle_s=track.resonance.settle_s,
        require_rise_fall=False,
    )


def _order_peak(track, place: str, order: float, path, warnings: list[str]):
    """((critical rpm, frequency Hz, peak rpm), rpm the prediction must reach) of one order's
    cut at ``place``, or None (with a warning) when its maximum is not a resonance the order
    crossed inside the run."""
    r = track.resonance
    if place == "gearbox_input" and not r.is_resonance and len(track.rpm):
        # the clutch mode, heavily damped, near the run's start: its cut need not fall
        # 3 dB towards the start. Estimated by the same resonance fit the predictions
        # use; the rule below (upper -3 dB point and a maximum well inside) decides.
        r = fitted_resonance(track, order)
    rpm = [float(x) for x in track.rpm] if len(track.rpm) else []
    # a maximum at either end of the swept range, or one that does not fall by 3 dB on
    # both sides inside the run, is where the run starts or stops, not a resonance the
    # order crossed: no target from it
    at_edge = bool(rpm) and min(abs(r.critical_rpm - rpm[0]), abs(r.critical_rpm - rpm[-1])) <= (
        EDGE_STEPS * TRACKING_RPM_STEP
    )
    margin = EDGE_STEPS * TRACKING_RPM_STEP
    lower, upper = (r.lower_3db_rpm or math.nan), (r.upper_3db_rpm or math.nan)
    lo_rpm, hi_rpm = (min(rpm[0], rpm[-1]), max(rpm[0], rpm[-1])) if rpm else (0, 0)
    below = math.isfinite(lower) and lower > lo_rpm + margin
    above = math.isfinite(upper) and upper < hi_rpm - margin
    # both half-power points inside the run; or, for a heavily damped resonance near
    # the run's start, the upper one and a maximum well inside (BROAD_STEPS from the
    # start): a local maximum the prediction, tracked alike, is compared with
    inside = min(r.critical_rpm - lo_rpm, hi_rpm - r.critical_rpm) >= (
        BROAD_STEPS * TRACKING_RPM_STEP
    )
    resolved = bool(rpm) and ((below and above) or (above and inside))
    if at_edge or not resolved:
        if place != "gearbox_input":
            # no peak target there (listed in ``not_resonant``): the clutch mode's own place
            # is the gearbox input, elsewhere a cut without a resonance is common physics
            return None
        at = r.critical_rpm if math.isfinite(r.critical_rpm) else r.max_at_rpm
        span = f"{rpm[0]:.0f}-{rpm[-1]:.0f} rpm" if rpm else "no speeds tracked"
        warnings.append(
            f"{path}: {place} order {order:g} maximum at {at:.0f} rpm is not a resonance inside "
            f"the run ({span}; {'at its edge' if at_edge else 'no -3 dB point on both sides'})"
            ": no target"
        )
        return None
    peak = Peak(r.critical_rpm, r.frequency_hz, r.peak_amplitude_rpm, *_scatter(track, order))
    return peak, _needed_rpm(rpm, track.amplitude_rpm, r)


def _scatter(track, order: float) -> tuple[float, float]:
    """The resonance fit's own scatter on this cut (jackknife, calib.measurement)."""
    import numpy as np
    from torsion.ingest.tracking.resonance import find_resonance

    from .measurement import jackknife_resonance

    time_s = None if track.time_s is None else np.asarray(track.time_s, dtype=float)
    rpm = np.asarray(track.rpm, dtype=float)
    amp = np.asarray(track.amplitude_rpm, dtype=float)

    def estimate(keep):
        r = find_resonance(
            rpm[keep],
            amp[keep],
            order,
            track.amplitude,
            time_s=None if time_s is None else time_s[keep],
            settle_s=track.resonance.settle_s,
            require_rise_fall=False,
        )
        return r.critical_rpm, r.peak_amplitude_rpm

    return jackknife_resonance(track, estimate)


def track_job(job) -> RunTargets:
    """Executor entry: ``(folder, row, settings, saved)`` -> the run's :class:`RunTargets`
    (``settings`` None: a tip-in); a run that cannot be tracked gives its ``error``."""
    from torsion.ingest.errors import IngestError
    from torsion.ingest.tracking.errors import TrackingError

    folder, row, settings, saved = job
    try:
        if settings is None:
            return tip_in_targets(folder, row)
        return track_run_targets(folder, row, settings, saved)
    except (TrackingError, IngestError) as exc:  # this run cannot be tracked: the others can
        return RunTargets(row.run, str(folder.run_csv(row.run)), error=str(exc))


class _LooseRun:
    """One speed CSV outside an ingest folder, read like a folder's run (its sensors sidecar
    ``<run>.sensors.json`` beside it)."""

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)

    def run_csv(self, name: str) -> Path:
        return self.path

    def run(self, name: str):
        from torsion.ingest.folder import read_speed_table

        return read_speed_table(self.path)

    def sensors(self, name: str) -> dict[str, int]:
        from torsion.ingest.folder import read_sensors

        return read_sensors(self.path.with_suffix(".sensors.json"))


def track_csv_targets(path: str | Path, settings) -> RunTargets:
    """:func:`track_run_targets` of one speed CSV (a run written elsewhere than in an ingest
    folder, e.g. by ``torsion simulate``)."""
    from torsion.ingest.folder import RunRow

    return track_run_targets(_LooseRun(path), RunRow(run=Path(path).stem), settings)
