"""ASAM MDF 4 (MF4) files through asammdf: CAN bus logs (CANedge and others) and sampled channels.

asammdf reads unfinalised CANedge files and, like python-can, is silent about damage: a truncated
file or a run of corrupted records simply yields fewer records. Before trusting it, the data blocks
are checked here:

- an unsorted record stream (one data block, records prefixed by a record ID; what loggers write
  while recording) is walked record by record: a record cut by the end of the file is a truncation
  (reported with the byte offset and the last good timestamp), an unknown record ID in the middle
  is corruption (an error naming the byte offset);
- compressed (DZ) blocks are inflated once; a block that runs past the end of the file is a
  truncation. A corrupted one (zlib error, wrong inflated size) in a sorted data group loses that
  block only: asammdf reads a copy of the file in which the block holds zeros, and its records
  are left out, with a warning naming the block, its byte offset and the last good timestamp
  before it (an error under ``strict``). In an unsorted group the record boundaries after a
  corrupted block are unknown: an error naming the block.
"""

from __future__ import annotations

import os
import struct
import zlib
from pathlib import Path
from typing import Any

import numpy as np

from .errors import CorruptFileError
from .frames import check_frames, frames_table
from .types import SampledChannel, TestLog

_ID_FORMATS = {1: "<B", 2: "<H", 4: "<I", 8: "<Q"}
_DZ_INFO = struct.Struct("<2sBBIQQ")  # original block type, zip type, reserved, param, sizes


def _block_header(handle, address: int) -> tuple[bytes, int, int]:
    handle.seek(address)
    head = handle.read(24)
    if len(head) < 24:
        return b"", 0, 0
    return head[:4], struct.unpack_from("<Q", head, 8)[0], struct.unpack_from("<Q", head, 16)[0]


def _data_block_addresses(handle, address: int, size: int) -> list[int]:
    """The data blocks (DT/DZ/…) that a data group's link leads to, following DL/HL lists."""
    kind, _, links = _block_header(handle, address)
    if kind in (b"##DT", b"##DZ", b"##DV", b"##RD", b"##SD"):
        return [address]
    if kind == b"##HL":
        handle.seek(address + 24)
        first = struct.unpack("<Q", handle.read(8))[0]
        return _data_block_addresses(handle, first, size) if first else []
    blocks: list[int] = []
    seen = set()
    while kind == b"##DL" and address not in seen:
        seen.add(address)
        handle.seek(address + 24)
        link_data = handle.read(8 * links)
        addresses = struct.unpack(f"<{links}Q", link_data) if len(link_data) == 8 * links else ()
        if not addresses:
            break
        blocks += [a for a in addresses[1:] if a]
        address = addresses[0]
        if not address:
            break
        kind, _, links = _block_header(handle, address)
    return blocks


class DamagedBlock:
    """A corrupted compressed data block of a sorted data group: which records it held."""

    def __init__(self, number, address, group_address, first_record, records, original_size,
                 zip_size, reason):  # fmt: skip
        self.number, self.address, self.group_address = number, address, group_address
        self.first_record, self.records = first_record, records
        self.original_size, self.zip_size, self.reason = original_size, zip_size, reason


def check_mf4(path: Path, mdf: Any, damaged: list[DamagedBlock] | None = None):
    """Check an MF4 file's data blocks; returns warnings and the byte offset of a truncation.

    Corrupted compressed blocks of sorted data groups are appended to ``damaged`` (when given)
    rather than raised.
    """
    size = path.stat().st_size
    warnings: list[str] = []
    truncated_at = None
    groups: dict[int, tuple[int, dict[int, Any]]] = {}
    for group in mdf.groups:
        address = group.data_group.data_block_addr
        if address:
            entry = groups.setdefault(address, (group.data_group.record_id_len, {}))
            entry[1][group.channel_group.record_id] = group.channel_group
    with open(path, "rb") as handle:
        for address, (id_length, channel_groups) in groups.items():
            blocks = _data_block_addresses(handle, address, size)
            record_size = None
            if id_length == 0 and len(channel_groups) == 1:  # sorted: fixed-size records
                cg = next(iter(channel_groups.values()))
                if not cg.flags & 1:
                    record_size = cg.samples_byte_nr + cg.invalidation_bytes_nr
            data_offset = 0  # bytes of the group's records before this block
            for number, block in enumerate(blocks, start=1):
                kind, length, _ = _block_header(handle, block)
                if not kind:
                    truncated_at = block if truncated_at is None else min(truncated_at, block)
                    continue
                if kind == b"##DZ":
                    checked = _inflate_check(handle, block, size)
                    if checked is None:  # its compressed bytes run past the end of the file
                        truncated_at = block if truncated_at is None else min(truncated_at, block)
                        continue
                    original_size, zip_size, reason = checked
                    if reason is not None:
                        text = (
                            f"{path}: compressed data block {number} (DZ block at byte {block}) "
                            f"{reason}"
                        )
                        usable = (
                            damaged is not None
                            and record_size
                            and data_offset % record_size == 0
                            and original_size % record_size == 0
                        )
                        if not usable:
                            raise CorruptFileError(text)
                        damaged.append(
                            DamagedBlock(
                                number,
                                block,
                                address,
                                data_offset // record_size,
                                original_size // record_size,
                                original_size,
                                zip_size,
                                text,
                            )
                        )
                    data_offset += original_size
                    continue
                if kind == b"##DT":
                    data_offset += max(0, length - 24)
                if kind != b"##DT":
                    continue
                # Unfinalised files leave the last DT block's length at its header size: the
                # records then run to the end of the file.
                end = size if (length <= 24 or block + length > size) else block + length
                if block + length > size and length > 24:
                    truncated_at = block + length if truncated_at is None else truncated_at
                if id_length and len(blocks) == 1:
                    cut = _walk_records(path, handle, block + 24, end, id_length, channel_groups)
                    if cut is not None:
                        truncated_at = cut
    return warnings, truncated_at


