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
