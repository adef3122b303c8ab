"""Edge repair: missing pulses (dropouts), extra pulses (noise) and distorted pulses.

Each interval is compared with the running median of its neighbours. A run of irregular
intervals that together make M tooth pitches is given M - 1 inner edges, placed by the teeth's
pitch: an interval of about m + 1 pitches hides m missing pulses (dropouts), short intervals that
only together make one pitch hold extra pulses (noise spikes), and a pulse distorted in time is
re-timed. A gap of more than ``max_fill`` missing pulses is a signal loss. A missing-tooth
wheel's gaps are found before this (:mod:`ingest.wheel_gaps`), so they are never taken for
dropouts.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field

import numpy as np

from .errors import IngestError
from .lazy_jit import compiled as _kernel
from .speed_kernels import median_abs_deviation

MEDIAN_BLOCK = 65_536  # intervals per block of the numpy running median (its windows copied)


def _sliding_median(padded, size, out):
    """``out[i]``: the element of rank ``size // 2`` of ``padded[i : i + size]`` (no NaN), a
    sorted window slid one value at a time: the leaving value found and the entering one
    shifted into place (``size`` steps at most per output)."""
    half = size // 2
    window = np.sort(padded[:size])
    n = out.shape[0]
    for i in range(n):
        out[i] = window[half]
        if i + 1 == n:
            break
        old, new = padded[i], padded[i + size]
        j = 0
        while window[j] != old:
            j += 1
        if new > old:
            while j + 1 < size and window[j + 1] < new:
                window[j] = window[j + 1]
                j += 1
        else:
            while j > 0 and window[j - 1] > new:
                window[j] = window[j - 1]
                j -= 1
        window[j] = new


def _median9(padded, out):
    """``out[i]``: the median of ``padded[i : i + 9]`` (no NaN), by Paeth's median-of-nine
    network (19 exchanges, 30 selects without a branch; the outputs are independent, so the
    loop runs in vector registers): 0.04 ms for 30 000 intervals where the sliding window took
    0.9 ms (two missed predictions per step on noisy intervals)."""
    for i in range(out.shape[0]):
        p0, p1, p2 = padded[i], padded[i + 1], padded[i + 2]
        p3, p4, p5 = padded[i + 3], padded[i + 4], padded[i + 5]
        p6, p7, p8 = padded[i + 6], padded[i + 7], padded[i + 8]
        p1, p2 = min(p1, p2), max(p1, p2)  # each triple sorted
        p4, p5 = min(p4, p5), max(p4, p5)
        p7, p8 = min(p7, p8), max(p7, p8)
        p0, p1 = min(p0, p1), max(p0, p1)
        p3, p4 = min(p3, p4), max(p3, p4)
        p6, p7 = min(p6, p7), max(p6, p7)
        p1, p2 = min(p1, p2), max(p1, p2)
        p4, p5 = min(p4, p5), max(p4, p5)
        p7, p8 = min(p7, p8), max(p7, p8)
        p3 = max(p0, p3)  # the network's other exchanges, the halves it uses kept
        p5 = min(p5, p8)
        p4, p7 = min(p4, p7), max(p4, p7)
        p6 = max(p3, p6)
        p4 = max(p1, p4)
        p2 = min(p2, p5)
        p4 = min(p4, p7)
        p4, p2 = min(p4, p2), max(p4, p2)
        p4 = max(p6, p4)
        out[i] = min(p4, p2)


def _numba_loaded() -> bool:
    return "numba" in sys.modules


def _running_median(values: np.ndarray, size: int) -> np.ndarray:
    """The running median of ``size`` neighbours, as ``scipy.ndimage.median_filter(values,
    size=size, mode="nearest")`` gives it: the element of rank ``size // 2`` of the window
    ``values[i - size // 2 : i - size // 2 + size]``, the ends repeated beyond the edges.

    Both ways here pick that same element (a median of an odd window is one of its values, an
    even one the upper middle, as scipy's rank), so the repair decides exactly as before,
    without scipy.ndimage's import (0.1-0.9 s and 6-20 MB of a fresh ingest, issue 29;
    ``tests/ingest/test_running_median.py`` compares them with scipy). When numba is loaded
    already (a pulse signal's edges loaded it) a compiled median-of-nine network for the default
    window (:func:`_median9`), a compiled sliding window for others (:func:`_sliding_median`,
    0.9 ms for 30 000 noisy intervals); otherwise numpy sorts each window, a block of
    :data:`MEDIAN_BLOCK` at a time (memory stays bounded on an hour's edges; 2 ms), and numba is
    not imported for it. A NaN interval (never one of sorted edge times) is left to scipy, whose
    order of NaNs neither way follows.
    """
    size = min(size, len(values) - (1 - len(values) % 2))
    if size < 3:
        return np.full(len(values), np.median(values))
    values = np.asarray(values)
    if np.isnan(values).any():
        from scipy.ndimage import median_filter

        return median_filter(values, size=size, mode="nearest")
    half = size // 2
    padded = np.concatenate(
        (np.full(half, values[0]), values, np.full(size - 1 - half, values[-1]))
    )
    out = np.empty(len(values), dtype=values.dtype)
    if _numba_loaded() and values.dtype == np.float64:
        if size == 9:  # the default window
            _kernel(_median9)(padded, out)
        else:
            _kernel(_sliding_median)(padded, size, out)
        return out
    for first in range(0, len(values), MEDIAN_BLOCK):
        last = min(first + MEDIAN_BLOCK, len(values))
        windows = np.lib.stride_tricks.sliding_window_view(padded[first : last + size - 1], size)
        out[first:last] = np.sort(windows, axis=1)[:, half]
    return out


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
        spread = 1.4826 * median_abs_deviation(q, 1.0)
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


RESPACE_DEGREE = 5  # of the angle → time polynomial across a span (see _respace)


def _respace(times: np.ndarray, spans: list[tuple[int, int]], spacing: np.ndarray) -> None:
    """Place inserted edges by the teeth's pitch and the speed's trend (in place).

    The time of an edge is a smooth function of the shaft angle: a quintic in angle fitted to
    the three real edges either side of a span and its two ends (by their pitches, least
    squares over eight edges) gives the inserted edges, so the speed keeps its slope across a
    missing-tooth gap or a dropout instead of standing still (constant speed over the span,
    -0.3 % at each end of a 60-2 gap at 300 rpm/s), and keeps the vibration inside it: a cubic
    over the same eight edges (80° on a 36-tooth wheel) flattened a 3rd order, whose cycle is
    120° there, and cost a 36-1 gearbox-input wheel 0.8 % of its 3rd-order resonance peak in a
    10th-gear WOT run-up, the quintic 0.24 % (0.08 % of which a wheel without a gap has too;
    ``tests/ingest/test_wheels_simulated.py``, ``benchmarks/wheels.py``). Without enough
    neighbours, the edges divide the span by pitch, evenly in time.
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
            coef = np.polyfit(x / scale, y, min(RESPACE_DEGREE, len(known) - 1))
            placed = times[first] + np.polyval(coef, inner_angle / scale)
            if np.all(np.diff(np.concatenate(([times[first]], placed, [times[idx[-1]]]))) > 0):
                times[first + 1 : first + pitches] = placed
                continue
        fraction = inner_angle / pitch.sum()
        t0, t1 = times[first], times[first + pitches]
        times[first + 1 : first + pitches] = t0 + (t1 - t0) * fraction


def _sorted_edges(edge_times_s: np.ndarray, warnings: list[str]) -> np.ndarray:
    """The edge times as floats, sorted and without duplicates (a warning when they were not)."""
    times = np.asarray(edge_times_s, dtype=np.float64)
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
    return times


def _repair_warnings(repair, tolerance: float, warnings: list[str]) -> None:
    """One warning per kind of repair made to the edges (first time named)."""
    dropouts, extras = repair.dropouts, repair.extras
    if len(dropouts):
        warnings.append(
            f"{len(dropouts)} missing pulses (dropouts) bridged, first at {dropouts[0]:.6f} s"
        )
    if len(extras):
        warnings.append(f"{len(extras)} extra pulses (noise) removed, first at {extras[0]:.6f} s")
    if repair.retimed:
        warnings.append(
            f"{len(repair.retimed)} distorted pulses re-timed, first at {repair.retimed[0]:.6f} s"
        )
    if repair.unresolved:
        warnings.append(
            f"{len(repair.unresolved)} irregular tooth intervals (more than {tolerance:.0%} off "
            f"the running median) left as measured, first at {repair.unresolved[0]:.6f} s"
        )
    for gap in repair.gaps:
        warnings.append(f"signal loss from {gap[0]:.6f} s to {gap[1]:.6f} s: speed is NaN there")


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