def _inflate_check(handle, block: int, size: int) -> tuple[int, int, str | None] | None:
    """A DZ block at byte ``block`` inflated: ``(original size, compressed size, what is wrong
    or None)``; None when its compressed bytes run past the file's ``size``."""
    handle.seek(block + 24)
    info = handle.read(_DZ_INFO.size)
    _, _, _, _, original_size, zip_size = _DZ_INFO.unpack(info)
    if block + 24 + _DZ_INFO.size + zip_size > size:
        return None
    compressed = handle.read(zip_size)
    reason = None
    try:
        inflated = zlib.decompress(compressed)
        if len(inflated) != original_size:
            reason = f"inflates to {len(inflated)} bytes, its header says {original_size}"
    except zlib.error as exc:
        reason = f"is corrupted: {exc}"
    return original_size, zip_size, reason


def _walk_records(path, handle, start: int, end: int, id_length: int, groups: dict) -> int | None:
    """Walk an unsorted record stream; the byte offset of a cut record, or None when intact."""
    handle.seek(start)
    data = handle.read(end - start)
    fmt = _ID_FORMATS[id_length]
    sizes = {
        rid: (None if cg.flags & 1 else id_length + cg.samples_byte_nr + cg.invalidation_bytes_nr)
        for rid, cg in groups.items()
    }
    unpack_id = struct.Struct(fmt).unpack_from
    unpack_length = struct.Struct("<I").unpack_from
    position, total, count = 0, len(data), 0
    while position < total:
        if position + id_length > total:
            return start + position
        record_id = unpack_id(data, position)[0]
        if record_id not in sizes:
            raise CorruptFileError(
                f"{path}, byte {start + position}: unknown record ID {record_id} in the data block "
                f"at byte {start - 24} ({count} records before it are intact); the data after "
                "this point is corrupted"
            )
        record_size = sizes[record_id]
        if record_size is None:  # variable-length signal data: ID, uint32 length, bytes
            if position + id_length + 4 > total:
                return start + position
            record_size = id_length + 4 + unpack_length(data, position + id_length)[0]
        if position + record_size > total:
            return start + position
        position += record_size
        count += 1
    return None


def _open_quietly(mdf_class, path: Path):
    """``(MDF, None)``, or ``(None, the problem)`` for a file asammdf cannot open. A half-built
    MDF object's ``__del__`` fails on a refused file and Python prints that foreign traceback on
    stderr ("Exception ignored in …"); it is collected here, with such reports of asammdf's
    own objects silenced (any other unraisable exception is reported as usual)."""
    import gc
    import sys

    previous = sys.unraisablehook

    def hook(unraisable) -> None:
        owner = getattr(unraisable.object, "__module__", "") or ""
        if not str(owner).startswith("asammdf"):
            previous(unraisable)

    sys.unraisablehook = hook
    try:
        try:
            return mdf_class(str(path)), None
        except CorruptFileError:
            raise
        except Exception as exc:
            problem = str(exc) or type(exc).__name__
        gc.collect()  # the half-built object goes now, while its report is silenced
        return None, problem
    finally:
        sys.unraisablehook = previous


