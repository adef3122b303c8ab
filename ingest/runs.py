"""Acceleration runs: find them in a log and describe them (gear, load, throttle).

A run is a stretch where the engine accelerates with the pedal applied in one engaged gear. On a
common time grid (``grid_hz``) the reference speed (flywheel pickup, else CAN engine speed, SPN 190)
is smoothed; a sample is a candidate when

- the pedal (SPN 91) is at least ``pedal_min_pct`` (when the log has a pedal),
- no gear shift is in process: ETC1 SPN 574 not "shifting", and at least ``shift_guard_s`` away
  from a change of the current gear (ETC2 SPN 523),
- the clutch is closed: ETC1 driveline engaged (SPN 560) not "disengaged", CCVS1 clutch switch
  (SPN 598) not pressed, ETC1 percent clutch slip
  (SPN 522) at most ``clutch_slip_max_pct``, and the ratio of engine to gearbox-output speed steady
  within ``ratio_tolerance`` of its median over the candidate (when an output speed exists).

Within each candidate stretch the rises are kept: from a local minimum while the speed does not
fall more than ``drop_tolerance_rpm`` below its running maximum, ending at that maximum; their flat
ends (within ``plateau_fraction`` of the rise) are cut off; rises of at least ``min_duration_s``
and ``min_rise_rpm`` are runs. Decelerations, shifts and open clutch
are therefore excluded. Throttle: mean pedal ≥ ``wot_pct`` is WOT, else POT. Gear: ETC2 current
gear, else the engine/output speed ratio matched to the manifest's gear ratios. Load: the CVW gross
combination vehicle weight (SPN 1760) when present, else the manifest.

Tip-in tests are runs of their own (``kind`` ``tip_in``; run-ups have ``run_up``): the pedal
rises by at least ``tip_in_step_pct`` within ``tip_in_rise_s`` from a level it held for
``tip_in_quiet_s`` (within 2 %), and comes back to below half the step within ``tip_in_max_s``.
The run covers the pedal step's start to the release, named ``<prefix>_t01 …``; ``ramp_s`` is the
time the pedal takes to reach 90 % of its held value. The shuffle rings in that segment
(:mod:`ingest.shuffle`). Run-ups overlapping a tip-in are not run-ups.

A run-up's pedal history is kept, so that a prediction can repeat what the driver did before the
run (the turbocharger's charge at the run's start depends on it): ``onset_s`` is when the pedal
rise that leads into the run began, ``ramp_s`` how long that rise took, and ``onset_rpm`` the
reference speed just before it (the mean over the whole engine cycles of the 0.4 s before it, in
which every engine order cancels; in a log that starts with the rise, those after it). The pedal
is SPN 91, or a sampled ``pedal`` / ``throttle`` channel in % when the bus has none
(:func:`sampled_pedal`; the workbench's own simulated test logs). The rise is found on the
pedal's own samples, linearly interpolated: its 10 % and 90 % points between the level before
it (the lowest pedal within ``onset_look_back_s`` before the run) and the pedal held in the run
give
``ramp_s = (t90 − t10) / 0.8`` and ``onset_s = t10 − 0.1 ramp_s`` — the start and length of the
linear ramp through those points. A run whose pedal did not rise by ``onset_min_step_pct`` into
it (held from before, no pedal signal) has no onset (empty columns). Tip-ins get the same
three columns (their ``ramp_s`` then from the CAN samples, finer than the 50 Hz grid).
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import pairwise

import numpy as np
import pandas as pd

from .folder import RUNS_COLUMNS
from .samples import Samples, hold, sample_rate, series, spn_series
from .types import Run

# the longest run-detection grid (points): 5e7 at 50 Hz is 11.6 days of log, 400 MB of float64;
# a log whose time spans more (a clock jump to 1e9 s) is refused, naming its span
MAX_GRID_POINTS = 5e7


@dataclass
class RunCriteria:
    """Thresholds of run detection (see the module notes)."""

    pedal_min_pct: float = 5.0
    wot_pct: float = 90.0
    min_duration_s: float = 1.0
    min_rise_rpm: float = 100.0
    drop_tolerance_rpm: float = 40.0
    plateau_fraction: float = 0.03
    smoothing_s: float = 0.5
    shift_guard_s: float = 0.2
    clutch_slip_max_pct: float = 10.0
    ratio_tolerance: float = 0.05
    grid_hz: float = 50.0
    can_rate_hz: float = 100.0  # rate of run channels resampled from CAN
    tip_in_step_pct: float = 30.0
    tip_in_rise_s: float = 0.6
    tip_in_quiet_s: float = 0.3
    tip_in_max_s: float = 6.0
    onset_look_back_s: float = 5.0  # run-up: how far before its start the pedal rise is sought
    onset_min_step_pct: float = 20.0  # run-up: the least pedal rise that is an onset
    # a speed sampled slower than this (J1939's 100 Hz engine speed, 10 Hz output speed) holds
    # the torsional vibration aliased: through a resonance its swing looks like a dip, so a run
    # is split by such a speed's dip only when it lasts longer than dip_max_s (issue 24 item 6)
    low_rate_hz: float = 250.0
    dip_max_s: float = 3.0


def gear_shifts(signals: pd.DataFrame | None) -> pd.DataFrame:
    """Changes of the current gear (ETC2, SPN 523): ``time_s, from_gear, to_gear``.

    The shift time is the first frame reporting the new gear.
    """
    t, gear = spn_series(signals, 523)
    if len(t) < 2:
        return pd.DataFrame({"time_s": [], "from_gear": [], "to_gear": []})
    change = np.flatnonzero(np.diff(gear) != 0) + 1
    return pd.DataFrame(
        {
            "time_s": t[change],
            "from_gear": gear[change - 1].astype(int),
            "to_gear": gear[change].astype(int),
        }
    )


def _smooth(values: np.ndarray, samples: int) -> np.ndarray:
    if samples <= 1:
        return values
    kernel = np.ones(samples) / samples
    padded = np.pad(values, (samples // 2, samples - 1 - samples // 2), mode="edge")
    return np.convolve(padded, kernel, mode="valid")


def _rises(speed: np.ndarray, drop: float) -> list[tuple[int, int]]:
    """(start, end) index pairs of rises: from a minimum, while the speed stays within ``drop``
    of its running maximum; each ends at that maximum."""
    rises = []
    start = peak = 0
    for i in range(1, len(speed)):
        value = speed[i]
        if value >= speed[peak]:
            peak = i
        elif speed[peak] - value > drop:
            if peak > start:
                rises.append((start, peak))
            start = peak = i
        elif value < speed[start]:
            start = peak = i
    if peak > start:
        rises.append((start, peak))
    return rises


def _bridge_dips(keep: np.ndarray, samples: int) -> np.ndarray:
    """``keep`` with its runs of False of at most ``samples`` between two True ones set True."""
    out = keep.copy()
    for a, b in _stretches(~keep):
        if 0 < a and b < len(keep) and b - a <= samples:
            out[a:b] = True
    return out


def _rises_through_dips(speed: np.ndarray, drop: float, samples: int) -> list[tuple[int, int]]:
    """:func:`_rises`, with two rises joined when the speed between them fell for at most
    ``samples`` and the second starts no lower than ``drop`` below the first's end (the aliased
    swing of a low-rate speed through a resonance, not a new run)."""
    rises = _rises(speed, drop)
    joined: list[tuple[int, int]] = []
    for start, end in rises:
        if joined:
            s0, e0 = joined[-1]
            if start - e0 <= samples and speed[start] >= speed[e0] - 4 * drop:
                joined[-1] = (s0, end)
                continue
        joined.append((start, end))
    return joined


def _trim(speed: np.ndarray, start: int, end: int, fraction: float) -> tuple[int, int]:
    """Cut the flat ends of a rise: it starts where the speed last is within ``fraction`` of the
    rise above its minimum and ends where it first comes within that of its maximum."""
    low, high = speed[start], speed[end]
    margin = fraction * (high - low)
    segment = speed[start : end + 1]
    end = start + int(np.argmax(segment >= high - margin))
    segment = speed[start : end + 1]
    start = start + int(len(segment) - 1 - np.argmax(segment[::-1] <= low + margin))
    return start, end


def tip_in_events(grid: np.ndarray, pedal: np.ndarray, criteria: RunCriteria):
    """(start, ramp end, release) grid indices of the tip-ins in a pedal trace (module doc)."""
    p = np.nan_to_num(np.asarray(pedal, dtype=float), nan=0.0)
    step = grid[1] - grid[0] if len(grid) > 1 else 1.0
    quiet = max(1, round(criteria.tip_in_quiet_s / step))
    rise = max(1, round(criteria.tip_in_rise_s / step))
    longest = round(criteria.tip_in_max_s / step)
    events = []
    i = quiet
    n = len(p)
    while i < n - 1:
        before = p[i - quiet : i + 1]
        base = float(before.min())
        if before.max() - base > 2.0 or p[i + 1] - base <= 2.0:
            i += 1
            continue
        onset = i + 1  # the pedal leaves the level it held
        window = p[onset : onset + rise + 1]
        held = float(window.max())
        if held - base < criteria.tip_in_step_pct:
            i += 1
            continue
        level = base + 0.5 * (held - base)
        up = onset + int(np.argmax(window >= level))
        after = np.flatnonzero(p[up : up + longest + 1] < level)
        if not len(after):
            i = up  # the pedal stays: a run-up, not a tip-in
            while i < n and p[i] >= level:
                i += 1
            continue
        release = up + int(after[0])
        high = p[onset:release]
        target = base + 0.9 * (float(np.percentile(high, 90)) - base)
        ramp_end = onset + int(np.argmax(high >= target))
        if release - ramp_end > quiet:
            events.append((onset - 1, ramp_end, release))
        i = release + 1
    return events


def _crossing_time(t: np.ndarray, p: np.ndarray, level: float) -> float:
    """First time the samples ``p(t)`` reach ``level`` (linear between samples)."""
    up = np.flatnonzero(p >= level)
    if not len(up):
        return float("nan")
    j = int(up[0])
    if j == 0 or p[j] == p[j - 1]:
        return float(t[j])
    return float(t[j - 1] + (level - p[j - 1]) / (p[j] - p[j - 1]) * (t[j] - t[j - 1]))


@dataclass(frozen=True)
class PedalRise:
    """The pedal rise leading into a run (:func:`pedal_onset`): its onset and length [s], its
    start level and held level [%], and whether it starts at the log's first pedal sample (then
    nothing shows the pedal was steady before it)."""

    onset_s: float
    ramp_s: float
    base_pct: float
    held_pct: float
    at_log_start: bool = False


PEDAL_NOISE_PCT = 0.5  # a pedal sample this much above the next is still a rise (CAN resolution)


def pedal_onset(
    pedal_t: np.ndarray,
    pedal: np.ndarray,
    start_s: float,
    end_s: float,
    criteria: RunCriteria,
    earliest_s: float = -np.inf,
) -> PedalRise | None:
    """The pedal rise leading into the run ``start_s``–``end_s`` (module doc), or None.

    From the held stretch the run starts in (or the ramp's end inside the run) it walks back
    down the rise while the pedal does not increase going back, over at most
    ``onset_look_back_s`` and not before ``earliest_s`` (the end of the run before): an earlier
    tip-in or the pedal held before a shift is never taken for this run's rise.
    """
    t = np.asarray(pedal_t, dtype=float)
    p = np.asarray(pedal, dtype=float)
    ok = np.isfinite(t) & np.isfinite(p)
    t, p = t[ok], p[ok]
    inside = np.flatnonzero((t >= start_s) & (t <= end_s))
    if not len(inside):
        return None
    held = float(np.percentile(p[inside], 90))
    tol = max(1.0, 0.02 * held)
    lowest = int(np.searchsorted(t, max(start_s - criteria.onset_look_back_s, earliest_s)))
    j = int(inside[0])
    if p[j] >= held - tol:  # the pedal is held at the run's start: where did that begin?
        while j - 1 >= lowest and p[j - 1] >= held - tol:
            j -= 1
    else:  # the ramp ends inside the run
        later = inside[p[inside] >= held - tol]
        if not len(later):
            return None
        j = int(later[0])
    top = j
    while j - 1 >= lowest and p[j - 1] <= p[j] + PEDAL_NOISE_PCT:
        j -= 1
    base = float(np.min(p[j : top + 1]))
    if held - base < criteria.onset_min_step_pct or top - j < 1:
        return None
    rise_t, rise_p = t[j : top + 1], p[j : top + 1]
    t10 = _crossing_time(rise_t, rise_p, base + 0.1 * (held - base))
    t90 = _crossing_time(rise_t, rise_p, base + 0.9 * (held - base))
    if not (np.isfinite(t10) and np.isfinite(t90)) or t90 < t10:
        return None
    ramp = (t90 - t10) / 0.8
    onset = t10 - 0.1 * ramp
    if onset > end_s:
        return None
    return PedalRise(float(onset), float(ramp), base, held, at_log_start=j == 0)


PEDAL_CHANNELS = ("pedal", "accelerator_pedal", "pedal_position", "throttle")


def sampled_pedal(channels: dict, rate_hz: float = 100.0) -> tuple[np.ndarray, np.ndarray] | None:
    """(times, percent) of a log's sampled pedal channel — named one of ``PEDAL_CHANNELS`` (any
    case), in ``%`` (or without a unit) — at about ``rate_hz`` (block means; blocks with no
    finite sample are left out, never read as 0 %), or None."""
    for name in PEDAL_CHANNELS:
        channel = next(
            (
                c
                for key, c in channels.items()
                if key.lower() == name and (c.unit or "").strip() in ("%", "")
            ),
            None,
        )
        if channel is None or len(channel.data) < 2 or not channel.rate_hz > 0:
            continue
        data = np.asarray(channel.data, dtype=float)
        k = max(1, int(channel.rate_hz // rate_hz))
        n = len(data) // k
        if n < 2:
            continue
        blocks = data[: n * k].reshape(n, k)
        finite = np.isfinite(blocks)
        count = finite.sum(axis=1)
        keep = count > 0
        if np.count_nonzero(keep) < 2:
            continue
        values = np.where(finite, blocks, 0.0).sum(axis=1)[keep] / count[keep]
        times = channel.start_s + (np.arange(n)[keep] * k + 0.5 * (k - 1)) / channel.rate_hz
        return times, values
    return None


def _latest_before(ends: list[float], start: float) -> float:
    """The latest of ``ends`` before ``start`` (the run before this one), or −∞."""
    before = [e for e in ends if e < start]
    return max(before) if before else -np.inf


def _stretches(mask: np.ndarray) -> list[tuple[int, int]]:
    edges = np.flatnonzero(np.diff(np.concatenate(([0], mask.astype(np.int8), [0]))))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2], strict=True)]


@dataclass(frozen=True)
class LogFacts:
    """What the manifest says of one log, used where the log does not tell: the file's name, the
    prefix of its runs' names, gear, load and throttle, and the gear ratios (gear → overall ratio
    of engine to gearbox-output speed) that name the gear from the speed ratio when ETC2 is
    absent."""

    file: str = ""
    name_prefix: str = "run"
    gear: int | None = None
    load: str | None = None
    throttle: str | None = None
    gear_ratios: dict[int, float] | None = None


def find_runs(
    signals: pd.DataFrame | None = None,
    speeds: dict | None = None,
    facts: LogFacts | None = None,
    *,
    criteria: RunCriteria | None = None,
    pedal: tuple[np.ndarray, np.ndarray] | None = None,
    **fact_fields,
) -> list[Run]:
    """Acceleration runs of one log.

    Parameters
    ----------
    signals : decoded CAN signals (:func:`ingest.j1939.decode`), or None.
    speeds : shaft speeds by channel name, each with ``time_s``, ``speed_rpm`` and ``rate_hz``
        (e.g. :class:`ingest.speed.SpeedResult`), all on one rate; or None.
    facts : the manifest's :class:`LogFacts` of the log; or its fields as keywords
        (``file=…, name_prefix=…, gear=…``).
    criteria : the detection thresholds (:class:`RunCriteria`, default its defaults).
    pedal : (times, percent) of a pedal or throttle channel of the log
        (:func:`sampled_pedal`), used when the CAN bus carries no pedal (SPN 91).

    Returns runs named ``<name_prefix>_r01 …`` (tip-ins ``<name_prefix>_t01 …``) whose
    ``speeds_rpm`` hold every speed channel over the run (the CAN engine speed, resampled, when
    no flywheel pickup exists).
    """
    facts = facts or LogFacts(**fact_fields)
    criteria = criteria or RunCriteria()
    speeds = dict(speeds or {})
    engine = series(signals, 190)
    reference, ref = _reference(speeds, engine)
    if ref is None or len(ref) < 2:
        return []
    step = 1.0 / criteria.grid_hz
    span = float(ref.last_t - ref.first_t)
    if not np.isfinite(span) or span * criteria.grid_hz > MAX_GRID_POINTS:
        from .errors import IngestError

        raise IngestError(
            f"{facts.file or 'log'}: the reference speed {reference} spans {span:.4g} s "
            f"({ref.first_t:.6g} to {ref.last_t:.6g} s), beyond the "
            f"{MAX_GRID_POINTS / criteria.grid_hz / 86400:.3g} days run detection grids; a clock "
            "jump? cut the log where its time is continuous"
        )
    grid = np.arange(np.ceil(ref.first_t / step), np.floor(ref.last_t / step) + 1) * step
    if len(grid) < 3:
        return []
    speed = _smooth(ref.cell_mean(grid), round(criteria.smoothing_s / step))
    pedal_samples = series(signals, 91)
    if not len(pedal_samples) and pedal is not None and len(pedal[0]):
        pedal_samples = Samples(*(np.asarray(v, dtype=float) for v in pedal))
    pedal_grid = pedal_samples.hold(grid) if len(pedal_samples) else None
    candidate, gear_grid = _candidates(grid, signals, pedal_grid, criteria)
    ratio = _drive_ratio(grid, speed, signals, speeds, criteria)
    log = _LogContext(
        facts, speeds, reference, engine, pedal_grid, gear_grid, ratio, signals, criteria
    )
    tip_ins = tip_in_events(grid, pedal_grid, criteria) if pedal_grid is not None else []
    low_rate = _low_rate(ref, signals, speeds, criteria)
    runs = _run_ups(log, grid, speed, _gear_stretches(candidate, gear_grid), tip_ins, low_rate)
    for run in runs:
        _add_onset(run, pedal_samples, ref, criteria, run.metadata.pop("_earliest_s"))
    for number, (s0, ramp_end, release) in enumerate(tip_ins, start=1):
        run = log.run(number, grid, s0, release)
        run.name = f"{facts.name_prefix}_t{number:02d}"
        run.metadata["kind"] = "tip_in"
        run.metadata["ramp_s"] = float(grid[ramp_end] - grid[s0])
        ends = [float(grid[r]) for _, _, r in tip_ins] + [
            r.time_s[-1] for r in runs if r.metadata.get("kind") != "tip_in"
        ]
        earliest = _latest_before(ends, float(grid[s0]))
        _add_onset(run, pedal_samples, ref, criteria, earliest)  # finer than the grid
        runs.append(run)
    return runs


def _reference(speeds: dict, engine: Samples) -> tuple[str | None, Samples | None]:
    """The channel runs are found on: the flywheel pickup, else the CAN engine speed, else the
    first speed; with its finite samples."""
    if "flywheel" in speeds:
        reference = "flywheel"
    elif len(engine) >= 2:
        return "engine_speed", engine.finite()
    elif speeds:
        reference = next(iter(speeds))
    else:
        return None, None
    return reference, Samples(speeds[reference].time_s, speeds[reference].speed_rpm).finite()


def _candidates(grid, signals, pedal_grid, criteria: RunCriteria):
    """The grid samples that may belong to a run (pedal applied, no shift, clutch closed; module
    notes), and the current gear on the grid (None without ETC2)."""
    candidate = np.ones(len(grid), dtype=bool)
    if pedal_grid is not None:
        candidate &= np.nan_to_num(pedal_grid, nan=0.0) >= criteria.pedal_min_pct
    gear_t, gear_values = spn_series(signals, 523)
    gear_grid = hold(grid, gear_t, gear_values) if len(gear_t) else None
    for t_shift in gear_shifts(signals)["time_s"]:
        candidate &= np.abs(grid - t_shift) > criteria.shift_guard_s
    for spn, limit in ((574, 0.5), (598, 0.5), (522, criteria.clutch_slip_max_pct)):
        t, values = spn_series(signals, spn)
        if len(t):
            held = hold(grid, t, values)
            # SPN 574 / 598 are 2-bit states: 1 = shifting / clutch pressed
            candidate &= ~(np.nan_to_num(held, nan=0.0) > limit)
    t, engaged = spn_series(signals, 560)  # ETC1 driveline engaged: 0 = disengaged
    if len(t):
        candidate &= np.nan_to_num(hold(grid, t, engaged), nan=1.0) != 0
    return candidate, gear_grid


def _drive_ratio(grid, speed, signals, speeds: dict, criteria: RunCriteria):
    """Engine to gearbox-output speed on the grid (the output pickup, else CAN SPN 191), NaN
    where the output turns slower than 50 rpm or is not recorded; None without an output."""
    output = series(signals, 191)
    if "gearbox_output" in speeds:
        output = Samples(speeds["gearbox_output"].time_s, speeds["gearbox_output"].speed_rpm)
    if len(output) < 2:
        return None
    step = 1.0 / criteria.grid_hz
    output_grid = _smooth(output.cell_mean(grid), round(criteria.smoothing_s / step))
    output_grid[(grid < output.first_t) | (grid > output.last_t)] = np.nan
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.where(output_grid > 50.0, speed / output_grid, np.nan)


def _gear_stretches(candidate: np.ndarray, gear_grid) -> list[tuple[int, int]]:
    """The candidate stretches, split at gear changes as well."""
    if gear_grid is None:
        return _stretches(candidate)
    stretches = []
    for a, b in _stretches(candidate):
        change = np.flatnonzero(np.diff(gear_grid[a:b]) != 0) + a + 1
        stretches += list(pairwise([a, *change.tolist(), b]))
    return stretches


def _low_rate(ref, signals, speeds: dict, criteria: RunCriteria) -> tuple[bool, bool]:
    """Whether the drive ratio's output speed and the reference speed are sampled below
    ``criteria.low_rate_hz`` (their dips may be aliased vibration: ``RunCriteria.dip_max_s``)."""
    output = series(signals, 191)
    if "gearbox_output" in speeds:
        output = Samples(speeds["gearbox_output"].time_s, speeds["gearbox_output"].speed_rpm)
    slow_output = len(output) >= 2 and output.rate() < criteria.low_rate_hz
    return slow_output, ref.rate() < criteria.low_rate_hz


def _run_ups(log: _LogContext, grid, speed, stretches, tip_ins, low_rate) -> list[Run]:
    """The rises in the stretches that are run-ups (module notes), each with the time after
    which its pedal onset may lie (``metadata["_earliest_s"]``); ``low_rate`` (output,
    reference) from :func:`_low_rate`."""
    criteria = log.criteria
    low_rate_ratio, low_rate_reference = low_rate
    dip = round(criteria.dip_max_s * criteria.grid_hz)
    min_samples = round(criteria.min_duration_s / (1.0 / criteria.grid_hz))
    runs: list[Run] = []
    for a, b in stretches:
        if b - a < min_samples:
            continue
        keep = np.ones(b - a, dtype=bool)
        if log.ratio is not None:
            r = log.ratio[a:b]
            if np.isfinite(r).sum() > 3:
                keep = np.abs(r / np.nanmedian(r) - 1.0) <= criteria.ratio_tolerance
                if low_rate_ratio:
                    keep = _bridge_dips(keep, dip)
        for c, d in _stretches(keep):
            piece = speed[a + c : a + d]
            if low_rate_reference:
                found = _rises_through_dips(piece, criteria.drop_tolerance_rpm, dip)
            else:
                found = _rises(piece, criteria.drop_tolerance_rpm)
            for s, e in found:
                s, e = _trim(piece, s, e, criteria.plateau_fraction)
                i0, i1 = a + c + s, a + c + e
                if i1 - i0 < min_samples or speed[i1] - speed[i0] < criteria.min_rise_rpm:
                    continue
                if any(i0 <= r and s0 <= i1 for s0, _, r in tip_ins):
                    continue  # the rise of a tip-in: a tip-in run below
                runs.append(log.run(len(runs) + 1, grid, i0, i1))
                ends = [float(grid[r]) for _, _, r in tip_ins] + [r.time_s[-1] for r in runs[:-1]]
                runs[-1].metadata["_earliest_s"] = _latest_before(ends, float(grid[i0]))
    return runs


ONSET_SPEED_TOLERANCE = (20.0, 0.02)  # rpm, fraction: the speed may not fall more into a run
STEADY_START_RPM = 15.0  # a rise at the log's start: the speed's change over its first 0.8 s


def _add_onset(run: Run, pedal: Samples, ref: Samples, criteria, earliest_s) -> None:
    """The run's pedal onset, ramp and the speed before it (module doc), into its metadata;
    nothing when they would mislead: the speed fell between the onset and the run's start (the
    rise belongs to something else, e.g. a shift), or the log starts inside a rise that is
    already moving the engine (nothing shows the state before it)."""
    if not len(pedal) or not len(run.time_s):
        return
    start, end = float(run.time_s[0]), float(run.time_s[-1])
    # the pedal samples the rise is sought in: from onset_look_back_s before the run to its end
    pedal_t, pedal_pct = pedal.around(start - criteria.onset_look_back_s, end)
    found = pedal_onset(pedal_t, pedal_pct, start, end, criteria, earliest_s)
    if found is None:
        return
    onset = found.onset_s
    speed = _cycle_mean(ref, onset, -0.4)  # steady before the rise
    if speed is None:
        # a log that starts with the rise: the engine cycles after it, if the speed was steady
        begin = max(onset, float(ref.first_t))
        speed = _cycle_mean(ref, begin, 0.4)
        later = _cycle_mean(ref, begin + 0.4, 0.4)
        if speed is None or later is None or abs(later - speed) > STEADY_START_RPM:
            return
    start_rpm = float(run.metadata.get("start_rpm", np.nan))
    margin = max(ONSET_SPEED_TOLERANCE[0], ONSET_SPEED_TOLERANCE[1] * start_rpm)
    if np.isfinite(start_rpm) and speed > start_rpm + margin:
        return
    run.metadata["onset_s"] = onset
    run.metadata["ramp_s"] = found.ramp_s
    run.metadata["onset_rpm"] = speed


CYCLE_REVOLUTIONS = 2.0  # a four-stroke engine cycle: a mean over it holds no engine order


def _cycle_mean(speed: Samples, at: float, span_s: float) -> float | None:
    """Mean speed [rpm] over the whole engine cycles that fit in ``span_s`` from ``at`` (before
    it when ``span_s`` < 0): angle over time, so the engine orders (half orders included) cancel."""
    lo, hi = (at + span_s, at) if span_s < 0 else (at, at + span_s)
    tw, rpm = speed.within(lo, hi)
    if len(tw) < 16 or tw[-1] - tw[0] < 0.8 * abs(span_s):
        return None
    w = rpm / 60.0
    if span_s < 0:
        tw, w = tw[::-1], w[::-1]
    revs = np.concatenate(([0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.abs(np.diff(tw)))))
    cycles = np.floor(revs[-1] / CYCLE_REVOLUTIONS)
    if cycles < 1:
        return None
    target = cycles * CYCLE_REVOLUTIONS
    elapsed = float(np.interp(target, revs, np.abs(tw - tw[0])))
    return 60.0 * target / elapsed if elapsed > 0 else None


@dataclass
class _LogContext:
    """What every run of one log is cut from (``find_runs``): the speeds, the CAN series on the
    detection grid, the manifest's gear, load and throttle."""

    facts: LogFacts
    speeds: dict
    reference: str
    engine: Samples  # the CAN engine speed (SPN 190)
    pedal: np.ndarray | None
    gears: np.ndarray | None
    ratio: np.ndarray | None
    signals: pd.DataFrame | None
    criteria: RunCriteria

    def run(self, number: int, grid: np.ndarray, i0: int, i1: int) -> Run:
        """The run over grid samples ``i0 … i1``."""

        def part(values):
            return values[i0 : i1 + 1] if values is not None else None

        return _make_run(
            self, number, grid[i0], grid[i1], part(self.pedal), part(self.gears), part(self.ratio)
        )


