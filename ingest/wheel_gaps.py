"""The gap of a missing-tooth wheel (60−2, 36−1, 36−2 …), found phase-locked under vibration.

A wheel of ``teeth`` tooth positions with ``missing`` of them left out gives ``E = teeth −
missing`` edges per revolution, and once per revolution an interval of ``missing + 1`` pitches:
the gap, the wheel's angle reference. A fixed ratio to the neighbouring intervals does not find
it reliably on a shaft that vibrates: near a resonance the intervals next to the gap are 10-30 %
off their mean, and a ratio test then takes a gap and its neighbour for a dropout, or misses the
gap (issue 24: a 36−1 wheel on the gearbox input lost a third of its gaps through the 3rd-order
clutch resonance, and the bridged "dropouts" read +32 % on the resonance peak).

Here the gap is predicted instead:

1. **Lock**: the first three gap candidates ``E`` edges apart (fewer in a record too short),
   a candidate being an interval longer than ``sqrt(missing + 1)`` times the median of its six
   neighbours (the geometric middle between one pitch and the gap's ``missing + 1``).
2. **Track**: the next gap is expected ``E`` edges after the last one. Its interval is predicted
   from the last gap's interval times the speed trend (the last revolution's duration over the
   one before): the vibration of every engine order locked to the shaft's angle repeats at the
   same angle, so the prediction holds through a resonance where the neighbours do not. An
   interval is the gap when its ratio to the prediction is nearer 1 than ``1 / (missing + 1)``
   (in log). The expected position is tried first, then one and two edges either side (a
   dropout or an extra pulse in the revolution shifts the count: the revolution is flagged).
3. **Missed**: when no interval there is the gap, the revolution is flagged as *gap not found*
   (its tooth numbering is unknown) and tracking goes on from the expected position; it is never
   bridged as a dropout. The speed over a flagged revolution is not used (see
   :mod:`ingest.speed`), and the channel's diagnostics say how many revolutions had their gap.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

SEARCH = 2  # edges either side of the expected position where a shifted gap is looked for
LOCK_REVOLUTIONS = 3  # gap candidates E edges apart needed to lock


@dataclass
class WheelGaps:
    """Where a missing-tooth wheel's gaps are in a list of edges.

    ``found``: index ``i`` of each gap interval (between edge ``i`` and ``i + 1``), in order;
    ``missed``: ``(first edge, last edge)`` index spans of revolutions whose gap was not found;
    ``shifted``: edge index of the gaps found away from their expected position (dropouts or
    extra pulses in the revolution before); ``expected``: revolutions that should hold a gap.
    """

    found: list[int] = field(default_factory=list)
    missed: list[tuple[int, int]] = field(default_factory=list)
    shifted: list[int] = field(default_factory=list)
    expected: int = 0

    @property
    def found_fraction(self) -> float:
        return len(self.found) / self.expected if self.expected else 0.0


def _candidates(intervals: np.ndarray, missing: int) -> np.ndarray:
    """Intervals longer than sqrt(missing + 1) times the median of their six neighbours."""
    n = len(intervals)
    padded = np.pad(intervals, 3, mode="edge")
    neighbours = np.stack([padded[3 + k : 3 + k + n] for k in (-3, -2, -1, 1, 2, 3)])
    ratio = intervals / np.median(neighbours, axis=0)
    return np.flatnonzero(ratio > np.sqrt(missing + 1.0))


def _lock(intervals: np.ndarray, per_rev: int, missing: int) -> int | None:
    """Index of the first gap followed by gap candidates every ``per_rev`` edges."""
    found = _candidates(intervals, missing)
    marks = set(found.tolist())
    # three revolutions in a row; a record too short for that locks on fewer
    for revolutions in range(LOCK_REVOLUTIONS, 0, -1):
        for i in found:
            if all(int(i) + k * per_rev in marks for k in range(1, revolutions)):
                return int(i)
    return None


def _is_gap(interval: float, predicted: float, missing: int) -> bool:
    """The interval is nearer the predicted gap than one pitch (its 1 / (missing + 1)), in log."""
    return abs(np.log(interval / predicted)) < 0.5 * np.log(missing + 1.0)


def find_wheel_gaps(times: np.ndarray, teeth: int, missing: int) -> WheelGaps:
    """The gaps of a ``teeth``−``missing`` wheel in the edge times ``times`` [s] (module doc)."""
    intervals = np.diff(np.asarray(times, dtype=np.float64))
    per_rev = teeth - missing
    result = WheelGaps()
    first = _lock(intervals, per_rev, missing)
    if first is None:
        result.expected = max(1, int(len(intervals) // per_rev))
        result.missed.append((0, len(times) - 1))
        return result
    # backwards from the lock: the same test on the revolutions before it
    earlier = _track(intervals[::-1], len(intervals) - 1 - first, per_rev, missing)
    later = _track(intervals, first, per_rev, missing)
    last = len(intervals) - 1
    result.found = sorted({last - i for i in earlier.found} | set(later.found))
    result.shifted = sorted({last - i for i in earlier.shifted} | set(later.shifted))
    spans = [(last - b + 1, last - a + 1) for a, b in earlier.missed] + later.missed
    result.missed = sorted(spans)
    result.expected = len(result.found) + len(result.missed)
    return result


def _track(intervals: np.ndarray, start: int, per_rev: int, missing: int) -> WheelGaps:
    """Gaps from the locked gap ``start`` on, one revolution at a time (module doc, step 2)."""
    out = WheelGaps(found=[start])
    gap, reference = start, float(intervals[start])
    revolution = previous = None  # the last two revolutions' durations [s]
    n = len(intervals)
    while gap + per_rev - SEARCH < n:
        expected = gap + per_rev
        trend = revolution / previous if revolution and previous else 1.0
        predicted = reference * trend
        hit = None
        for offset in (0, *[s * d for d in range(1, SEARCH + 1) for s in (-1, 1)]):
            j = expected + offset
            if gap < j < n and _is_gap(float(intervals[j]), predicted, missing):
                hit = j
                break
        if hit is None:
            if expected >= n:
                break
            out.missed.append((gap + 1, min(expected + 1, n)))
            gap = expected  # dead reckoning; the reference gap stays the last one found
            revolution = previous = None
            continue
        if hit != expected:
            out.shifted.append(hit)
        duration = float(np.sum(intervals[gap:hit]))
        previous, revolution = revolution, duration
        out.found.append(hit)
        gap, reference = hit, float(intervals[hit])
    return out