def read_mf4(path: str | os.PathLike, strict: bool = False) -> TestLog:
    """An MF4 file: CAN bus logging groups become frames, other channels sampled channels."""
    from asammdf import MDF

    path = Path(path)
    mdf, problem = _open_quietly(MDF, path)
    if problem is not None:
        raise CorruptFileError(f"{path}: asammdf cannot open the file: {problem}") from None
    damaged: list[DamagedBlock] = []
    warnings, truncated_at = check_mf4(path, mdf, damaged)
    if not damaged:
        return _read_mdf(path, mdf, warnings, truncated_at, strict, {})
    if strict:
        raise CorruptFileError(f"{damaged[0].reason} (--strict)")
    mdf.close()
    import tempfile

    # asammdf reads a copy in which each corrupted block holds zeros; their records are dropped
    with tempfile.TemporaryDirectory(prefix="torsion-mf4-") as folder:
        patched = Path(folder) / path.name
        _patched_copy(path, patched, damaged)
        mdf = MDF(str(patched))
        try:
            lost: dict[int, list[tuple[int, int]]] = {}
            for block in damaged:
                lost.setdefault(block.group_address, []).append(
                    (block.first_record, block.first_record + block.records)
                )
            log = _read_mdf(path, mdf, warnings, truncated_at, strict, lost)
            for block in damaged:
                index = next(
                    i
                    for i, g in enumerate(mdf.groups)
                    if g.data_group.data_block_addr == block.group_address
                )
                times = np.asarray(mdf.get_master(index), dtype=np.float64)
                before = times[: block.first_record]
                last = f"{before[-1]:.6f} s" if len(before) else "none"
                log.warnings.append(
                    f"{block.reason}; its {block.records} records are left out, the other "
                    f"blocks are read; last good timestamp before it {last}"
                )
        finally:
            mdf.close()
    return log


def _patched_copy(path: Path, target: Path, damaged: list[DamagedBlock]) -> None:
    """A copy of ``path`` whose corrupted DZ blocks hold zlib-compressed zeros instead."""
    import shutil

    shutil.copyfile(path, target)
    with open(target, "r+b") as handle:
        for block in damaged:
            zeros = zlib.compress(bytes(block.original_size))
            if len(zeros) > block.zip_size:
                raise CorruptFileError(block.reason)
            handle.seek(block.address + 24 + 16)  # the DZ's compressed size field
            handle.write(struct.pack("<Q", len(zeros)))
            handle.write(zeros)


def _keep(count: int, ranges: list[tuple[int, int]]) -> np.ndarray | None:
    if not ranges:
        return None
    keep = np.ones(count, dtype=bool)
    for first, stop in ranges:
        keep[first:stop] = False
    return keep


def _read_mdf(path, mdf, warnings, truncated_at, strict, lost) -> TestLog:
    log = TestLog(source=str(path), warnings=warnings)
    start = getattr(mdf, "start_time", None)
    if start is not None:
        log.metadata["start_time_utc"] = start.isoformat()
    last_time = -np.inf
    frame_parts: list[dict[str, Any]] = []
    error_times: list[float] = []
    for index, group in enumerate(mdf.groups):
        names = [channel.name for channel in group.channels]
        ranges = lost.get(group.data_group.data_block_addr, [])
        if "CAN_DataFrame.ID" in names:
            part = _bus_frames(mdf, index)
            keep = _keep(len(part["time_s"]), ranges)
            if keep is not None:
                part = {
                    key: np.asarray(values)[keep[: len(values)]]
                    if key not in ("data", "channel")
                    else [v for v, k in zip(values, keep, strict=False) if k]
                    for key, values in part.items()
                }
            frame_parts.append(part)
            if len(part["time_s"]):
                last_time = max(last_time, float(part["time_s"].max()))
        elif "CAN_ErrorFrame" in names and group.channel_group.cycles_nr:
            error_times += list(mdf.get("CAN_ErrorFrame", group=index).timestamps)
        elif not any(n.startswith(("CAN_", "LIN_")) for n in names):
            for channel_index, name in enumerate(names):
                if channel_index == _master_index(group):
                    continue
                channel = _sampled(mdf, index, channel_index, name, log.warnings, path, ranges)
                if channel is not None:
                    log.channels[channel.name] = channel
                    last_time = max(last_time, channel.start_s + channel.duration_s)
    if frame_parts:
        frames = frames_table(
            np.concatenate([p["time_s"] for p in frame_parts]),
            np.concatenate([p["arbitration_id"] for p in frame_parts]),
            np.concatenate([p["is_extended"] for p in frame_parts]),
            np.concatenate([p["dlc"] for p in frame_parts]),
            [d for p in frame_parts for d in p["data"]],
            [c for p in frame_parts for c in p["channel"]],
        )
        frames, frame_warnings = check_frames(frames, str(path))
        log.can_frames = frames
        log.warnings += frame_warnings
    if error_times:
        log.warnings.append(
            f"{path}: {len(error_times)} error frames, first at {min(error_times):.6f} s"
        )
    if truncated_at is not None:
        text = (
            f"{path}: truncated at byte {truncated_at} of {path.stat().st_size}; read what is "
            f"intact up to the cut, last good timestamp {last_time:.6f} s"
        )
        if strict:
            raise CorruptFileError(text)
        log.warnings.append(text)
    return log


