"""A batch ingest: files (or a manifest) → signals, speeds, runs and a summary in one folder.

Outputs in ``out_dir`` (each written atomically: a temporary file, then ``os.replace``):

- ``signals.parquet``: decoded CAN signals of every file (``time_s, pgn, spn, signal, role, value,
  unit, source_address`` and ``file``);
- ``runs.csv``: ``run, file, start_s, end_s, gear, load, throttle, start_rpm, end_rpm,
  pedal_mean_pct``;
- ``runs/<run>.csv``: each run's speed channels, ``time [s]`` then ``<channel> [rpm]`` columns;
- ``summary.json``: per file what was read, its gear shifts and speed ranges, every warning, and
  the files that failed. One unreadable file does not stop the batch.
"""

from __future__ import annotations

import json
import re
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from .errors import IngestError
from .manifest import Manifest


def _atomic_write(path: Path, write) -> None:
    from torsion.fileio import atomic_path

    with atomic_path(path) as tmp:
        write(str(tmp))


def _check_outputs(manifest: Manifest, out_dir: Path) -> None:
    out = out_dir.resolve()
    for entry in manifest.files:
        source = entry.path.resolve()
        if source.parent == out:
            raise IngestError(
                f"--out {out_dir}: the output folder holds the input {source}; choose a separate "
                "folder so that nothing is written next to or over the input files"
            )
        if out == source or source in out.parents:
            raise IngestError(f"--out {out_dir}: the output folder lies inside an input file")


def _sensor_meta(log, name: str) -> dict[str, Any]:
    channel = log.channels.get(name) or log.edges.get(name)
    return dict(channel.meta) if channel is not None else {}


