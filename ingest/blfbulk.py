"""Vector BLF read in bulk (issue 29): the log containers inflated by zlib, and the CAN messages in
them read with numpy.

python-can's ``BLFReader`` has no bulk path: it unpacks every object with ``struct`` and builds a
``Message`` for each. Here each container's bytes (joined to the previous container's tail, as
python-can does) are walked object by object; a run of CAN_MESSAGE objects of one size with the
version-1 object header (what loggers and python-can's writer produce: 48 bytes apart, no
padding) is verified and read as a strided array in one go (its signatures, sizes, types,
timestamps, channel, flags, DLC, identifier and data columns). Every other object -- CAN FD,
error frames, other object versions or sizes -- is handed to python-can's own object parser
(``BLFReader._parse_data``) on that object alone, so both ways give the same messages in file
order. A timestamp ``t`` in units of 10 us or 1 ns is ``t / 1e5`` or ``t / 1e9``, the one
correctly rounded division of two exact doubles (below 2**53), the double python-can's
``float(Decimal(t) * factor)`` gives.

Truncated files and files with an unknown compression method are read the python-can way
(:func:`ingest.canlogs._blf_chunks`); a corrupted container or an object python-can cannot find
gives the error that way gives.
"""

from __future__ import annotations

import zlib
from collections.abc import Iterator
from typing import Any

import numpy as np
import pandas as pd

from .canblocks import MAX_DATA
from .errors import CorruptFileError
from .textblocks import Fast, _Run

LOG_CONTAINER, CAN_MESSAGE, CAN_MESSAGE2 = 10, 1, 86
BASE = 16  # the object header's base: "LOBJ", header size, version, object size, type
MESSAGE_SIZE = 48  # base, version-1 header (16), CAN_MSG (16)
MAX_EXACT = 2**53


class Declined(Exception):
    """The file is read the python-can way (raised before any frame is handed out)."""


class _Names:
    def __init__(self) -> None:
        self.names: dict[Any, str] = {}


def blf_bulk_chunks(stream, info: dict[str, Any]) -> Iterator[pd.DataFrame]:
    """The frames tables of a BLF log in chunks; raises :class:`Declined` when the file is not
    for the bulk way (before any frame)."""
    declared = info["header_file_size"]
    if info["truncated_at"] is not None or (declared and declared > info["file_size"]):
        raise Declined
    with open(stream.path, "rb") as handle:
        for offset, _size, kind in info["containers"]:
            if kind == LOG_CONTAINER:
                handle.seek(offset + BASE)
                if int.from_bytes(handle.read(2), "little") not in (0, 2):
                    raise Declined  # python-can warns and skips: its way
    return _chunks(stream, info)


GROUP_BYTES = 1 << 20  # inflated bytes of the containers walked together (a container: ~128 kB)


def _chunks(stream, info) -> Iterator[pd.DataFrame]:
    """Containers are walked in groups of about GROUP_BYTES joined (python-can joins each to the
    tail of the one before: the same objects); an object python-can cannot find is named by the
    container whose bytes python-can was parsing when it looked for it."""
    import can

    reader = can.BLFReader(str(stream.path))
    reader.stop()
    run = _Run(stream, _Names(), None)
    state = {"counted": [0], "tail": b""}  # messages python-can would have yielded; the tail
    group: list[tuple[bytes, int, int]] = []  # (inflated bytes, container number, its offset)
    with open(stream.path, "rb") as handle:
        for number, (offset, size, kind) in enumerate(info["containers"], start=1):
            if kind != LOG_CONTAINER:
                continue
            handle.seek(offset + BASE)
            body = handle.read(size - BASE)
            method = int.from_bytes(body[:2], "little")
            try:
                data = body[16:] if method == 0 else zlib.decompressobj().decompress(body[16:])
            except zlib.error as exc:
                yield from _walk(group, state, reader, run, stream)  # the containers before
                raise _corrupted(stream, number, offset, exc, state["counted"][0]) from exc
            group.append((data, number, offset))
            if sum(len(g[0]) for g in group) >= GROUP_BYTES:
                yield from _walk(group, state, reader, run, stream)
                group = []
    yield from _walk(group, state, reader, run, stream)
    yield from run.chunker(None)
    _finish(stream, info, state["counted"][0], reader.start_timestamp)


def _walk(group, state, reader, run, stream) -> Iterator[pd.DataFrame]:
    """The chunks of a group of inflated containers, joined to the tail before them."""
    import can

    if not group:
        return
    tail = state["tail"]
    data = b"".join([tail] + [g[0] for g in group])
    try:
        part, state["tail"] = _container(data, reader, state["counted"], run.form.names)
    except can.io.blf.BLFParseError as exc:
        # the messages before the object python-can cannot find count, as that way
        for _ in run.chunker([exc.part]):
            pass
        # python-can looks for it in the bytes of the first container that reach 8 past it
        ends = len(tail) + np.cumsum([len(g[0]) for g in group])
        where = min(int(np.searchsorted(ends, exc.pos + 8)), len(group) - 1)
        _, number, offset = group[where]
        raise _corrupted(stream, number, offset, exc, state["counted"][0]) from exc
    yield from run.chunker([part])


def _corrupted(stream, number: int, offset: int, exc: Exception, messages: int):
    """The error the python-can way gives for a container it cannot read."""
    last = f"; last good timestamp {stream.last_time:.6f} s" if messages else ""
    return CorruptFileError(
        f"{stream.path}: compressed block {number} (log container at byte {offset}) is "
        f"corrupted: {exc}{last}"
    )


def _finish(stream, info, messages: int, start: float) -> None:
    """What the python-can way adds after the last frame: error and remote frame counts, the
    start time."""
    stream._read_warnings += stream.error_remote_warnings([])
    if messages - len(stream.error_times) - stream.remote > 0:
        stream.metadata["start_time_unix_s"] = float(start)