def _master_index(group: Any) -> int:
    for index, channel in enumerate(group.channels):
        if channel.channel_type == 2:  # master (time) channel
            return index
    return 0


def _bus_frames(mdf: Any, index: int) -> dict[str, Any]:
    names = {channel.name for channel in mdf.groups[index].channels}

    def samples(name: str) -> np.ndarray:
        # samples_only: a truncated file may hold one record fewer of the variable-length data
        # bytes than of the fixed fields; asammdf's full get() then refuses the channel.
        return np.asarray(mdf.get(name, group=index, samples_only=True)[0])

    time_s = np.asarray(mdf.get_master(index), dtype=np.float64)
    raw_id = samples("CAN_DataFrame.ID").astype(np.int64)
    dlc = samples("CAN_DataFrame.DLC").astype(np.int64)
    length = (
        samples("CAN_DataFrame.DataLength").astype(np.int64)
        if ("CAN_DataFrame.DataLength" in names)
        else dlc
    )
    payload = samples("CAN_DataFrame.DataBytes")
    if "CAN_DataFrame.IDE" in names:
        extended = samples("CAN_DataFrame.IDE").astype(bool)
    else:
        extended = (raw_id & 0x80000000).astype(bool) | (raw_id > 0x7FF)
    if "CAN_DataFrame.BusChannel" in names:
        bus = samples("CAN_DataFrame.BusChannel")
    else:
        bus = np.zeros(len(raw_id), dtype=np.int64)
    count = min(len(time_s), len(raw_id), len(dlc), len(length), len(payload), len(extended))
    if payload.dtype == object:
        data = [bytes(payload[i])[: length[i]] for i in range(count)]
    elif payload.ndim == 2 and payload.shape[1] > 0 and count > 0:
        # one bytes object per frame from the byte matrix in bulk (ingest.canblocks)
        from .canblocks import bytes_objects

        payload = np.ascontiguousarray(payload[:count].astype(np.uint8, copy=False))
        lengths = np.clip(length[:count], 0, payload.shape[1])
        data = bytes_objects(payload, lengths).tolist()
    else:
        payload = payload.astype(np.uint8, copy=False)
        data = [payload[i, : length[i]].tobytes() for i in range(count)]
    # the bus numbers as text, one str per distinct bus
    buses, which = np.unique(bus[:count], return_inverse=True)
    names = np.empty(len(buses), dtype=object)
    names[:] = [str(b) for b in buses]
    channel = names[which.ravel()].tolist()
    return {
        "time_s": time_s[:count],
        "arbitration_id": raw_id[:count] & 0x1FFFFFFF,
        "is_extended": extended[:count],
        # MF4 stores the DLC code; the frames table keeps the byte count it stands for
        "dlc": np.where(dlc[:count] > 8, length[:count], dlc[:count]),
        "data": data,
        "channel": channel,
    }


def _sampled(mdf, group, channel_index, name, warnings, path, lost=()) -> SampledChannel | None:
    signal = mdf.get(name, group=group, index=channel_index)
    samples = np.asarray(signal.samples)
    keep = _keep(len(samples), list(lost))
    if keep is not None:  # records of a corrupted block: left out (the gap is interpolated)
        signal.samples, signal.timestamps = samples[keep], np.asarray(signal.timestamps)[keep]
        samples = signal.samples
    if samples.ndim != 1 or samples.dtype.kind not in "fiu" or len(samples) < 2:
        return None
    times = np.asarray(signal.timestamps, dtype=np.float64)
    steps = np.diff(times)
    period = float(np.median(steps))
    if period <= 0:
        warnings.append(f"{path}: channel {name!r} has no increasing time base; left out")
        return None
    rate = 1.0 / period
    if abs(rate - round(rate)) < 1e-6 * rate:
        rate = float(round(rate))  # a logger's nominal rate, not its float64 reciprocal
    uniform_times = times[0] + np.arange(len(times)) * period
    deviation = np.max(np.abs(times - uniform_times))
    if deviation > 0.01 * period:
        warnings.append(
            f"{path}: channel {name!r} is not uniformly sampled (time base deviates up to "
            f"{deviation:.3g} s from {rate:.6g} Hz); resampled linearly to {rate:.6g} Hz"
        )
        samples = np.interp(uniform_times, times, samples.astype(np.float64))
    return SampledChannel(
        name=name,
        unit=signal.unit or "",
        start_s=float(times[0]),
        rate_hz=rate,
        data=samples.astype(np.float32, copy=False),
        meta={},
    )
