"""Calibration targets: what the truck really does, per gear, load case and throttle.

Targets come from a targets TOML (a user with a list of frequencies per gear) or from tracked
runs of a campaign folder (``torsion ingest --out DIR``). Either way they become one
:class:`TargetSet`: the :class:`Case` list (one gear, vehicle mass and throttle each) and the
:class:`Observation` list (one measured number each, with its uncertainty ``sigma``).

Targets TOML::

    [[target]]
    gear = 10
    load = "full"                  # or load_kg = 30000 ("empty", "full", "30 t" …)
    mode = "clutch"                # or "shuffle"
    frequency_hz = 40.0
    sigma_hz = 0.25                # optional (default: the tracking resolution, below)
    throttle = "wot"               # optional: "wot" (1.0, default), "pot" (0.5) or 0-1
    location = "gearbox_input"     # amplitude targets: place, order and 3rd-order peak
    order = 3
    peak_amplitude_rpm = 69.3
    sigma_amplitude_rpm = 2.0      # optional
    critical_rpm = 800             # optional: critical engine speed of the order (sigma_rpm)
    clutch_relative_rms_rpm = 42.3 # optional: RMS of the clutch relative speed (sigma_rms_rpm)

Default uncertainties (used when a sigma is not given) follow the tracking resolution of the
study ("the resolution is 5 rpm or 0.25 Hz", section "Parametric effects"): one rpm increment of
the tracking for a critical speed (5 rpm), the order frequency of one increment for a
resonance frequency (3 × 5 / 60 = 0.25 Hz for the 3rd order), 0.1 Hz for a shuffle frequency
(read from a few cycles at the run start, the study reports it to 0.1 Hz), 3 % for peak
amplitudes and RMS values (the amplitude accuracy of a windowed order cut), at least 0.5 rpm.
From tracked runs the uncertainty of a case is sqrt(resolution² + s²/n) with s the standard
deviation of its n repeated runs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

from torsion.vocabulary import PLACES

from .errors import TargetError
from .run_targets import (
    Peak,
    RunTargets,
    fitted_resonance,
    shuffle_frequency,
    tip_in_targets,
    track_job,
    track_run_targets,
)
from .target_types import (
    DEFAULT_LINEARIZATION_RPM,
    DEFAULT_ORDER,
    MODES,
    QUANTITIES,
    TRACKING_RPM_STEP,
    Case,
    Observation,
    TargetSet,
    amplitude_sigma,
    as_orders,
    campaign_tracking,
    case_name,
    frequency_resolution_hz,
    parse_throttle,
    run_throttle,
)
from .typed_targets import read_targets_toml

__all__ = [
    "DEFAULT_LINEARIZATION_RPM",
    "DEFAULT_ORDER",
    "MODES",
    "QUANTITIES",
    "TRACKING_RPM_STEP",
    "Case",
    "Observation",
    "Peak",
    "RunTargets",
    "TargetSet",
    "amplitude_sigma",
    "as_orders",
    "campaign_tracking",
    "case_name",
    "fitted_resonance",
    "frequency_resolution_hz",
    "parse_throttle",
    "read_targets_toml",
    "run_throttle",
    "shuffle_frequency",
    "targets_from_campaign",
    "tip_in_targets",
    "track_run_targets",
]


def targets_from_campaign(
    folder: str | Path,
    params,
    settings=None,
    *,
    mapper=map,
    progress=None,
    tracked: str | Path | None = None,
    only=None,
) -> TargetSet:
    """Targets from the tracked runs of a campaign folder, grouped per gear, load, throttle.

    Every run is tracked once with the campaign's tracking ``settings`` (a
    :class:`~torsion.ingest.tracking.settings.TrackingSettings`, e.g. a manifest's
    ``[tracking]`` or :func:`campaign_tracking`'s orders and method; default: the 3rd order,
    map, 5 rpm increments); the clutch mode is each order's resonance at the gearbox input.
    Runs without gear, load or throttle are skipped with a warning. ``mapper`` maps the
    tracking over runs (an executor's map for parallel tracking). ``tracked``: a folder of
    saved tracking results (``<run>.json``, e.g. ``torsion run``'s ``tracking/``), reused for
    every run tracked there with the same settings (track once). ``only``: a predicate on run
    names; other runs are neither tracked nor used.
    """
    ingest = _ingest_folder(Path(folder))
    warnings: list[str] = []
    usable = usable_runs(ingest, params, only, warnings)
    settings = settings if settings is not None else campaign_tracking()

    def saved(row):
        return str(Path(tracked) / f"{row.run}.json") if tracked is not None else None

    jobs = [(ingest, u.row, None if u.row.is_tip_in else settings, saved(u.row)) for u in usable]
    results = list(mapper(track_job, jobs))
    groups = group_runs(usable, results, warnings, progress)
    cases, observations = [], []
    for name, members in groups.items():
        build = tip_in_case if members[0][0].row.is_tip_in else run_up_case
        built = build(name, members, settings, warnings)
        if built is not None:
            cases.append(built[0])
            observations += built[1]
    failed = [w for w in warnings if ": not tracked, no target: " in w]
    if not cases and failed:
        raise TargetError(
            f"{ingest.runs_csv}: no run could be tracked for order "
            f"{', '.join(f'{o:g}' for o in settings.orders)} targets: "
            + "; ".join(failed[:5])
            + (f"; … {len(failed) - 5} more" if len(failed) > 5 else "")
            + ". Order tracking needs speeds sampled well above the order's frequency: pickup or "
            "encoder channels (a CAN engine speed at 100 Hz carries order 3 only below 900 rpm)"
        )
    return TargetSet(cases, observations, str(folder), warnings)


def _ingest_folder(folder: Path):
    from torsion.ingest.folder import IngestFolder

    for candidate in (folder, folder / "ingest"):
        if IngestFolder.is_one(candidate):
            return IngestFolder(candidate)
    if not folder.exists():
        raise TargetError(f"{folder}: no such folder (give the output folder of 'torsion ingest')")
    if not folder.is_dir():
        raise TargetError(
            f"{folder}: a file, not a folder (give the output folder of 'torsion ingest', "
            "not a log or a manifest)"
        )
    raise TargetError(
        f"{folder}: not a campaign folder: expected runs.csv and runs/<run>.csv as written by "
        "'torsion ingest --out DIR' (or a results folder holding ingest/)"
    )


@dataclass(frozen=True)
class UsableRun:
    """A ``runs.csv`` row with the conditions a case needs: gear, load (and its mass), throttle."""

    row: object  # torsion.ingest.folder.RunRow
    gear: int
    load: str
    load_kg: float
    throttle: float

    @property
    def case(self) -> str:
        name = case_name(self.gear, self.load, self.load_kg, self.throttle)
        return f"{name}_tipin" if self.row.is_tip_in else name


def usable_runs(ingest, params, only, warnings: list[str]) -> list[UsableRun]:
    """The rows of ``runs.csv`` a case can be made of; each one skipped says why."""
    from torsion.model.errors import ParameterError
    from torsion.model.params import load_mass_kg

    usable = []
    before = len(warnings)
    for row in ingest.runs:
        where = f"{ingest.runs_csv}, line {row.line} (run {row.run!r})"
        if row.gear is None:
            warnings.append(f"{where}: no gear; run skipped")
            continue
        if not 1 <= row.gear <= params.gear_count:
            warnings.append(f"{where}: gear {row.gear} out of range; run skipped")
            continue
        load = (row.load or "").strip()
        if not load:
            warnings.append(f"{where}: no load; run skipped")
            continue
        try:
            load_kg = load_mass_kg(params, load)
            throttle = run_throttle(dict(row.text), where)
        except ParameterError as exc:
            warnings.append(f"{where}: {exc}; run skipped")
            continue
        except TargetError as exc:
            warnings.append(f"{exc}; run skipped")
            continue
        if only is not None and not only(row.run):
            continue
        if not ingest.run_csv(row.run).is_file():
            warnings.append(f"{where}: {ingest.run_csv(row.run)} does not exist; run skipped")
            continue
        usable.append(UsableRun(row, row.gear, load, load_kg, throttle))
    if not usable:
        raise TargetError(_no_usable_run(ingest, warnings[before:]))
    return usable


# how a user gives a condition the logs do not carry (docs/formats.md, the campaign manifest)
_SUPPLY = {
    "no gear": "a gear: `gear = N` per file in the manifest's [[files]] or [[runs]], or "
    "[campaign.gear_ratios]",
    "no load": 'a load: `load = "full"` (or "empty", a mass) in the manifest\'s [campaign], '
    "[[files]] or [[runs]], then ingest again",
}


def _no_usable_run(ingest, skipped: list[str]) -> str:
    """The error when every run was skipped: each run's reason (the first few), and how to give
    what the logs lack."""
    head = f"{ingest.runs_csv}: no run with gear, load and throttle to calibrate against"
    if not ingest.runs:
        return f"{head}: the ingest found no acceleration run"
    if not skipped:
        return f"{head}: no run matched the selection"
    shown = "; ".join(skipped[:3]) + (f"; and {len(skipped) - 3} more" if len(skipped) > 3 else "")
    hints = [how for reason, how in _SUPPLY.items() if any(reason in s for s in skipped)]
    give = f". Give {' and '.join(hints)}" if hints else ""
    return f"{head} ({len(skipped)} of {len(ingest.runs)} skipped): {shown}{give}"


def group_runs(usable, results, warnings, progress=None) -> dict[str, list]:
    """``{case name: [(usable run, its RunTargets), ...]}``; runs that could not be tracked
    are warned about and left out."""
    groups: dict[str, list] = {}
    for u, result in zip(usable, results, strict=True):
        if result.error:
            warnings.append(f"run {u.row.run}: not tracked, no target: {result.error}")
            continue
        groups.setdefault(u.case, []).append((u, result))
        warnings += [f"run {u.row.run}: {w}" for w in result.warnings]
        if progress:
            what = "shuffle of tip-in" if u.row.is_tip_in else "tracked run"
            progress(f"{what} {u.row.run} -> case {u.case}")
    return groups


def _combine(values, resolution):
    """``(mean, sqrt(resolution² + s² / n))`` of the finite ``values``, or None."""
    import numpy as np

    values = [v for v in values if v is not None and math.isfinite(v)]
    if not values:
        return None
    spread = float(np.std(values, ddof=1)) / math.sqrt(len(values)) if len(values) > 1 else 0
    return float(np.mean(values)), math.hypot(resolution, spread)


def run_up_case(name, members, settings, warnings) -> tuple[Case, list[Observation]]:
    """A run-up case of its repeated runs: the resonances of every order, the clutch RMS; the
    runs' start and end, pedal history and the frames the measurement resolved."""
    import numpy as np

    from .measurement import combine as add_sigma
    from .measurement import model_floor

    rows = [u.row for u, _ in members]
    results = [r for _, r in members]
    runs = tuple(r.run for r in rows)
    source = f"runs {', '.join(runs)}"
    starts, ends = [r.start_rpm for r in rows], [r.end_rpm for r in rows]
    observations = []
    for o in settings.orders:
        observations += _order_observations(name, o, results, source, _combine, warnings)
    observations = _flag_weak_sensors(name, observations, results, warnings)
    rms = _combine([r.clutch_relative_rms_rpm for r in results], 0.0)
    if rms:
        sigma, parts = add_sigma(
            {
                "resolution": amplitude_sigma(rms[0]),
                "repeats": rms[1],
                "model floor": model_floor("clutch_rms", "", rms[0]),
            }
        )
        observations.append(
            Observation(name, "clutch_rms", rms[0], sigma, "", source=source, sigma_parts=parts)
        )
    needed = [r.needed_rpm for r in results]
    case = _case(
        name,
        members,
        start_rpm=float(np.nanmedian(starts)) if np.isfinite(starts).any() else 650.0,
        end_rpm=float(np.nanmedian(ends)) if np.isfinite(ends).any() else 0.0,
        # the measurement's settings with the frames it resolved: a prediction is tracked with
        # the same frames, not ones re-derived from its own sweep rate
        tracking=settings.with_(**results[0].resolved),
        fit_end_rpm=max(needed) if needed and all(v > 0 for v in needed) else 0.0,
        **_onset_of(rows),
    )
    return case, observations


def _flag_weak_sensors(name, observations, results, warnings) -> list[Observation]:
    """Targets read from a channel ingest did not trust carry why (``sensor_note``), with one
    warning per channel: a misfit of theirs names the sensor as the likelier cause."""
    from dataclasses import replace

    weak: dict[str, str] = {}
    for r in results:
        for channel, why in r.weak.items():
            weak.setdefault(channel, f"run {r.run}: {why}")
    if not weak:
        return observations
    out = []
    for o in observations:
        channel = o.location or ("gearbox_input" if o.mode == "clutch" else "")
        if channel in weak:
            o = replace(o, sensor_note=weak[channel])
        out.append(o)
    for why in weak.values():
        if any(o.sensor_note == why for o in out):
            warnings.append(f"case {name}: {why}; its targets are suspect")
    return out


def _case(name, members, **fields) -> Case:
    """The :class:`Case` of a group's runs: its gear, load and throttle, runs, median rate
    and duration, the first run's teeth, and ``fields``."""
    import numpy as np

    first = members[0][0]
    results = [r for _, r in members]
    return Case(
        name,
        first.gear,
        first.load,
        first.load_kg,
        first.throttle,
        runs=tuple(u.row.run for u, _ in members),
        rate_hz=float(np.median([r.rate_hz for r in results])),
        duration_s=float(np.median([r.duration_s for r in results])),
        teeth=results[0].teeth,
        **fields,
    )


def tip_in_case(name, members, settings, warnings) -> tuple[Case, list[Observation]] | None:
    """A tip-in case: the shuffle's frequency and damping ratio of its trustworthy estimates,
    the creep speed and pedal ramp it rang from; None (with a warning) without an estimate."""
    import numpy as np

    from .measurement import combine as add_sigma
    from .measurement import model_floor

    del settings  # a tip-in is not order-tracked
    rows = [u.row for u, _ in members]
    results = [r for _, r in members]
    source = f"tip-ins {', '.join(r.run for r in rows)}"
    good = [r.shuffle for r in results if r.shuffle is not None]
    if not good:
        warnings.append(f"case {name}: no trustworthy shuffle estimate; no shuffle target")
        return None
    observations = []
    for quantity, values, own in (
        ("frequency", [e.frequency_hz for e in good], [e.sigma_hz for e in good]),
        ("damping", [e.damping_ratio for e in good], [e.sigma_zeta for e in good]),
    ):
        mean = float(np.mean(values))
        spread = float(np.std(values, ddof=1)) / math.sqrt(len(values)) if len(values) > 1 else 0.0
        sigma, parts = add_sigma(
            {
                "estimator": float(np.mean(own)) / math.sqrt(len(good)),
                "repeats": spread,
                "model floor": model_floor(quantity, "shuffle", mean),
            }
        )
        observations.append(
            Observation(name, quantity, mean, sigma, "shuffle", source=source, sigma_parts=parts)
        )
    onset = _onset_of(rows)
    # the creep speed: the mean before the pedal rise (the run's first sample carries the
    # engine-order fluctuation), else the first sample
    starts = [r.start_rpm if math.isfinite(r.start_rpm) else 0.0 for r in rows]
    ramps = [r.ramp_s if math.isfinite(r.ramp_s) else 0.0 for r in rows]
    start = onset.get("onset_rpm") or float(np.median(starts))
    case = _case(
        name,
        members,
        rpm=start,
        start_rpm=start,
        end_rpm=0.0,
        kind="tip_in",
        ramp_s=onset.get("ramp_s") or float(np.median(ramps)),
        tracking=None,
    )
    return case, observations


def _order_observations(name, order, results, source, combine, warnings) -> list:
    """One case's observations of one engine order: the clutch mode's frequency (its critical
    speed as a derived target: one measurement) from the gearbox-input resonance, the peak
    amplitude per place; each sigma from the measurement plus the model floor
    (:mod:`calib.measurement`)."""
    observations = []
    tracked = [r.order_peaks(order) for r in results]
    step = results[0].rpm_step if results else TRACKING_RPM_STEP
    gbi = [t.get("gearbox_input") for t in tracked]
    gbi = [p for p in gbi if p is not None]
    if not gbi:
        present = any("gearbox_input" in r.channels for r in results)
        if present:
            warnings.append(
                f"case {name}: the gearbox_input order {order:g} maximum is not a resonance "
                "inside the run (at its edge, or no -3 dB point on both sides); no order "
                f"{order:g} clutch-mode target"
            )
        else:
            warnings.append(f"case {name}: no gearbox_input channel; no clutch-mode target")
    else:
        for quantity, key in (("frequency", "frequency_hz"), ("critical_speed", "critical_rpm")):
            mean = combine([getattr(p, key) for p in gbi], 0.0)
            if not mean:
                continue
            sigma, parts = _measured_sigma(quantity, "clutch", mean, gbi, order, step)
            observations.append(
                Observation(
                    name,
                    quantity,
                    mean[0],
                    sigma,
                    "clutch",
                    order=order,
                    source=source,
                    derived=quantity == "critical_speed",
                    sigma_parts=parts,
                )
            )
    for place in PLACES:
        found = [t[place] for t in tracked if place in t]
        mean = combine([p.amplitude_rpm for p in found], 0.0)
        if mean:
            sigma, parts = _measured_sigma("amplitude", "clutch", mean, found, order, step)
            observations.append(
                Observation(
                    name,
                    "amplitude",
                    mean[0],
                    sigma,
                    "clutch",
                    place,
                    order,
                    source,
                    sigma_parts=parts,
                )
            )
    return observations


def _measured_sigma(quantity, mode, mean, peaks, order, step) -> tuple[float, tuple]:
    """sigma and its parts of a resonance target: tracking resolution, the fit's jackknife
    scatter (the runs' mean over sqrt(n)), the repeats' scatter, the model floor."""
    from .measurement import combine as add
    from .measurement import model_floor, resonance_sigmas

    n = len(peaks)
    estimator = []
    for p in peaks:
        parts = resonance_sigmas(
            p.frequency_hz, p.amplitude_rpm, order, step, (p.sd_critical_rpm, p.sd_amplitude_rpm)
        )
        estimator.append(parts[quantity]["estimator"])
        resolution = parts[quantity]["resolution"]
    finite = [e for e in estimator if math.isfinite(e)]
    est = (sum(finite) / len(finite)) / math.sqrt(n) if finite else math.nan
    return add(
        {
            "resolution": resolution / math.sqrt(n),
            "estimator": est,
            "repeats": mean[1],
            "model floor": model_floor(quantity, mode, mean[0]),
        }
    )


def _onset_of(rows) -> dict:
    """Case fields of the pedal rise leading into a case's runs (``ingest.runs``): median onset
    speed, ramp and lead from the onset to the run's start; none if a run lacks them."""
    import numpy as np

    values = []
    for row in rows:
        onset, start, rpm, ramp = row.onset_s, row.start_s, row.onset_rpm, row.ramp_s
        # a tip-in run starts at the grid step before its onset: up to 0.1 s is the same event
        if not all(math.isfinite(v) for v in (onset, start, rpm, ramp)) or start < onset - 0.1:
            return {}
        values.append((rpm, ramp, max(start - onset, 0.0)))
    if not values:
        return {}
    rpm, ramp, lead = (float(np.median(v)) for v in zip(*values, strict=True))
    return {"onset_rpm": rpm, "ramp_s": ramp, "onset_lead_s": lead}
