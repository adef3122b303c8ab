"""The streamed ingest's run-detection rows: what of each SPN is kept, and the spill store.

A log's CAN rows that run detection reads are kept per SPN (:class:`Series`, :class:`RunRows`);
the fast-growing ones are spilled to temporary files in the output folder (:class:`Spill`) and read
back block by block with the operations of :class:`ingest.samples.Samples`
(:class:`SpilledSamples`), bit for bit, so that memory grows slower than the log.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

# How run detection (ingest.runs) reads each SPN decides what of it is kept, so that what stays in
# memory grows slower than the log (issue 15) while detection reads exactly what it would read
# from every decoded row:
# - STATE_SPNS are only held on the detection grid (samples.hold: the last value at or before each
#   grid time) and, the gear, read for its changes (runs.gear_shifts: the first frame reporting a
#   new gear). The first sample of each stretch of equal values (and the last sample) give both
#   exactly.
# - SAMPLED_SPNS are read sample by sample (the speeds' cell and engine-cycle means and run
#   channels, the pedal's percentiles and 10 %/90 % crossings in runs.pedal_onset, the weight's
#   mean): every sample is kept, its value as float32 where that is exact.
# Each SPN is kept from the one source address samples.spn_series reads it from (the one sending
# the most values; the first to send, of equal counts); the others' rows are dropped.
STATE_SPNS = (523, 574, 598, 522, 560)
SAMPLED_SPNS = (190, 91, 191, 1760)
RUN_SPNS = (*SAMPLED_SPNS, *STATE_SPNS)
# Of the sampled SPNs, the speeds and the pedal grow with the log (100 Hz each on a truck's bus):
# when an output folder is given they are spilled, sample by sample, to temporary files in it and
# read back the way run detection reads them (ingest.samples.Samples): block by block onto the
# detection grid, and in windows around the runs. The weight (SPN 1760, sent once a second or
# less, its whole-series mean read) stays in memory.
SPILLED_SPNS = (190, 91, 191)
SPILL_BLOCK = 65_536  # samples per block of a spilled series: its index entry, its read
GRID_SLICE = 16_384  # detection-grid cells computed at a time from a spilled series


class Spill:
    """One spilled series: times and values (float64) appended to two temporary files of the
    output folder (``torsion.fileio`` temporaries of ``signals.parquet``: a crashed ingest's are
    removed by the next), in time order, indexed by blocks of :data:`SPILL_BLOCK` samples."""

    def __init__(self, folder: Path) -> None:
        from torsion.fileio import temp_name, will_write

        target = folder / "signals.parquet"
        will_write(target)
        self.paths = (temp_name(target), temp_name(target))
        self.handles: list | None = []
        try:
            for path in self.paths:
                self.handles.append(open(path, "xb"))  # closed in finish() / remove()
        except BaseException:
            self.remove()
            raise
        self.size = 0
        self.block_start: list[int] = []  # index of each block's first sample
        self.block_last: list[float] = []  # time of each block's last sample
        self.first_t = self.last_t = None
        self.finite = True

    def append(self, t: np.ndarray, v: np.ndarray) -> None:
        t = np.ascontiguousarray(t, dtype=np.float64)
        v = np.ascontiguousarray(v, dtype=np.float64)
        self.handles[0].write(memoryview(t).cast("B"))
        self.handles[1].write(memoryview(v).cast("B"))
        for a in range(0, len(t), SPILL_BLOCK):
            self.block_start.append(self.size + a)
            self.block_last.append(float(t[min(a + SPILL_BLOCK, len(t)) - 1]))
        if self.first_t is None:
            self.first_t = t[0]
        self.last_t = t[-1]
        self.finite = self.finite and bool(np.isfinite(v).all())
        self.size += len(t)

    def finish(self) -> None:
        """No more samples: the files closed (flushed) for reading."""
        for handle in self.handles or []:
            handle.close()
        self.handles = None

    def read(self, a: int, b: int) -> tuple[np.ndarray, np.ndarray]:
        """Samples ``a`` to ``b`` (exclusive): (times, values)."""
        count = max(0, b - a)
        return tuple(
            np.fromfile(path, dtype=np.float64, count=count, offset=8 * a) if count else np.empty(0)
            for path in self.paths
        )

    def read_times(self, a: int, b: int) -> np.ndarray:
        return np.fromfile(self.paths[0], dtype=np.float64, count=b - a, offset=8 * a)

    def remove(self) -> None:
        import contextlib

        for handle in self.handles or []:
            with contextlib.suppress(OSError):
                handle.close()
        self.handles = None
        for path in self.paths:
            with contextlib.suppress(OSError):
                path.unlink()


class _Cursor:
    """A spilled series read forward, a block at a time, with the cumulative trapezoid area of
    ``samples.cell_mean`` carried across blocks (the same operations in the same order as the whole
    series' ``cumsum``: bit for bit the same sums)."""

    def __init__(self, spill: Spill, area: bool) -> None:
        self.spill, self.area = spill, area
        self.read_to = 0  # samples read
        self.base = 0  # index of the buffer's first sample
        self.t = self.x = self.a = np.empty(0)

    def _extend(self) -> None:
        a = self.read_to
        b = min(a + SPILL_BLOCK, self.spill.size)
        t, x = self.spill.read(a, b)
        if self.area:
            if a == 0:
                from .samples import trapezoid_areas

                area = trapezoid_areas(t, x)
            else:  # continued from the buffer's last sample (always kept)
                te = np.concatenate((self.t[-1:], t))
                xe = np.concatenate((self.x[-1:], x))
                sums = np.empty(len(te))
                sums[0] = self.a[-1]
                tail = sums[1:]
                np.add(xe[1:], xe[:-1], out=tail)
                tail *= 0.5
                tail *= np.diff(te)
                np.cumsum(sums, out=sums)
                area = sums[1:]
            self.a = np.concatenate((self.a, area))
        self.t = np.concatenate((self.t, t))
        self.x = np.concatenate((self.x, x))
        self.read_to = b

    def window(self, lo: float, hi: float):
        """(times, values, areas) of the samples from the last at or before ``lo`` (the first
        when ``lo`` is at or before it) to the first after ``hi`` (the last when none is): an
        interpolation at any point of ``lo … hi`` on them equals one on the whole series. ``lo``
        must not decrease from one call to the next."""
        n = self.spill.size
        while self.read_to < n and (not len(self.t) or self.t[-1] <= hi):
            self._extend()
        if lo <= self.spill.first_t:
            i = 0
        else:
            i = int(np.searchsorted(self.t, lo, side="right")) - 1
        k = int(np.searchsorted(self.t, hi, side="right"))
        j = min(k, len(self.t) - 1) + 1
        out = (self.t[i:j], self.x[i:j], self.a[i:j] if self.area else None)
        self.t, self.x = self.t[i:], self.x[i:]
        if self.area:
            self.a = self.a[i:]
        self.base += i
        return out


class SpilledSamples:
    """A spilled series with the operations of ``ingest.samples.Samples`` (the same results, bit for
    bit), reading only what each needs: the grid quantities block by block, the windows by their
    blocks."""

    def __init__(self, spill: Spill) -> None:
        self.spill = spill

    def __len__(self) -> int:
        return self.spill.size

    @property
    def first_t(self):
        return self.spill.first_t

    @property
    def last_t(self):
        return self.spill.last_t

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return self.spill.read(0, self.spill.size)

    def finite(self):
        from .samples import Samples

        return self if self.spill.finite else Samples(*self.arrays()).finite()

    def _locate(self, x: float, side: str) -> int:
        """``np.searchsorted`` of ``x`` in the whole series' times (one block read)."""
        spill = self.spill
        block = int(np.searchsorted(spill.block_last, x, side=side))
        if block == len(spill.block_last):
            return spill.size
        a = spill.block_start[block]
        b = spill.block_start[block + 1] if block + 1 < len(spill.block_start) else spill.size
        return a + int(np.searchsorted(spill.read_times(a, b), x, side=side))

    def within(self, lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
        return self.spill.read(self._locate(lo, "left"), self._locate(hi, "right"))

    def around(self, lo: float, hi: float) -> tuple[np.ndarray, np.ndarray]:
        a = max(0, self._locate(lo, "left") - 1)
        b = min(self.spill.size, self._locate(hi, "right") + 1)
        return self.spill.read(a, b)

    def interp(self, x: np.ndarray) -> np.ndarray:
        if not len(x):
            return np.empty(0)
        return np.interp(x, *self.around(float(np.min(x)), float(np.max(x))))

    def _blocks(self):
        for a in range(0, self.spill.size, SPILL_BLOCK):
            yield self.spill.read(a, min(a + SPILL_BLOCK, self.spill.size))

    def any_finite(self) -> bool:
        return self.spill.size > 0 and (self.spill.finite or self.finite().any_finite())

    def nanmax(self) -> float:
        if not self.spill.finite:
            return self.finite().nanmax()
        return float(max(np.max(v) for _, v in self._blocks()))

    def nanmean(self) -> float:
        """``np.nanmean`` of the values: their sum in numpy's pairwise order (the halves it
        splits an array into, down to blocks it sums itself), so the same to the last bit."""
        if not self.spill.finite:
            return self.finite().nanmean()
        spill = self.spill

        def pairwise_sum(a: int, b: int) -> float:
            if b - a <= max(SPILL_BLOCK, 128):  # numpy sums up to 128 values unsplit
                return np.add.reduce(spill.read(a, b)[1])
            half = (b - a) // 2
            half -= half % 8  # numpy's pairwise_sum splits at a multiple of 8
            return pairwise_sum(a, a + half) + pairwise_sum(a + half, b)

        return float(pairwise_sum(0, spill.size) / spill.size)

    def rate(self) -> float:
        """``ingest.samples.sample_rate`` of the times (1 / the median positive interval), from
        the distinct intervals and their counts."""
        values, counts = np.empty(0), np.empty(0, dtype=np.int64)
        previous = np.empty(0)
        for a in range(0, self.spill.size, SPILL_BLOCK):
            t = self.spill.read_times(a, min(a + SPILL_BLOCK, self.spill.size))
            dt = np.diff(np.concatenate((previous, t)))
            previous = t[-1:]
            found, number = np.unique(dt[dt > 0], return_counts=True)
            merged, where = np.unique(np.concatenate((values, found)), return_inverse=True)
            counts = np.bincount(where, weights=np.concatenate((counts, number))).astype(np.int64)
            values = merged
        total = int(counts.sum())
        if not total:
            return 0.0
        ends = np.cumsum(counts)
        middle = [total // 2] if total % 2 else [total // 2 - 1, total // 2]
        median = np.mean(values[np.searchsorted(ends, middle, side="right")])
        return float(1.0 / median)

    def cell_mean(self, grid: np.ndarray) -> np.ndarray:
        """``samples.cell_mean`` (see there), a :data:`GRID_SLICE` of cells at a time."""
        if self.spill.size < 2 or len(grid) < 2:
            return np.interp(grid, *self.arrays())
        t0, tn = self.spill.first_t, self.spill.last_t
        half = 0.5 * (grid[1] - grid[0])
        out = np.empty(len(grid))
        cursor = _Cursor(self.spill, area=True)
        for first in range(0, len(grid), GRID_SLICE):
            cells = grid[first : first + GRID_SLICE]
            lo = np.clip(cells - half, t0, tn)
            hi = np.clip(cells + half, t0, tn)
            t, x, area = cursor.window(lo[0], hi[-1])
            width = hi - lo
            mean = (np.interp(hi, t, area) - np.interp(lo, t, area)) / np.where(
                width > 0, width, 1.0
            )
            out[first : first + len(cells)] = np.where(width > 0, mean, np.interp(cells, t, x))
        return out

    def hold(self, grid: np.ndarray) -> np.ndarray:
        """``samples.hold`` (see there), a :data:`GRID_SLICE` of cells at a time."""
        out = np.empty(len(grid))
        if not self.spill.size:
            out[:] = np.nan
            return out
        cursor = _Cursor(self.spill, area=False)
        for first in range(0, len(grid), GRID_SLICE):
            cells = grid[first : first + GRID_SLICE]
            t, values, _ = cursor.window(cells[0], cells[-1])
            index = np.searchsorted(t, cells, side="right") - 1
            out[first : first + len(cells)] = np.where(
                index >= 0, values[np.clip(index, 0, None)], np.nan
            )
        return out


def compact(values: np.ndarray) -> np.ndarray:
    """``values`` as float32 where that holds every one exactly (J1939 scales such as 0.125
    rpm/bit), else as they are."""
    narrow = values.astype(np.float32)
    return narrow if np.array_equal(narrow, values) else values


class Series:
    """One SPN from one source address, reduced as it arrives (see :data:`STATE_SPNS`).

    Chunks come time-sorted but may overlap in time where frames are out of order across a chunk
    boundary, so the rows from the newest chunk's first time on stay raw (``tail``): a later chunk
    can still sort among them. Rows before it are final: reduced and kept as pieces.
    """

    def __init__(self, spn: int, spill: Spill | None = None) -> None:
        self.spn = spn
        self.spill = spill  # the final rows go to disk (SPILLED_SPNS with an output folder)
        self._samples = None
        self.changes_only = spn in STATE_SPNS
        self.count = 0  # values received (what samples.spn_series counts)
        self.first: tuple = (np.inf,)  # (time, chunk, row) of the first value: breaks equal counts
        self.times: list[np.ndarray] = []
        self.values: list[np.ndarray] = []
        self.tail_t = np.empty(0)
        self.tail_v = np.empty(0)
        self.final_until = -np.inf  # the latest time among the final rows
        self.last_value = np.nan  # of the final rows: where the next change is
        self.late = 0  # rows that sort before final rows (out of order by more than a chunk)
        self.late_at = np.nan

    def add(self, t: np.ndarray, v: np.ndarray, first: tuple) -> None:
        self.count += len(t)
        self.first = min(self.first, first)
        if t[0] < self.final_until:
            self.late += int(np.count_nonzero(t < self.final_until))
            self.late_at = float(t[0]) if np.isnan(self.late_at) else self.late_at
        newest = float(t[0])
        if len(self.tail_t):
            t, v = np.concatenate([self.tail_t, t]), np.concatenate([self.tail_v, v])
            if np.any(np.diff(t) < 0):
                order = np.argsort(t, kind="stable")
                t, v = t[order], v[order]
        split = int(np.searchsorted(t, newest, side="left"))
        self._final(t[:split], v[:split])
        self.tail_t, self.tail_v = t[split:], v[split:]

    def _final(self, t: np.ndarray, v: np.ndarray) -> None:
        if not len(t):
            return
        self.final_until = max(self.final_until, float(t[-1]))
        if self.changes_only:
            keep = v != np.concatenate(([self.last_value], v[:-1]))
            self.last_value = float(v[-1])
            t, v = t[keep], v[keep]
        if self.spill is not None:
            self.spill.append(t, v)
            return
        if len(t):
            self.times.append(np.array(t, dtype=np.float64))
            self.values.append(compact(np.asarray(v, dtype=np.float64)))

    def close(self) -> None:
        """No more rows: the tail made final (with a state's last sample: where it ends)."""
        tail_t, tail_v = self.tail_t, self.tail_v
        self.tail_t, self.tail_v = np.empty(0), np.empty(0)
        self._final(tail_t, tail_v)
        if self.changes_only and len(tail_t) and self.times and self.times[-1][-1] != tail_t[-1]:
            self.times.append(tail_t[-1:].astype(np.float64))
            self.values.append(compact(tail_v[-1:].astype(np.float64)))

    @property
    def size(self) -> int:
        if self.spill is not None:
            return self.spill.size
        return sum(len(piece) for piece in self.times)

    @property
    def exact_in_float32(self) -> bool:
        return all(piece.dtype == np.float32 for piece in self.values)

    def fill(self, times: np.ndarray, values: np.ndarray) -> None:
        """Write the closed series into ``times``, ``values`` (of :attr:`size`), in time order;
        its pieces are released."""
        if self.times:
            np.concatenate(self.times, out=times)
            np.concatenate(self.values, out=values)
        self.times, self.values = [], []
        if self.late:  # pieces out of time order: sorted as the whole file's rows would be
            order = np.argsort(times, kind="stable")
            times[:] = times[order]
            values[:] = values[order]

    def samples(self):
        """The whole series, reduced, in time order: a ``samples.Samples`` (in memory), or for a
        spilled one its reader (:class:`SpilledSamples`). Rows of a spilled series that came
        more than a chunk late (its file is not in time order) are read back and sorted as the
        whole file's rows would be: that rare log's series is held in memory."""
        from .samples import Samples

        if self._samples is None:
            if self.spill is None:
                self._samples = Samples(*self.finish())
            else:
                self.close()
                self.spill.finish()
                if self.late:
                    times, values = self.spill.read(0, self.spill.size)
                    order = np.argsort(times, kind="stable")
                    self._samples = Samples(times[order], values[order])
                else:
                    self._samples = SpilledSamples(self.spill)
        return self._samples

    def finish(self) -> tuple[np.ndarray, np.ndarray]:
        """(times, values) of the whole series, reduced, in time order (once)."""
        if self.spill is not None:
            times, values = self.samples().arrays()
            return times, values
        self.close()
        times = np.empty(self.size)
        values = np.empty(self.size, dtype=np.float32 if self.exact_in_float32 else np.float64)
        self.fill(times, values)
        return times, values


class RunRows:
    """What run detection reads of one file (:data:`RUN_SPNS`), kept as it arrives: one
    :class:`Series` per SPN and source address."""

    def __init__(self, spill_to: Path | None = None) -> None:
        self.series: dict[tuple[int, int], Series] = {}
        self.chunks = 0
        self.spill_to = spill_to  # the folder of SPILLED_SPNS' temporary files, or None

    def add(self, time_s: np.ndarray, spn: np.ndarray, value: np.ndarray, address: np.ndarray):
        self.chunks += 1
        if not len(time_s):
            return
        # one pass over the chunk's rows: grouped by (SPN, source), each group in time order
        key = spn.astype(np.int64) * 4096 + (address.astype(np.int64) + 1)
        order = np.argsort(key, kind="stable")
        key = key[order]
        bounds = np.flatnonzero(np.diff(key)) + 1
        for start, end in zip(np.r_[0, bounds], np.r_[bounds, len(key)], strict=True):
            rows = order[start:end]
            spn_, address_ = divmod(int(key[start]), 4096)
            series = self.series.get((spn_, address_ - 1))
            if series is None:
                spill = (
                    Spill(self.spill_to)
                    if self.spill_to is not None and spn_ in SPILLED_SPNS
                    else None
                )
                series = self.series[(spn_, address_ - 1)] = Series(spn_, spill)
            series.add(
                time_s[rows], value[rows], (float(time_s[rows[0]]), self.chunks, int(rows[0]))
            )

    def remove(self) -> None:
        """The spilled series' temporary files removed."""
        for series in self.series.values():
            if series.spill is not None:
                series.spill.remove()

    def source(self, spn: int) -> int | None:
        """The source address samples.spn_series reads ``spn`` from: most values, then first."""
        found = [(-s.count, s.first, a) for (n, a), s in self.series.items() if n == spn]
        return min(found)[2] if found else None

    def warnings(self, source: str) -> list[str]:
        late = [s for s in self.series.values() if s.late and s.changes_only]
        if not late:
            return []
        first = min(s.late_at for s in late)
        return [
            f"{source}: {sum(s.late for s in late)} values of SPNs "
            f"{', '.join(str(n) for n in sorted({s.spn for s in late}))} came more than a chunk "
            f"out of time order (first at t = {first:.6f} s): run detection reads those states "
            "(gear, clutch, shift) around them from their changes only"
        ]
