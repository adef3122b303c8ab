"""CAN frame tables: the one table every CAN reader returns, its checks, and the batch the
chunked readers fill (:mod:`ingest.canlogs`, :mod:`ingest.mf4`, :mod:`ingest.testlog`).
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

FRAME_COLUMNS = ("time_s", "arbitration_id", "is_extended", "dlc", "data", "channel")
MAX_LISTED = 5  # line numbers / times listed in a warning


def frames_table(
    time_s: Iterable[float],
    arbitration_id: Iterable[int],
    is_extended: Iterable[bool],
    dlc: Iterable[int],
    data: Iterable[bytes],
    channel: Iterable[Any],
) -> pd.DataFrame:
    """The frames table of :class:`TestLog` (``data`` as ``bytes``, ``channel`` as text)."""
    return pd.DataFrame(
        {
            "time_s": np.asarray(list(time_s), dtype=np.float64),
            "arbitration_id": np.asarray(list(arbitration_id), dtype=np.int64),
            "is_extended": np.asarray(list(is_extended), dtype=bool),
            "dlc": np.asarray(list(dlc), dtype=np.int64),
            "data": pd.Series(list(data), dtype=object),
            "channel": pd.Series([str(c) for c in channel], dtype=object),
        }
    )


def frames_bytes(frames: pd.DataFrame) -> int:
    """Memory held by a frames table: its arrays, each frame's ``bytes`` object, and each
    distinct channel name once (pandas' deep count would count a shared name per row)."""
    import sys

    size = int(frames.memory_usage(index=False, deep=False).sum())
    data = frames["data"].to_numpy()
    size += sum(map(sys.getsizeof, data))
    channels = {id(c): c for c in frames["channel"].to_numpy()}
    return size + sum(map(sys.getsizeof, channels.values()))


def first_values(values: Iterable[Any], fmt: str = "{}", count: int | None = None) -> str:
    values = list(values)
    count = len(values) if count is None else count
    shown = ", ".join(fmt.format(v) for v in values[:MAX_LISTED])
    return shown + (", …" if count > MAX_LISTED else "")


class FrameChecker:
    """:func:`check_frames` over a log read in chunks: the same warnings as for the whole file.

    Each chunk is checked against the chunk before (a timestamp earlier than the previous chunk's
    last is non-monotonic too); frames are sorted within their chunk. Chunks end where the
    timestamp changes, so identical frames (a duplicate needs the same time) share a chunk.
    """

    def __init__(self, source: str) -> None:
        self.source = source
        self.count = 0
        self.last_time: float | None = None
        self.backwards = [0, [], []]  # count, first frame numbers, their times
        self.mismatch = [0, [], None]  # count, first times, (DLC, bytes) of the first
        self.duplicates = [0, []]

    def check(self, frames: pd.DataFrame) -> pd.DataFrame:
        n = len(frames)
        if n == 0:
            return frames
        t = frames["time_s"].to_numpy()
        previous = t[0] if self.last_time is None else self.last_time
        backwards = np.flatnonzero(np.diff(t, prepend=previous) < 0)
        if len(backwards):
            self.backwards[0] += len(backwards)
            room = MAX_LISTED + 1 - len(self.backwards[1])
            self.backwards[1] += (backwards[:room] + self.count + 1).tolist()
            self.backwards[2] += t[backwards[:room]].tolist()
        lengths = frames["data"].map(len).to_numpy()
        dlc = frames["dlc"].to_numpy()
        mismatch = np.flatnonzero(lengths != dlc)
        if len(mismatch):
            if self.mismatch[2] is None:
                self.mismatch[2] = (int(dlc[mismatch[0]]), int(lengths[mismatch[0]]))
            self.mismatch[0] += len(mismatch)
            self.mismatch[1] += t[mismatch[: MAX_LISTED + 1]].tolist()
            del self.mismatch[1][MAX_LISTED + 1 :]
        duplicated = frames.duplicated(subset=["time_s", "arbitration_id", "data", "channel"])
        if duplicated.any():
            where = np.flatnonzero(duplicated.to_numpy())
            self.duplicates[0] += len(where)
            self.duplicates[1] += t[where[: MAX_LISTED + 1]].tolist()
            del self.duplicates[1][MAX_LISTED + 1 :]
        self.count += n
        self.last_time = float(t.max()) if self.last_time is None else max(self.last_time, t.max())
        if np.any(np.diff(t) < 0):
            frames = frames.sort_values("time_s", kind="stable", ignore_index=True)
        return frames

    def warnings(self) -> list[str]:
        warnings: list[str] = []
        count, numbers, times = self.backwards
        if count:
            warnings.append(
                f"{self.source}: {count} frames with a timestamp earlier than the frame before "
                f"(non-monotonic), first at frame {first_values(numbers, count=count)} "
                f"(t = {first_values(times, '{:.6f} s', count)}); frames sorted by time"
            )
        count, times, first = self.mismatch
        if count:
            warnings.append(
                f"{self.source}: {count} frames whose DLC disagrees with the number of data "
                f"bytes, first at t = {first_values(times, '{:.6f} s', count)} "
                f"(DLC {first[0]}, {first[1]} bytes)"
            )
        count, times = self.duplicates
        if count:
            warnings.append(
                f"{self.source}: {count} duplicate frames (same time, identifier, channel and "
                f"data), first at t = {first_values(times, '{:.6f} s', count)}"
            )
        return warnings


def check_frames(frames: pd.DataFrame, source: str) -> tuple[pd.DataFrame, list[str]]:
    """Report non-monotonic timestamps, duplicate frames and DLC/data disagreements.

    Returns the frames sorted by time (stable) and the warnings. Nothing is dropped: a duplicate
    may be a real retransmission, so it is reported, not removed.
    """
    checker = FrameChecker(source)
    frames = checker.check(frames)
    return frames, checker.warnings()


class FrameBatch:
    """Frames collected for one chunk (lists, as the parsers append them)."""

    def __init__(self, limit: int | None) -> None:
        self.limit = limit or 0
        self.clear()

    def clear(self) -> None:
        self.times: list[float] = []
        self.ids: list[int] = []
        self.extended: list[bool] = []
        self.dlcs: list[int] = []
        self.datas: list[bytes] = []
        self.channels: list[Any] = []

    def due(self, t: float) -> bool:
        """Full, and ``t`` starts a new timestamp (frames of one time stay in one chunk)."""
        return bool(self.limit) and len(self.times) >= self.limit and t != self.times[-1]

    def table(self) -> pd.DataFrame:
        frames = frames_table(
            self.times, self.ids, self.extended, self.dlcs, self.datas, self.channels
        )
        self.clear()
        return frames


def truncated_message(path: Path | str, where: str, last_time: float | None) -> str:
    """The one wording of a damaged log (``ingest.errors.is_damage`` recognises it)."""
    last = "none" if last_time is None else f"{last_time:.6f} s"
    return (
        f"{path}: truncated or damaged at {where}; read up to the last complete record, last "
        f"good timestamp {last}"
    )