def _message_rate(samples, start_s: float, end_s: float) -> float:
    """The rate [Hz] at which ``samples`` (a CAN signal) came over ``start_s … end_s`` (1 / the
    median interval, :func:`sample_rate`); over the whole log when the span holds fewer than
    two messages."""
    rate = sample_rate(samples.within(start_s, end_s)[0])
    return rate if rate > 0 else float(samples.rate())


def _make_run(log: _LogContext, number, start, end, pedal, gears, ratio) -> Run:
    facts = log.facts
    prefix, file, speeds, reference, engine = (
        facts.name_prefix,
        facts.file,
        log.speeds,
        log.reference,
        log.engine,
    )
    signals, criteria, gear_ratios = log.signals, log.criteria, facts.gear_ratios
    gear, load, throttle = facts.gear, facts.load, facts.throttle
    warnings: list[str] = []
    metadata: dict = {}
    channels: dict[str, np.ndarray] = {}
    if speeds:
        rate = float(next(iter(speeds.values())).rate_hz)
    else:
        rate = criteria.can_rate_hz
    i0, i1 = int(np.ceil(start * rate - 1e-9)), int(np.floor(end * rate + 1e-9))
    t = np.arange(i0, i1 + 1) / rate
    source_rates: dict[str, float] = {}
    for name, result in speeds.items():
        channels[name] = np.interp(t, result.time_s, result.speed_rpm, left=np.nan, right=np.nan)
        # a sampled rpm channel logged slower than the grid carries only its logger's rate
        own = getattr(result, "source_rate_hz", None)
        if own and own < rate * (1 - 1e-9):
            source_rates[name] = float(own)
    if reference == "engine_speed" and len(engine):
        channels["engine_speed"] = engine.interp(t)
        # the run's grid is `rate`, but the CAN signal carries only its own message rate
        # (EEC1 every 10 to 20 ms): tracking checks orders against this one
        source_rates["engine_speed"] = _message_rate(engine, float(t[0]), float(t[-1]))
    if source_rates:
        metadata["source_rate_hz"] = source_rates
    reference_speed = channels[reference]

    run_gear = gear
    if gears is not None and np.isfinite(gears).any():
        values, counts = np.unique(gears[np.isfinite(gears)], return_counts=True)
        run_gear = int(values[np.argmax(counts)])
    elif ratio is not None and np.isfinite(ratio).any():
        mean_ratio = float(np.nanmedian(ratio))
        metadata["engine_to_output_ratio"] = mean_ratio
        if gear_ratios:
            run_gear = int(min(gear_ratios, key=lambda g: abs(gear_ratios[g] - mean_ratio)))
    pedal_mean = (
        float(np.nanmean(pedal)) if pedal is not None and np.isfinite(pedal).any() else None
    )
    run_throttle = throttle
    if pedal_mean is not None:
        # WOT / POT by the pedal the driver holds (its 90th percentile), so that the tip-in ramp
        # at the start of a short run does not make a full-throttle run look partial
        held = float(np.nanpercentile(pedal, 90))
        metadata["pedal_held_pct"] = held
        run_throttle = "wot" if held >= criteria.wot_pct else "pot"
    load_kg = None
    weight_t, weight = spn_series(signals, 1760)
    if len(weight_t):
        inside = (weight_t >= start) & (weight_t <= end)
        load_kg = float(np.mean(weight[inside] if inside.any() else weight))
    run_load = f"{load_kg:.0f} kg" if load_kg is not None else load
    metadata["pedal_mean_pct"] = pedal_mean
    return Run(
        name=f"{prefix}_r{number:02d}",
        start_s=float(t[0]),
        rate_hz=rate,
        speeds_rpm=channels,
        reference=reference,
        gear=run_gear,
        load=run_load,
        load_kg=load_kg,
        throttle=run_throttle,
        source=file,
        metadata={
            **metadata,
            "end_s": float(t[-1]),
            "start_rpm": float(reference_speed[0]),
            "end_rpm": float(reference_speed[-1]),
        },
        warnings=warnings,
    )