def _container(data: bytes, reader, counted: list[int], names: dict):
    """(part, tail) of one container's bytes: the rows of its messages in object order (runs of
    CAN_MESSAGE objects in bulk, the others through python-can) and the bytes of an object that
    continues in the next container."""
    import struct

    buf = np.frombuffer(data, np.uint8)
    segments: list[tuple[str, Any]] = []
    pos, end = 0, len(data)
    tail = b""
    while True:
        found = data.find(b"LOBJ", pos, pos + 8)
        if found < 0:
            if pos + 8 > end:
                tail = data[pos:]
                break
            import can

            exc = can.io.blf.BLFParseError("Could not find next object")
            exc.pos = pos
            exc.part = _rows(buf, segments, reader.start_timestamp, counted, names)
            raise exc
        if found + BASE > end:
            tail = data[pos:]
            break
        version = data[found + 6] | (data[found + 7] << 8)
        size = int.from_bytes(data[found + 8 : found + 12], "little")
        kind = int.from_bytes(data[found + 12 : found + 16], "little")
        if found + size > end:
            tail = data[pos:]  # continues in the next container
            break
        if version == 1 and size == MESSAGE_SIZE and kind in (CAN_MESSAGE, CAN_MESSAGE2):
            count = _run_length(buf, found, kind)
            if count:
                segments.append(("run", (found, count)))
                pos = found + count * MESSAGE_SIZE
                continue
        try:
            segments.append(("slow", _one_object(data, pos, found + size, reader)))
        except struct.error:
            tail = data[pos:]  # python-can stops the container there, the rest its tail
            break
        pos = found + size
    return _rows(buf, segments, reader.start_timestamp, counted, names), tail


def _run_length(buf: np.ndarray, first: int, kind: int) -> int:
    """Objects from ``first`` on, every MESSAGE_SIZE bytes, that are version-1 CAN messages of
    type ``kind`` and size MESSAGE_SIZE with a timestamp below 2**53."""
    room = (len(buf) - first) // MESSAGE_SIZE
    objects = buf[first : first + room * MESSAGE_SIZE].reshape(room, MESSAGE_SIZE)
    words = objects.view("<u4")  # (room, 12)
    good = words[:, 0] == 0x4A424F4C  # "LOBJ"
    good &= (words[:, 1] >> 16) == 1  # header version
    good &= words[:, 2] == MESSAGE_SIZE
    good &= words[:, 3] == kind
    good &= objects[:, 24:32].copy().view("<u8")[:, 0] < MAX_EXACT
    bad = np.flatnonzero(~good)
    return int(bad[0]) if len(bad) else room


def _one_object(data: bytes, pos: int, stop: int, reader) -> list:
    """The messages python-can's object parser gives for the object at ``pos`` (none or one),
    read from the bytes up to a little past its end (as from the whole container); its
    ``struct.error`` on this object propagates."""
    import struct

    import can

    reader._pos = 0
    piece = data[pos : min(len(data), stop + 256)]
    parsed = reader._parse_data(piece)
    out = []
    while True:
        try:
            message = next(parsed)
        except StopIteration:
            break
        except (struct.error, can.io.blf.BLFParseError):
            if reader._pos == 0:
                raise
            break  # in the next object, cut by the piece
        if reader._pos != 0:
            break  # the next object's
        out.append(message)
    return out


def _rows(buf: np.ndarray, segments, start: float, counted: list[int], names: dict):
    """(Fast, messages) rows of a container's segments, in object order."""
    sizes = [value[1] if kind == "run" else len(value) for kind, value in segments]
    n = int(sum(sizes))
    fast = Fast(n)
    messages = []
    row = 0
    for (kind, value), rows in zip(segments, sizes, strict=True):
        if kind == "slow":
            for message in value:
                messages.append((row, message))
                row += 1
            continue
        first, count = value
        _bulk(buf, first, count, start, fast, row, messages, names)
        row += rows
    counted[0] += n
    return fast, messages


def _bulk(buf, first, count, start, fast: Fast, row, messages, names) -> None:
    """The rows ``row`` … of a run of ``count`` CAN_MESSAGE objects from byte ``first``."""
    import can

    objects = buf[first : first + count * MESSAGE_SIZE].reshape(count, MESSAGE_SIZE)
    flags = objects[:, 16:20].copy().view("<u4")[:, 0]
    stamp = objects[:, 24:32].copy().view("<u8")[:, 0].astype(np.float64)
    t = np.where(flags == 1, stamp / 1e5, stamp / 1e9) + start
    channel = objects[:, 32:34].copy().view("<u2")[:, 0].astype(np.int64) - 1
    msg_flags = objects[:, 34]
    dlc = objects[:, 35].astype(np.int64)
    can_id = objects[:, 36:40].copy().view("<u4")[:, 0].astype(np.int64)
    rows = slice(row, row + count)
    remote = (msg_flags & 0x80) != 0
    fast.ok[rows] = ~remote
    fast.t[rows] = t
    fast.ident[rows] = can_id & 0x1FFFFFFF
    fast.extended[rows] = (can_id & 0x80000000) != 0
    fast.dlc[rows] = dlc
    fast.data[rows] = objects[:, 40:48]
    fast.count[rows] = np.minimum(dlc, MAX_DATA)
    fast.data[rows] *= (np.arange(MAX_DATA) < fast.count[rows][:, None]).astype(np.uint8)
    from .textblocks import channel_objects

    fast.channel[rows] = channel_objects(channel, names)
    for j in np.flatnonzero(remote).tolist():  # counted as the python-can way counts them
        messages.append((row + j, can.Message(timestamp=float(t[j]), is_remote_frame=True)))
