"""The one time-stamped stream: the items sources put on it and the bounded queue they share.

An item carries a chunk of one source's data and ``due_s``, the clock time at which its newest
datum existed (a frame's reception; for a paced replay, when its last sample would have been
recorded). The latency of an item is the clock time its processed value reached the sink minus
``due_s``. The queue is bounded: a real-time source that finds it full drops the item and the
drop is counted per source (never silent, reported in the summary); a replay at ``--rate max``
waits instead (a file can be read later, a bus cannot).
"""

from __future__ import annotations

import queue
import threading
from dataclasses import dataclass, field

import numpy as np
import pandas as pd


@dataclass
class FramesItem:
    """CAN frames (the :class:`~torsion.ingest.types.TestLog` frames table) from ``source``."""

    source: str
    frames: pd.DataFrame
    due_s: float

    @property
    def records(self) -> int:
        return len(self.frames)

    @property
    def last_time_s(self) -> float:
        return float(self.frames["time_s"].iloc[-1]) if len(self.frames) else -np.inf


@dataclass
class PulsesItem:
    """A chunk of a sampled channel (pickup voltage in V, or a speed in rpm)."""

    source: str
    name: str
    unit: str
    start_s: float
    rate_hz: float
    data: np.ndarray
    due_s: float

    @property
    def records(self) -> int:
        return len(self.data)

    @property
    def last_time_s(self) -> float:
        return self.start_s + (len(self.data) - 1) / self.rate_hz


@dataclass
class EdgesItem:
    """A chunk of edge timestamps [s] of one encoder channel (a counter card)."""

    source: str
    name: str
    times_s: np.ndarray
    due_s: float

    @property
    def records(self) -> int:
        return len(self.times_s)

    @property
    def last_time_s(self) -> float:
        return float(self.times_s[-1]) if len(self.times_s) else -np.inf


@dataclass
class EndItem:
    """A source has no more data (its replay ended, or it was stopped)."""

    source: str
    due_s: float = 0.0
    records: int = 0


@dataclass
class LiveQueue:
    """A bounded queue with drop counts per source (items and their frames/samples/edges)."""

    maxsize: int = 512
    dropped: dict = field(default_factory=dict)
    dropped_records: dict = field(default_factory=dict)

    def __post_init__(self):
        self._queue: queue.Queue = queue.Queue(self.maxsize)
        self._lock = threading.Lock()

    def put(self, item, block: bool = False, stop: threading.Event | None = None) -> bool:
        """Queue ``item``; with ``block`` wait for room (until ``stop`` is set), else drop and
        count it when the queue is full. True when queued."""
        if isinstance(item, EndItem):
            self._queue.put(item)  # always delivered: the session waits for every source's end
            return True
        while True:
            try:
                self._queue.put(item, block=block, timeout=0.1 if block else None)
                return True
            except queue.Full:
                if block and not (stop is not None and stop.is_set()):
                    continue
                with self._lock:
                    self.dropped[item.source] = self.dropped.get(item.source, 0) + 1
                    self.dropped_records[item.source] = (
                        self.dropped_records.get(item.source, 0) + item.records
                    )
                return False

    def count_dropped(self, source: str, items: int, records: int) -> None:
        """Count a loss found outside the queue (frames a bus never delivered)."""
        with self._lock:
            self.dropped[source] = self.dropped.get(source, 0) + items
            self.dropped_records[source] = self.dropped_records.get(source, 0) + records

    def get(self, timeout: float = 0.1):
        try:
            return self._queue.get(timeout=timeout)
        except queue.Empty:
            return None

    def get_nowait(self):
        try:
            return self._queue.get_nowait()
        except queue.Empty:
            return None


class LatencyHistogram:
    """Latencies [s] counted in bins, so that a session of any length keeps the same few
    hundred kilobytes (a list of every item's latency grows with the session: 3 MB per
    30 minutes of five pickups, without end on a bus).

    Bin 0 holds ``[0, floor_s)``; bin ``k >= 1`` holds ``[floor_s r^(k-1), floor_s r^k)`` with
    ``r = 1 + resolution``, up to ``ceiling_s`` (larger values go to the last bin). A
    percentile is the nearest rank's bin, given as its geometric centre, within the exact
    smallest and largest latency: within ``resolution / 2`` of the exact nearest-rank
    percentile (0.05 % by default).
    """

    def __init__(self, floor_s: float = 1e-6, ceiling_s: float = 1e4, resolution: float = 1e-3):
        self.floor_s, self.ratio = float(floor_s), 1.0 + float(resolution)
        self.bins = int(np.ceil(np.log(ceiling_s / floor_s) / np.log(self.ratio))) + 2
        self.counts = np.zeros(self.bins, dtype=np.int64)
        self.count = 0
        self.min_s, self.max_s = np.inf, -np.inf

    def add(self, latencies_s) -> None:
        values = np.maximum(np.atleast_1d(np.asarray(latencies_s, dtype=float)), 0.0)
        if not len(values):
            return
        with np.errstate(divide="ignore"):
            index = np.floor(np.log(values / self.floor_s) / np.log(self.ratio)) + 1
        index = np.clip(np.nan_to_num(index, neginf=0.0), 0, self.bins - 1).astype(np.int64)
        np.add.at(self.counts, index, 1)
        self.count += len(values)
        self.min_s = min(self.min_s, float(values.min()))
        self.max_s = max(self.max_s, float(values.max()))

    def __len__(self) -> int:
        return self.count

    def percentile(self, q: float) -> float | None:
        """The ``q`` th percentile [s] (nearest rank), None before any latency."""
        if not self.count:
            return None
        rank = max(1, int(np.ceil(q / 100.0 * self.count)))
        k = int(np.searchsorted(np.cumsum(self.counts), rank))
        centre = 0.0 if k == 0 else self.floor_s * self.ratio ** (k - 0.5)
        return float(min(max(centre, self.min_s), self.max_s))