def _safe_name(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "log"


def _speeds(
    log, manifest: Manifest, warnings: list[str], others: dict[str, str] | None = None
) -> dict[str, Any]:
    """Speed channels of a log at the campaign's rate: pulses and edges converted, rpm resampled.

    A channel of another quantity the workbench knows (a damper twist in deg, a torque in Nm, a
    pressure…: :data:`ingest.sampled.KNOWN_UNITS`) goes into ``others`` (name -> unit): kept in
    the log, not used for runs, and said once per file; a channel in a unit the workbench does not
    know is a warning."""
    from .runs import PEDAL_CHANNELS
    from .sampled import KNOWN_UNITS
    from .speed import channel_to_speed, stream_speed
    from .testlog import iter_channel_chunks

    rate = manifest.speed_rate_hz
    speeds: dict[str, Any] = {}
    everything = {**log.channels, **log.edges}
    engine = _engine_channel(everything, manifest)
    # the engine's speed first: the other shafts' ratios to it map the engine orders onto them
    ordered = sorted(everything.items(), key=lambda item: item[0] != engine)
    index_channels = {
        str(m["index"]) for m in manifest.sensors.values() if m.get("index") is not None
    }
    for name, channel in ordered:
        # the manifest's sensor over the log's own metadata (issue 24: a manifest corrects it)
        meta = {**channel.meta, **manifest.sensors.get(name, {})}
        channel.meta = meta
        unit = getattr(channel, "unit", "edges")
        if name in index_channels and meta.get("teeth") is None:
            continue  # a once-per-revolution index: used by the sensor that names it
        source = meta.get("streamed_from")
        try:
            if source and unit == "rpm":
                # a speed channel is small: join its chunks
                pieces = [c.data for c in iter_channel_chunks(source, _in_log(name, meta))]
                channel.data = np.concatenate(pieces) if pieces else channel.data
                speeds[name] = _resampled(channel, rate)
                continue
            if unit == "rpm":
                speeds[name] = _resampled(channel, rate)
            elif unit in ("V", "mV", "edges", ""):
                if meta.get("teeth") is None:
                    warnings.append(
                        f"{log.source}: channel {name!r} ({unit or 'no unit'}) has no teeth per "
                        "revolution in the manifest or sensor metadata; no speed computed"
                    )
                    continue
                options = {k: meta[k] for k in ("keep_orders", "compensate") if k in meta}
                if "calibration_s" in meta:
                    options["calibration_s"] = tuple(meta["calibration_s"])
                options.update(_shaft_options(name, meta, engine, speeds))
                if meta.get("missing"):
                    options["missing"] = int(meta["missing"])
                if meta.get("index") is not None:
                    options["index_times_s"] = _index_edges(log, str(meta["index"]), name)
                if source:
                    # larger than memory: edges from one chunk at a time
                    result = stream_speed(
                        _whole_start(iter_channel_chunks(source, _in_log(name, meta))),
                        int(meta["teeth"]),
                        out_rate_hz=rate,
                        **options,
                    )
                else:
                    result = channel_to_speed(channel, out_rate_hz=rate, **options)
                warnings += [f"{log.source}: channel {name!r}: {w}" for w in result.warnings]
                if result.diagnostics is not None:
                    result.diagnostics.channel = name
                speeds[name] = result
            elif name.lower() in PEDAL_CHANNELS and unit.strip() == "%":
                pass  # read as the pedal: ingest.runs.sampled_pedal
            elif unit.strip() in KNOWN_UNITS and others is not None:
                others[name] = unit.strip()
            else:
                warnings.append(
                    f"{log.source}: channel {name!r} is in {unit!r}, not a speed (rpm) or pulse "
                    "(V, mV, edges) channel; not used for runs"
                )
        except IngestError as exc:
            warnings.append(f"{log.source}: channel {name!r}: no speed: {exc}")
    return speeds


def _in_log(name: str, meta: dict) -> str:
    """A channel's name in its file (a manifest may have renamed it: ``meta["log_channel"]``)."""
    return str(meta.get("log_channel", name))


def _whole_start(pieces):
    """Pieces of a pulse channel with the first one at least ``INIT_SAMPLES`` long.

    The envelope-following edge detector takes its centre, amplitude and tooth period from the
    first ``INIT_SAMPLES`` samples; fed a shorter first piece (an MCAP written in small messages)
    it starts elsewhere than on the whole channel, and the streamed speed then differed from the
    in-memory one by up to 8 rpm (issue 15). Later pieces pass unchanged: the detector carries
    its state across them exactly.
    """
    from .speed import INIT_SAMPLES
    from .types import SampledChannel

    head: list = []
    count = 0
    for piece in pieces:
        if count >= INIT_SAMPLES:
            yield piece
            continue
        head.append(piece)
        count += len(piece.data)
        if count >= INIT_SAMPLES:
            yield _joined(head, SampledChannel)
    if head and count < INIT_SAMPLES:
        yield _joined(head, SampledChannel)


def _joined(pieces: list, kind):
    first = pieces[0]
    if len(pieces) == 1:
        return first
    data = np.concatenate([p.data for p in pieces])
    return kind(
        name=first.name,
        unit=first.unit,
        start_s=first.start_s,
        rate_hz=first.rate_hz,
        data=data,
        meta=first.meta,
    )


ENGINE_PLACES = ("flywheel", "engine", "engine_speed")


def _engine_channel(channels: dict[str, Any], manifest: Manifest) -> str | None:
    """The channel that turns at engine speed (the flywheel, or an engine-speed signal)."""
    for place in ENGINE_PLACES:
        for name, channel in channels.items():
            meta = {**getattr(channel, "meta", {}), **manifest.sensors.get(name, {})}
            if name == place or meta.get("location") == place:
                return name
    return None


def _index_edges(log, index: str, user: str) -> np.ndarray:
    """Edge times of the once-per-revolution index channel ``index`` named by sensor ``user``."""
    from .speed import detect_edges

    channel = log.channels.get(index) or log.edges.get(index)
    if channel is None:
        raise IngestError(
            f"sensor {user!r}: its index channel {index!r} is not in the log (channels: "
            f"{', '.join([*log.channels, *log.edges])})"
        )
    if hasattr(channel, "edge_times_s"):
        return np.asarray(channel.edge_times_s, dtype=np.float64)
    return detect_edges(channel.data, channel.rate_hz, start_s=channel.start_s, threshold="fixed")


def _shaft_options(name: str, meta: dict, engine: str | None, speeds: dict) -> dict[str, Any]:
    """How a pulse sensor's shaft relates to the engine, for the tooth-spacing estimate.

    The manifest's ``shaft_ratio`` (shaft speed / engine speed) if given; 1 for the engine's own
    channel; else the engine speed computed before, from which the ratio is measured.
    """
    if "shaft_ratio" in meta:
        return {"shaft_ratio": float(meta["shaft_ratio"])}
    if name == engine:
        return {"shaft_ratio": 1.0}
    if engine is not None and engine in speeds:
        reference = speeds[engine]
        return {"engine_speed": (reference.time_s, reference.speed_rpm)}
    return {}


class _Resampled:
    def __init__(self, time_s, speed_rpm, rate_hz):
        self.time_s, self.speed_rpm, self.rate_hz = time_s, speed_rpm, rate_hz


def _resampled(channel, rate: float) -> _Resampled:
    """A speed channel [rpm] on the grid of integer multiples of 1/rate."""
    t = channel.time_s
    i0, i1 = int(np.ceil(t[0] * rate - 1e-9)), int(np.floor(t[-1] * rate + 1e-9))
    grid = np.arange(i0, i1 + 1) / rate
    return _Resampled(grid, np.interp(grid, t, channel.data.astype(np.float64)), rate)


# How run detection (ingest.runs) reads each SPN decides what of it is kept, so that what stays in
# memory grows slower than the log (issue 15) while detection reads exactly what it would read
# from every decoded row:
# - STATE_SPNS are only held on the detection grid (runs._hold: the last value at or before each
#   grid time) and, the gear, read for its changes (runs.gear_shifts: the first frame reporting a
#   new gear). The first sample of each stretch of equal values (and the last sample) give both
#   exactly.
# - SAMPLED_SPNS are read sample by sample (the speeds' cell and engine-cycle means and run
#   channels, the pedal's percentiles and 10 %/90 % crossings in runs.pedal_onset, the weight's
#   mean): every sample is kept, its value as float32 where that is exact.
# Each SPN is kept from the one source address runs._spn_series reads it from (the one sending
# the most values; the first to send, of equal counts); the others' rows are dropped.
STATE_SPNS = (523, 574, 598, 522, 560)
SAMPLED_SPNS = (190, 91, 191, 1760)
RUN_SPNS = (*SAMPLED_SPNS, *STATE_SPNS)
# Of the sampled SPNs, the speeds and the pedal grow with the log (100 Hz each on a truck's bus):
# when an output folder is given they are spilled, sample by sample, to temporary files in it and
# read back the way run detection reads them (ingest.runs.Samples): block by block onto the
# detection grid, and in windows around the runs. The weight (SPN 1760, sent once a second or
# less, its whole-series mean read) stays in memory.
SPILLED_SPNS = (190, 91, 191)
SPILL_BLOCK = 65_536  # samples per block of a spilled series: its index entry, its read
GRID_SLICE = 16_384  # detection-grid cells computed at a time from a spilled series


class _Spill:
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
    ``runs._cell_mean`` carried across blocks (the same operations in the same order as the whole
    series' ``cumsum``: bit for bit the same sums)."""

    def __init__(self, spill: _Spill, area: bool) -> None:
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
                from .runs import trapezoid_areas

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


class _SpilledSamples:
    """A spilled series with the operations of ``ingest.runs.Samples`` (the same results, bit for
    bit), reading only what each needs: the grid quantities block by block, the windows by their
    blocks."""

    def __init__(self, spill: _Spill) -> None:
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
        from .runs import Samples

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
        """``ingest.orders.sample_rate`` of the times (1 / the median positive interval), from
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
        """``runs._cell_mean`` (see there), a :data:`GRID_SLICE` of cells at a time."""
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
        """``runs._hold`` (see there), a :data:`GRID_SLICE` of cells at a time."""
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


def _compact(values: np.ndarray) -> np.ndarray:
    """``values`` as float32 where that holds every one exactly (J1939 scales such as 0.125
    rpm/bit), else as they are."""
    narrow = values.astype(np.float32)
    return narrow if np.array_equal(narrow, values) else values


class _Series:
    """One SPN from one source address, reduced as it arrives (see :data:`STATE_SPNS`).

    Chunks come time-sorted but may overlap in time where frames are out of order across a chunk
    boundary, so the rows from the newest chunk's first time on stay raw (``tail``): a later chunk
    can still sort among them. Rows before it are final: reduced and kept as pieces.
    """

    def __init__(self, spn: int, spill: _Spill | None = None) -> None:
        self.spn = spn
        self.spill = spill  # the final rows go to disk (SPILLED_SPNS with an output folder)
        self._samples = None
        self.changes_only = spn in STATE_SPNS
        self.count = 0  # values received (what runs._spn_series counts)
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
            self.values.append(_compact(np.asarray(v, dtype=np.float64)))

    def close(self) -> None:
        """No more rows: the tail made final (with a state's last sample: where it ends)."""
        tail_t, tail_v = self.tail_t, self.tail_v
        self.tail_t, self.tail_v = np.empty(0), np.empty(0)
        self._final(tail_t, tail_v)
        if self.changes_only and len(tail_t) and self.times and self.times[-1][-1] != tail_t[-1]:
            self.times.append(tail_t[-1:].astype(np.float64))
            self.values.append(_compact(tail_v[-1:].astype(np.float64)))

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
        """The whole series, reduced, in time order: a ``runs.Samples`` (in memory), or for a
        spilled one its reader (:class:`_SpilledSamples`). Rows of a spilled series that came
        more than a chunk late (its file is not in time order) are read back and sorted as the
        whole file's rows would be: that rare log's series is held in memory."""
        from .runs import Samples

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
                    self._samples = _SpilledSamples(self.spill)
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


class _RunRows:
    """What run detection reads of one file (:data:`RUN_SPNS`), kept as it arrives: one
    :class:`_Series` per SPN and source address."""

    def __init__(self, spill_to: Path | None = None) -> None:
        self.series: dict[tuple[int, int], _Series] = {}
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
                    _Spill(self.spill_to)
                    if self.spill_to is not None and spn_ in SPILLED_SPNS
                    else None
                )
                series = self.series[(spn_, address_ - 1)] = _Series(spn_, spill)
            series.add(
                time_s[rows], value[rows], (float(time_s[rows[0]]), self.chunks, int(rows[0]))
            )

    def remove(self) -> None:
        """The spilled series' temporary files removed."""
        for series in self.series.values():
            if series.spill is not None:
                series.spill.remove()

    def source(self, spn: int) -> int | None:
        """The source address runs._spn_series reads ``spn`` from: most values, then first."""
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


SLICE_ROWS = 65_536  # smallest Parquet row group written
RANGE_ROLES = (("engine_speed", "rpm"), ("vehicle_speed", "km/h"), ("pedal", "%"))


def _signals_schema():
    import pandas as pd
    import pyarrow as pa

    text = pa.dictionary(pa.int32(), pa.string())
    template = pd.DataFrame(
        {
            "time_s": pd.Series([0.0]),
            "pgn": pd.Series([0], dtype="int64"),
            "spn": pd.array([1], dtype="Int64"),
            "signal": pd.Categorical(["a"]),
            "role": pd.Categorical(["a"]),
            "value": pd.Series([0.0]),
            "unit": pd.Categorical(["a"]),
            "source_address": pd.Series([0], dtype="int64"),
            "file": pd.Categorical(["a"]),
        }
    )
    fields = [
        ("time_s", pa.float64()),
        ("pgn", pa.int64()),
        ("spn", pa.int64()),
        ("signal", text),
        ("role", text),
        ("value", pa.float64()),
        ("unit", text),
        ("source_address", pa.int64()),
        ("file", text),
    ]
    metadata = pa.Schema.from_pandas(template, preserve_index=False).metadata
    return pa.schema(fields).with_metadata(metadata)


class _RunSignals:
    """The run-detection rows of one streamed file, as ``ingest.runs`` reads them
    (``runs._series`` / ``runs._spn_series``): ``series(spn)`` gives the ``runs.Samples`` (or the
    spilled reader) of the source address the SPN is read from."""

    def __init__(self, chosen: dict[int, tuple[int, _Series]]) -> None:
        self._chosen = chosen

    def series(self, spn: int):
        from .runs import Samples

        found = self._chosen.get(spn)
        if found is None:
            return Samples(np.empty(0), np.empty(0))
        return found[1].samples()

    def __len__(self) -> int:
        return sum(self.series(spn).__len__() for spn in self._chosen)

    def __getitem__(self, column: str):
        """A column of :meth:`to_frame` (the table ``run_signals`` returned before the spill)."""
        return self.to_frame()[column]

    def to_frame(self):
        """Every kept row as a table ``time_s, spn, value, source_address`` (for inspection and
        tests: it reads the spilled series back into memory)."""
        import pandas as pd

        pieces = []
        for spn, (address, _) in self._chosen.items():
            t, v = self.series(spn).arrays()
            pieces.append(
                pd.DataFrame({"time_s": t, "spn": spn, "value": v, "source_address": address})
            )
        return pd.concat(pieces, ignore_index=True) if pieces else pd.DataFrame()

    def remove(self) -> None:
        for _, series in self._chosen.values():
            if series.spill is not None:
                series.spill.remove()
        self._chosen = {}


class _SignalSink:
    """One file's decoded signals, chunk by chunk: appended to a Parquet part file (a hidden
    temporary next to ``signals.parquet``, joined into it at the end), the rows run detection
    needs kept (:class:`_RunRows`: in memory, the speeds and the pedal spilled to temporaries of
    the folder), and the value ranges of the summary."""

    def __init__(self, out_dir: Path, file: str, schema) -> None:
        self.out_dir, self.file, self.schema = out_dir, file, schema
        self.part: Path | None = None
        self.writer = None
        self.rows = 0
        self.largest_chunk_bytes = 0  # frames + signals of the largest chunk, in memory
        self.chunks = 1
        # the speeds and the pedal spilled to temporaries of out_dir (see SPILLED_SPNS)
        self._run_rows = _RunRows(spill_to=out_dir)
        self._signals: _RunSignals | None = None
        self._ranges: dict[str, list[float]] = {}

    def add(self, signals) -> None:
        import pandas as pd
        import pyarrow as pa
        import pyarrow.parquet as pq

        if len(signals) == 0:
            return
        self.rows += len(signals)
        self.largest_chunk_bytes = max(
            self.largest_chunk_bytes, int(signals.memory_usage(deep=True).sum())
        )
        for role, unit in RANGE_ROLES:
            values = signals["value"].to_numpy()[(signals["role"] == role).to_numpy()]
            values = values[~np.isnan(values)]
            if len(values):
                key = f"{role} [{unit}]"
                low, high = float(values.min()), float(values.max())
                old = self._ranges.get(key)
                self._ranges[key] = (
                    [low, high]
                    if old is None
                    else [
                        min(old[0], low),
                        max(old[1], high),
                    ]
                )
        spn = signals["spn"].to_numpy(dtype=np.int64, na_value=-1)
        value = signals["value"].to_numpy()
        keep = np.isin(spn, RUN_SPNS) & ~np.isnan(value)
        self._run_rows.add(
            signals["time_s"].to_numpy()[keep],
            spn[keep],
            value[keep],
            signals["source_address"].to_numpy()[keep],
        )
        for column in ("signal", "role", "unit"):
            if not isinstance(signals[column].dtype, pd.CategoricalDtype):
                signals[column] = signals[column].astype(str).astype("category")
        file_column = pd.Categorical.from_codes(
            np.zeros(len(signals), dtype=np.int32), categories=[self.file]
        )
        signals = signals.assign(file=file_column)
        if self.writer is None:
            from torsion.fileio import temp_name, will_write

            # a temporary of signals.parquet: a crashed ingest's part is removed by the next
            will_write(self.out_dir / "signals.parquet")
            self.part = temp_name(self.out_dir / "signals.parquet")
            self.writer = pq.ParquetWriter(str(self.part), self.schema)
        # converted and written a quarter at a time: Arrow's copy stays a fraction of a chunk
        step = max(SLICE_ROWS, -(-len(signals) // 4))
        for first in range(0, len(signals), step):
            piece = signals.iloc[first : first + step]
            table = pa.Table.from_pandas(piece, schema=self.schema, preserve_index=False)
            self.writer.write_table(table)
            del table, piece

    def run_signals(self) -> _RunSignals:
        """What ingest.runs reads of :data:`RUN_SPNS` (see there): per SPN the series of the
        source address it is read from, reduced, the speeds and the pedal spilled to disk. Asked
        once; the other sources' series are released (their files removed)."""
        chosen = {}
        for spn in RUN_SPNS:
            address = self._run_rows.source(spn)
            if address is not None:
                chosen[spn] = (address, self._run_rows.series.pop((spn, address)))
        self._run_rows.remove()  # the other sources' rows go
        self._run_rows = _RunRows()
        self._signals = _RunSignals(chosen)
        return self._signals

    def drop_run_rows(self) -> None:
        """The run-detection rows released, their temporary files removed."""
        self._run_rows.remove()
        self._run_rows = _RunRows()
        if self._signals is not None:
            self._signals.remove()
            self._signals = None

    def run_row_warnings(self) -> list[str]:
        return self._run_rows.warnings(self.file)

    def ranges(self) -> dict[str, list[float]]:
        return dict(self._ranges)

    def close(self) -> Path | None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None
        return self.part

    def discard(self) -> None:
        import contextlib

        self.drop_run_rows()
        self.close()
        if self.part is not None:
            with contextlib.suppress(OSError):
                self.part.unlink()
            self.part = None


def ingest_batch(
    manifest: Manifest,
    out_dir: str | Path,
    *,
    dbc: str | Path | None = None,
    strict: bool = False,
    progress: bool = True,
    chunk_frames: int | None = None,
) -> dict[str, Any]:
    """Ingest every file of ``manifest`` into ``out_dir``; returns the summary (also written).

    The folder is a unit of work (:func:`torsion.fileio.results_stage`): a second ingest into it
    is refused while one runs, and a crash leaves it marked incomplete until a re-run.

    CAN frame logs (candump, BLF, ASC, TRC, CAN CSV) are streamed: read, decoded and written to
    ``signals.parquet`` ``chunk_frames`` frames at a time (default
    :data:`ingest.canlogs.DEFAULT_CHUNK_FRAMES`), so memory stays bounded by a chunk plus run
    detection's 50 Hz grid: of the signals it reads (:data:`RUN_SPNS`) the states are kept as
    their changes, the speeds and the pedal spilled to temporary files (:data:`SPILLED_SPNS`).
    """
    from torsion.fileio import results_stage

    from .canlogs import DEFAULT_CHUNK_FRAMES

    out_dir = Path(out_dir)
    _check_outputs(manifest, out_dir)
    chunk = DEFAULT_CHUNK_FRAMES if chunk_frames is None else int(chunk_frames)
    if chunk < 1:
        raise IngestError(f"chunk_frames = {chunk_frames}: expected a positive number of frames")
    # a unit of work: locked, journaled, stale runs of an earlier ingest removed, index last
    with results_stage(out_dir, "ingest"):
        return _ingest_into(manifest, out_dir, dbc, strict, progress, chunk)


def _read_file(entry, manifest, dbc, strict, chunk_frames, sink):
    """Read and decode one file into ``sink``: its log (frames not kept), frame count, warnings."""
    from . import j1939
    from .readers import is_can_frame_log, read, read_chunks
    from .types import TestLog

    streamed = (
        entry.path.suffix.lower() == ".mcap"
        and entry.path.stat().st_size > manifest.stream_above_mb * 1e6
    )
    if not streamed and is_can_frame_log(entry.path):
        chunks = read_chunks(entry.path, strict=strict, chunk_frames=chunk_frames)
        decoder = j1939.StreamDecoder(entry.dbc or dbc, source=str(entry.path))
        for frames in chunks:
            signals = decoder.decode(frames)
            del frames  # freed before the signals are converted and written
            sink.add(signals)
            del signals
        warnings = list(chunks.warnings) + decoder.finish() + sink.run_row_warnings()
        sink.largest_chunk_bytes += chunks.largest_chunk_bytes
        sink.chunks = chunks.chunks
        log = TestLog(source=str(entry.path), metadata=dict(chunks.metadata), warnings=warnings)
        return log, chunks.frames, warnings
    if streamed:
        from .testlog import read_testlog

        log = read_testlog(entry.path, samples=False)
    else:
        log = read(entry.path, strict=strict, channel_names=entry.channels)
    warnings = list(log.warnings)
    frames = 0 if log.can_frames is None else len(log.can_frames)
    if frames:
        sink.add(
            j1939.decode(
                log.can_frames, entry.dbc or dbc, warnings=warnings, source=str(entry.path)
            )
        )
    log.can_frames = None  # decoded: the frames are not needed any more
    return log, frames, warnings


def _ingest_into(
    manifest: Manifest,
    out_dir: Path,
    dbc: str | Path | None,
    strict: bool,
    progress: bool,
    chunk_frames: int,
) -> dict[str, Any]:
    from . import j1939
    from .orders import log_reach, reach_summary, reach_warning
    from .runs import apply_overrides, find_runs, gear_shifts, runs_table, sampled_pedal

    (out_dir / "runs").mkdir(exist_ok=True)
    dbc = dbc or manifest.dbc
    summary: dict[str, Any] = {
        "manifest": str(manifest.source) if manifest.source else None,
        "campaign": manifest.campaign,
        "dbc": str(dbc) if dbc else str(j1939.workbench_dbc_path()),
        "files": [],
        "failures": [],
        "warnings": [],
    }
    schema = _signals_schema()
    parts: list[Path] = []
    all_runs = []
    used_prefixes: set[str] = set()
    started = time.monotonic()
    total = len(manifest.files)
    try:
        for number, entry in enumerate(manifest.files, start=1):
            if progress:
                print(f"[{number}/{total}] {entry.path.name} …", file=sys.stderr, flush=True)
            sink = _SignalSink(out_dir, str(entry.path), schema)
            try:
                log, frame_count, warnings = _read_file(
                    entry, manifest, dbc, strict, chunk_frames, sink
                )
                from .manifest import select_channels
                from .places import choose_places

                warnings += select_channels(log, entry)
                others: dict[str, str] = {}
                measured = _speeds(log, manifest, warnings, others)
                metas = {
                    n: {**_sensor_meta(log, n), **manifest.sensors.get(n, {})} for n in measured
                }
                diagnostics = {
                    n: s.diagnostics for n, s in measured.items() if getattr(s, "diagnostics", None)
                }
                speeds, places = choose_places(measured, metas)
                alternates = {n: s for n, s in measured.items() if n not in speeds}
                prefix = _safe_name(entry.path.stem)
                while prefix in used_prefixes:
                    prefix += f"_{number}"
                used_prefixes.add(prefix)
                run_signals = sink.run_signals()
                runs = find_runs(
                    run_signals,
                    speeds,
                    file=str(entry.path),
                    name_prefix=prefix,
                    gear=entry.gear,
                    load=entry.load or log.metadata.get("load"),
                    throttle=entry.throttle or log.metadata.get("throttle"),
                    gear_ratios=manifest.gear_ratios,
                    pedal=sampled_pedal(log.channels),  # when the bus has no pedal
                )
                apply_overrides(runs, manifest.overrides)
                _write_runs(out_dir, runs, manifest, log, (diagnostics, places, alternates))
                all_runs += runs
                shifts = gear_shifts(run_signals)
                # which channels carry which engine orders (issue 14: say it per file)
                try:
                    reach = log_reach(
                        log, speeds, run_signals, manifest.sensors, manifest.speed_rate_hz
                    )
                except (ValueError, TypeError, KeyError, AttributeError) as exc:
                    # a note about the channels, never a reason to lose the file
                    reach = []
                    warnings.append(f"{entry.path}: order reach of its channels unknown: {exc}")
                note = reach_warning(str(entry.path), reach)
                if note:
                    warnings.append(note)
                del run_signals
                sink.drop_run_rows()
                part = sink.close()
                if part is not None:
                    parts.append(part)
                summary["files"].append(
                    {
                        "file": str(entry.path),
                        "frames": frame_count,
                        "channels": sorted(log.channels),
                        "edge_channels": sorted(log.edges),
                        "speed_channels": sorted(speeds),
                        "places": {p: c.to_dict() for p, c in places.items()},
                        "sensor_diagnostics": {n: d.to_dict() for n, d in diagnostics.items()},
                        "other_channels": others,
                        "signal_rows": sink.rows,
                        "runs": [run.name for run in runs],
                        "gear_shifts": shifts.to_dict(orient="records"),
                        "ranges": sink.ranges(),
                        "order_reach": [r.to_dict() for r in reach],
                        "metadata": log.metadata,
                        "chunks": {"count": sink.chunks, "largest_bytes": sink.largest_chunk_bytes},
                        "warnings": warnings,
                    }
                )
                summary["warnings"] += warnings
                if progress:
                    print(
                        f"[{number}/{total}] {entry.path.name}: {len(runs)} runs, "
                        f"{len(warnings)} warnings ({time.monotonic() - started:.1f} s)",
                        file=sys.stderr,
                        flush=True,
                    )
                    print("      " + reach_summary(entry.path.name, reach), file=sys.stderr)
                    if others:
                        listed = ", ".join(f"{k} [{v}]" for k, v in sorted(others.items()))
                        print(
                            f"      {entry.path.name}: other channels (in the log, not used "
                            f"for runs): {listed}",
                            file=sys.stderr,
                        )
            except BaseException as exc:  # one bad file never stops the batch
                sink.discard()
                if not isinstance(exc, Exception):
                    raise
                if strict and not isinstance(exc, (ValueError, OSError)):
                    raise
                failure = {"file": str(entry.path), "error": f"{type(exc).__name__}: {exc}"}
                summary["failures"].append(failure)
                reason = str(exc)
                reason = reason.removeprefix(f"{entry.path}: ")  # (the error names the file)
                summary["warnings"].append(f"{entry.path}: not ingested: {reason}")
                if progress:
                    print(f"[{number}/{total}] {entry.path.name}: FAILED: {exc}", file=sys.stderr)

        _atomic_write(out_dir / "signals.parquet", lambda p: _join_parts(p, parts, schema))
    finally:
        import contextlib

        for part in parts:
            with contextlib.suppress(OSError):
                part.unlink()
    table = runs_table(all_runs)
    _atomic_write(out_dir / "runs.csv", lambda p: table.to_csv(p, index=False))
    summary["runs"] = len(all_runs)
    summary["outputs"] = {
        "signals": str(out_dir / "signals.parquet"),
        "runs": str(out_dir / "runs.csv"),
        "run_channels": str(out_dir / "runs"),
    }

    def write_summary(p: str) -> None:
        with open(p, "w", encoding="utf-8") as handle:
            json.dump(summary, handle, indent=2, default=_json_default)

    _atomic_write(out_dir / "summary.json", write_summary)
    return summary


def _write_runs(out_dir: Path, runs: list, manifest: Manifest, log, sensors=({}, {}, {})) -> None:
    from .sampled import write_sampled_csv

    for run in runs:
        columns = {f"{name} [rpm]": values for name, values in run.speeds_rpm.items()}
        n = len(next(iter(run.speeds_rpm.values())))
        # integer sample indices over the rate: exact multiples of the period
        grid = (round(run.start_s * run.rate_hz) + np.arange(n)) / run.rate_hz
        write_sampled_csv(out_dir / "runs" / f"{run.name}.csv", grid, columns)
        if sensors[2]:  # a place's other channels (ingest.places): on the run's grid, apart
            from .places import write_alternates

            write_alternates(out_dir / "runs" / "alternates" / f"{run.name}.csv", grid, sensors[2])
        # the pulse sensors' teeth travel with the run: tracking refuses orders above
        # teeth/2 of a channel's own shaft
        teeth = {
            name: int(meta["teeth"])
            for name in run.speeds_rpm
            if (meta := {**_sensor_meta(log, name), **manifest.sensors.get(name, {})})
            and meta.get("teeth")
        }
        if teeth:
            from .diagnostics import run_sensors

            sidecar = out_dir / "runs" / f"{run.name}.sensors.json"
            content = run_sensors(run, teeth, *sensors[:2])
            _atomic_write(
                sidecar,
                lambda name, c=content: Path(name).write_text(
                    json.dumps(c, indent=1) + "\n", encoding="utf-8"
                ),
            )


def _join_parts(path: str, parts: list[Path], schema) -> None:
    """``signals.parquet`` from the files' part files: one part becomes it by a rename; several
    are copied a batch of :data:`SLICE_ROWS` rows at a time (Arrow holds one batch, not a row
    group of a whole chunk)."""
    import os

    import pyarrow.parquet as pq

    if len(parts) == 1:
        os.replace(parts[0], path)  # the same folder: one rename, no copy
        return
    with pq.ParquetWriter(path, schema) as writer:
        if not parts:
            writer.write_table(schema.empty_table())
        for part in parts:
            source = pq.ParquetFile(str(part))
            for batch in source.iter_batches(batch_size=SLICE_ROWS, use_threads=False):
                writer.write_batch(batch)
            source.close()


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    return str(value)
