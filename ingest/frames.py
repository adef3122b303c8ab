"""CAN frame tables: the one table every CAN reader returns, its checks, and the batch the
chunked readers fill (:mod:`ingest.canlogs`, :mod:`ingest.mf4`, :mod:`ingest.testlog`).
"""

from __future__ import annotations

import sys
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
            "channel": pd.Series(_names(channel), dtype=object),
        }
    )


def _names(channel: Iterable[Any]) -> list[str]:
    """The channels as text, one ``str`` object per distinct name (shared by its rows)."""
    seen: dict[Any, str] = {}
    out = []
    for c in channel:
        name = seen.get(c)
        if name is None:
            name = seen[c] = str(c)
        out.append(name)
    return out


# a frames table's ``attrs`` key for its data lengths, when its reader knows them (a parser of
# byte blocks): :class:`FrameChecker` takes them instead of measuring every frame's bytes
DATA_LENGTHS = "data_lengths"
# ... and the distinct channel name objects its rows hold (for frames_bytes)
CHANNEL_NAMES = "channel_names"


def frames_bytes(
    frames: pd.DataFrame, lengths: np.ndarray | None = None, names: list[str] | None = None
) -> int:
    """Memory held by a frames table: its arrays, each frame's ``bytes`` object, and each
    distinct channel name once (pandas' deep count would count a shared name per row)."""
    size = int(frames.memory_usage(index=False, deep=False).sum())
    data = frames["data"].to_numpy()
    # a bytes object is its header and its bytes: sys.getsizeof(b) == BYTES_HEADER + len(b)
    lengths = _lengths(data) if lengths is None else lengths
    size += BYTES_HEADER * len(data) + int(np.sum(lengths))
    if names is None:
        names = list({id(c): c for c in pd.unique(frames["channel"].to_numpy())}.values())
    return size + sum(map(sys.getsizeof, names))


BYTES_HEADER = sys.getsizeof(b"")


def _lengths(data: np.ndarray) -> np.ndarray:
    """len() of every frame's data bytes."""
    return np.fromiter(map(len, data), np.int64, len(data))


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
        self.lengths: np.ndarray | None = None  # data lengths of the last chunk checked
        self.names: list[str] | None = None  # and its distinct channel names, when given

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
        self.names = frames.attrs.pop(CHANNEL_NAMES, None)
        lengths = frames.attrs.pop(DATA_LENGTHS, None)
        if lengths is None:
            lengths = _lengths(frames["data"].to_numpy())
        self.lengths = lengths
        dlc = frames["dlc"].to_numpy()
        mismatch = np.flatnonzero(lengths != dlc)
        if len(mismatch):
            if self.mismatch[2] is None:
                self.mismatch[2] = (int(dlc[mismatch[0]]), int(lengths[mismatch[0]]))
            self.mismatch[0] += len(mismatch)
            self.mismatch[1] += t[mismatch[: MAX_LISTED + 1]].tolist()
            del self.mismatch[1][MAX_LISTED + 1 :]
        where = _duplicated(frames)
        if len(where):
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


def _duplicated(frames: pd.DataFrame) -> np.ndarray:
    """Rows (ascending) repeating an earlier row's time, identifier, data and channel: pandas'
    ``duplicated`` over those columns, hashing the data and channels only of the rows whose time
    and identifier occur more than once (a duplicate shares both)."""
    t = frames["time_s"].to_numpy()
    if len(t) > 1 and np.all(t[1:] >= t[:-1]):
        # sorted (as logs are): frames of one time are neighbours
        same = t[1:] == t[:-1]
        rows = np.flatnonzero(np.concatenate(([False], same)) | np.concatenate((same, [False])))
    else:
        keys = frames.duplicated(subset=["time_s", "arbitration_id"], keep=False).to_numpy()
        rows = np.flatnonzero(keys)
    if len(rows) == 0:
        return rows
    subset = frames.iloc[rows]
    again = subset.duplicated(subset=["time_s", "arbitration_id", "data", "channel"])
    return rows[again.to_numpy()]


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
