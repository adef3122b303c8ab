"""One signal's samples as run detection and order reach read them: from a decoded signals table
(one SPN, from the source address sending most), or from the streamed ingest's spilled series
(:mod:`ingest.spill`), with the same operations either way (:class:`Samples`).

Below :mod:`ingest.runs` and :mod:`ingest.orders`, which both read signals through it.
"""

from __future__ import annotations

import numpy as np
import pandas as pd


def sample_rate(times_s) -> float:
    """A channel's own rate from its time stamps: 1 / the median interval (CAN messages are
    sent periodically with jitter; the median ignores gaps)."""
    t = np.asarray(times_s, dtype=float)
    t = t[np.isfinite(t)]
    if len(t) < 2:
        return 0.0
    dt = np.diff(np.sort(t))
    dt = dt[dt > 0]
    return float(1.0 / np.median(dt)) if len(dt) else 0.0


def spn_series(signals: pd.DataFrame | None, spn: int) -> tuple[np.ndarray, np.ndarray]:
    """Times and values of one SPN from the source address sending the most valid values (on
    a tie the first to send). Selected with masks on the columns: no copies of the table."""
    if is_streamed(signals):  # streamed rows (ingest.pipeline): the series read back
        return signals.series(spn).arrays()
    if signals is None or len(signals) == 0:
        return np.empty(0), np.empty(0)
    keep = signals["spn"].to_numpy() == spn
    values = signals["value"].to_numpy()
    keep &= ~np.isnan(values)
    if not keep.any():
        return np.empty(0), np.empty(0)
    sources = signals["source_address"].to_numpy()[keep]
    found, first, counts = np.unique(sources, return_index=True, return_counts=True)
    best = np.flatnonzero(counts == counts.max())
    source = found[best[np.argmin(first[best])]]
    index = np.flatnonzero(keep)
    if len(found) > 1:
        index = index[sources == source]
    times = signals["time_s"].to_numpy()[index].astype(float, copy=False)
    return times, values[index].astype(float, copy=False)


def hold(t_grid: np.ndarray, t: np.ndarray, values: np.ndarray) -> np.ndarray:
    """Sample-and-hold of a CAN signal on the grid (NaN before its first value)."""
    index = np.searchsorted(t, t_grid, side="right") - 1
    out = np.where(index >= 0, values[np.clip(index, 0, None)], np.nan)
    return out


def trapezoid_areas(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """The running trapezoid integral of ``x(t)`` from ``t[0]`` (0 there), summed in place: the
    same operations in the same order as ``cumsum(0.5 * (x[1:] + x[:-1]) * diff(t))``, without
    its temporaries."""
    area = np.empty(len(t))
    area[0] = 0.0
    tail = area[1:]
    np.add(x[1:], x[:-1], out=tail)
    tail *= 0.5
    tail *= np.diff(t)
    np.cumsum(tail, out=tail)
    return area


def cell_mean(grid: np.ndarray, t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Mean of ``x(t)`` over each grid cell (width = grid step), not a point sample: the grid
    (50 Hz) is far below the engine orders in a fast-sampled speed, which a point sample would
    alias to slow errors (the 3rd order at 1000 rpm is exactly 50 Hz)."""
    if len(t) < 2 or len(grid) < 2:
        return np.interp(grid, t, x)
    if np.any(t[1:] < t[:-1]):
        order = np.argsort(t)
        t, x = t[order], x[order]
    area = trapezoid_areas(t, x)
    half = 0.5 * (grid[1] - grid[0])
    lo = np.clip(grid - half, t[0], t[-1])
    hi = np.clip(grid + half, t[0], t[-1])
    width = hi - lo
    mean = (np.interp(hi, t, area) - np.interp(lo, t, area)) / np.where(width > 0, width, 1.0)
    return np.where(width > 0, mean, np.interp(grid, t, x))


class Samples:
    """One signal's samples in memory, times ``t`` (ascending) and values ``v``, with the few
    operations run detection reads them by (:func:`find_runs`). The streamed CAN ingest gives an
    object with the same operations that reads its series from disk window by window
    (``ingest.pipeline``); each must return what these return."""

    def __init__(self, t: np.ndarray, v: np.ndarray) -> None:
        self.t, self.v = t, v

    def __len__(self) -> int:
        return len(self.t)

    @property
    def first_t(self):
        return self.t[0]

    @property
    def last_t(self):
        return self.t[-1]

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        """Every sample (times, values)."""
        return self.t, self.v

    def finite(self) -> Samples:
        """The samples with a finite value."""
        valid = np.isfinite(self.v)
        return Samples(self.t[valid], self.v[valid])

    def cell_mean(self, grid: np.ndarray) -> np.ndarray:
        """:func:`_cell_mean` of the samples on ``grid``."""
        return cell_mean(grid, self.t, self.v)

    def hold(self, grid: np.ndarray) -> np.ndarray:
        """:func:`_hold` of the samples on ``grid``."""
        return hold(grid, self.t, self.v)

    def within(self, lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
        """The samples with ``lo <= t <= hi``."""
        inside = (self.t >= lo) & (self.t <= hi)
        return self.t[inside], self.v[inside]

    def around(self, lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
        """At least the samples within ``lo … hi`` and the nearest one outside on each side:
        what a reader of that span (interpolation, :func:`pedal_onset`) needs. Here: all."""
        return self.t, self.v

    def interp(self, x: np.ndarray) -> np.ndarray:
        """``np.interp(x, t, v)``."""
        return np.interp(x, self.t, self.v)

    def any_finite(self) -> bool:
        return bool(np.isfinite(self.v).any())

    def nanmax(self) -> float:
        return float(np.nanmax(self.v))

    def nanmean(self) -> float:
        return float(np.nanmean(self.v))

    def rate(self) -> float:
        """:func:`sample_rate` of the times."""
        return sample_rate(self.t)


def is_streamed(signals) -> bool:
    """The streamed CAN ingest's run-detection rows (``ingest.pipeline._RunSignals``), not a
    decoded table."""
    return not isinstance(signals, pd.DataFrame) and callable(getattr(signals, "series", None))


def series(signals, spn: int):
    """One SPN's :class:`Samples` (see :func:`_spn_series`), or the streamed ingest's series."""
    if is_streamed(signals):
        return signals.series(spn)
    return Samples(*spn_series(signals, spn))