def apply_overrides(runs: list[Run], overrides: dict[str, dict]) -> None:
    """Set gear / load / throttle of runs named in ``overrides`` (the manifest's ``[[runs]]``)."""
    for run in runs:
        values = overrides.get(run.name)
        if not values:
            continue
        if "gear" in values:
            run.gear = int(values["gear"])
        if "load" in values:
            run.load = str(values["load"])
        if "throttle" in values:
            run.throttle = str(values["throttle"]).lower()
        run.metadata["overridden"] = sorted(values)


def runs_table(runs: list[Run]) -> pd.DataFrame:
    """The runs table: ``run, file, start_s, end_s, gear, load, throttle, start_rpm, end_rpm,
    pedal_mean_pct, kind, ramp_s, onset_s, onset_rpm, pedal_held_pct`` (``pedal_held_pct``: the
    pedal the driver holds, its 90th percentile, which decides WOT/POT and gives a part-throttle
    run's throttle; ``kind`` run_up or tip_in; ``ramp_s`` the
    pedal rise of a tip-in, or the one leading into a run-up with its ``onset_s`` and the speed
    ``onset_rpm`` before it)."""
    rows = [
        {
            "run": run.name,
            "file": run.source,
            "start_s": run.start_s,
            "end_s": run.metadata.get("end_s", run.time_s[-1] if len(run.time_s) else run.start_s),
            "gear": run.gear,
            "load": run.load,
            "throttle": run.throttle,
            "start_rpm": run.metadata.get("start_rpm"),
            "end_rpm": run.metadata.get("end_rpm"),
            "pedal_mean_pct": run.metadata.get("pedal_mean_pct"),
            "kind": run.metadata.get("kind", "run_up"),
            "ramp_s": run.metadata.get("ramp_s"),
            "onset_s": run.metadata.get("onset_s"),
            "onset_rpm": run.metadata.get("onset_rpm"),
            "pedal_held_pct": run.metadata.get("pedal_held_pct"),
        }
        for run in runs
    ]
    table = pd.DataFrame(rows, columns=list(RUNS_COLUMNS))
    table["gear"] = table["gear"].astype("Int64")
    return table
