"""The workbench's test-log format: an MCAP file (see ``docs/formats.md``).

- Sampled channels as chunks on topic ``/channels/<name>``: format version 2 writes them as raw
  binary messages (schema ``torsion.SampledChunkRaw``, a fixed 40-byte little-endian header and
  the samples as little-endian float32, see :data:`RAW_SAMPLED_LAYOUT`); version 1 wrote JSON
  messages (``torsion.SampledChunk``: start time, rate, unit, first sample, base64 samples), which
  the reader still reads.
- Encoder edge timestamps on ``/edges/<name>`` (``torsion.EdgeChunkRaw`` or, version 1, the JSON
  ``torsion.EdgeChunk``; float64).
- CAN frames on ``/can`` (``torsion.CanFrame``), one message per frame.
- Sensor metadata (location, teeth per revolution …) as ``torsion.sensor`` metadata records, one per
  channel; test metadata (vehicle, gear, load, throttle …) as one ``torsion.test`` record. Metadata
  values are JSON-encoded text, so numbers and strings round-trip with their types.

JSON messages use JSON schemas, so Foxglove, ``mcap`` tools and ``rerun mcap convert`` read them;
the raw messages carry their layout as the schema text (both: :mod:`ingest.testlog_format`).

This module reads the format: :func:`read_testlog` a whole log, :func:`iter_channel_chunks` one
channel chunk by chunk. Reading is a single forward pass (what ``mcap``'s ``NonSeekingReader``
does), so a truncated file yields everything before the cut, with a warning naming the file and
the last good timestamp; a corrupted chunk is an error naming the chunk and its byte offset.
Writing is :mod:`ingest.testlog_writer` (its :class:`TestLogWriter` writes a log as the data
comes, in bounded memory; :func:`write_testlog` a whole one; atomically), whose names, and the
format's, are importable from here too.
"""

from __future__ import annotations

import base64
import json
import os
import re
import struct
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np

from .errors import CorruptFileError, IngestError

# the format's names and the writer's, importable from here as before the split (issue 29)
from .testlog_format import (
    CAN_SCHEMA,
    EDGE_SCHEMA,
    FORMAT_NAME,
    FORMAT_VERSION,
    PROFILE,
    RAW_EDGES_HEADER,
    RAW_EDGES_LAYOUT,
    RAW_ENCODING,
    RAW_FLOAT32,
    RAW_FLOAT64,
    RAW_MAGIC_EDGES,
    RAW_MAGIC_SAMPLED,
    RAW_SAMPLED_HEADER,
    RAW_SAMPLED_LAYOUT,
    SAMPLED_SCHEMA,
)
from .testlog_writer import CHUNK_EDGES, CHUNK_SAMPLES, TestLogWriter, write_testlog
from .types import EdgeChannel, SampledChannel, TestLog


def _decode_metadata(values: dict[str, str]) -> dict[str, Any]:
    decoded = {}
    for key, text in values.items():
        try:
            decoded[key] = json.loads(text)
        except json.JSONDecodeError:
            decoded[key] = text  # written by another tool: keep the text
    return decoded


def _records(path: Path, warnings: list[str], last_time: list[float]) -> Iterator[Any]:
    """Records of an MCAP file in file order, chunks broken up here to name a corrupted one."""
    import struct

    from mcap.exceptions import EndOfFile, InvalidMagic, McapError
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader

    with open(path, "rb") as handle:
        reader = StreamReader(handle, emit_chunks=True, validate_crcs=True)
        chunk_number, offset = 0, 0
        records = reader.records
        while True:
            try:
                record = next(records)
            except StopIteration:
                return
            except InvalidMagic as exc:
                if offset == 0:
                    raise CorruptFileError(
                        f"{path}: not an MCAP file (bad magic bytes at byte 0)"
                    ) from exc
                _truncated(path, offset, warnings, last_time)  # footer magic cut off
                return
            except (EndOfFile, McapError, EOFError, ValueError, struct.error) as exc:
                if isinstance(exc, EndOfFile) or handle.tell() >= path.stat().st_size:
                    _truncated(path, offset, warnings, last_time)
                    return
                raise CorruptFileError(
                    f"{path}, byte {offset}: unreadable record after chunk {chunk_number}: {exc}"
                ) from exc
            end = handle.tell()
            if isinstance(record, Chunk):
                chunk_number += 1
                try:
                    inner = _chunk_records(record)
                except Exception as exc:  # zstd/lz4 errors, CRC mismatch: lose this chunk only
                    last = f"{last_time[0]:.6f} s" if np.isfinite(last_time[0]) else "none"
                    warnings.append(
                        f"{path}: compressed chunk {chunk_number} at byte {offset} (messages "
                        f"{record.message_start_time / 1e9:.6f} s to "
                        f"{record.message_end_time / 1e9:.6f} s) is corrupted ({exc}); its "
                        "messages are left out, the other chunks are read; last good timestamp "
                        f"before it {last}"
                    )
                    offset = end
                    continue
                yield from inner
            else:
                yield record
            offset = end


_RECORD_HEAD = struct.Struct("<BQ")  # opcode, length
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time


def _chunk_records(chunk) -> list:
    """The records of an MCAP chunk, as ``mcap.stream_reader.breakup_chunk(chunk,
    validate_crc=True)`` gives them, its messages read by one ``struct`` call each instead of
    five reads of a stream (a third of a sample log's read, issue 29). Schemas and channels are
    mcap's own reads; a chunk this walk cannot read whole (an unknown compression, a bad CRC,
    a record cut short) is given to ``breakup_chunk``, so its records or its error are mcap's."""
    import zlib
    from io import BytesIO

    from mcap.data_stream import ReadDataStream
    from mcap.records import Channel, Message, Schema
    from mcap.stream_reader import breakup_chunk

    try:
        if chunk.compression == "zstd":
            import zstandard

            data = zstandard.decompress(chunk.data, chunk.uncompressed_size)
        elif chunk.compression == "lz4":
            import lz4.frame

            data = lz4.frame.decompress(chunk.data)
        elif chunk.compression == "":
            data = chunk.data
        else:
            raise ValueError(f"compression {chunk.compression!r}")
        if chunk.uncompressed_crc != 0 and zlib.crc32(data) != chunk.uncompressed_crc:
            raise ValueError("CRC mismatch")
        records: list = []
        end, pos = len(data), 0
        while pos < end:
            opcode, length = _RECORD_HEAD.unpack_from(data, pos)
            body = pos + _RECORD_HEAD.size
            if opcode == 0x05 and length >= _MESSAGE_HEAD.size:  # Message
                channel_id, sequence, log_time, publish_time = _MESSAGE_HEAD.unpack_from(data, body)
                if body + length > end:
                    raise ValueError("a message cut short")  # mcap's own read decides
                payload = data[body + _MESSAGE_HEAD.size : body + length]
                records.append(Message(channel_id, log_time, payload, publish_time, sequence))
                pos = body + length
            elif opcode in (0x03, 0x04):  # Schema, Channel: read as mcap reads them
                stream = ReadDataStream(BytesIO(data[body:]))
                records.append((Schema if opcode == 0x03 else Channel).read(stream))
                pos = body + stream.count
            elif opcode == 0x05:
                raise ValueError("a message shorter than its header")
            else:
                if body + length > end:
                    raise ValueError("a record cut short")
                pos = body + length
        return records
    except Exception:
        return breakup_chunk(chunk, validate_crc=True)


def _truncated(path: Path, offset: int, warnings: list[str], last_time: list[float]) -> None:
    last = f"{last_time[0]:.6f} s" if np.isfinite(last_time[0]) else "none"
    warnings.append(
        f"{path}: truncated after byte {offset} of {path.stat().st_size}; read every complete "
        f"record before the cut, last good timestamp {last}"
    )


def read_testlog(path: str | os.PathLike, samples: bool = True) -> TestLog:
    """Read an MCAP test log (or any MCAP file with JSON CAN-frame messages) into a TestLog.

    With ``samples=False`` the sampled channels come without their data (``data`` empty,
    ``meta["streamed_from"]`` the file, ``meta["samples"]`` their length), for files larger than
    memory: read each one later chunk by chunk with :func:`iter_channel_chunks`.
    """
    from mcap.records import Channel, Message, Metadata, Schema

    path = Path(path)
    if not path.is_file():
        from .readers import not_a_file

        raise IngestError(not_a_file(Path(path)))
    log = TestLog(source=str(path))
    schemas: dict[int, str] = {}
    topics: dict[int, tuple[str, str]] = {}
    names: dict[int, tuple[str, str]] = {}  # raw channels: id -> (name, unit)
    sensors: dict[str, dict] = {}
    found = _Messages(samples)
    for record in _records(path, log.warnings, found.last_time):
        if isinstance(record, Schema):
            schemas[record.id] = record.name
        elif isinstance(record, Channel):
            topics[record.id] = (record.topic, schemas.get(record.schema_id, ""))
            names[record.id] = (
                record.metadata.get("name", record.topic.rsplit("/", 1)[-1]),
                record.metadata.get("unit", ""),
            )
        elif isinstance(record, Metadata):
            values = _decode_metadata(record.metadata)
            if record.name == "torsion.test":
                log.metadata.update(values)
            elif record.name == "torsion.sensor":
                sensors[str(values.pop("channel", ""))] = values
        elif isinstance(record, Message):
            topic, schema_name = topics.get(record.channel_id, ("", ""))
            found.add(record, topic, schema_name, names.get(record.channel_id))
    for topic, count in found.skipped.items():
        log.warnings.append(f"{path}: {count} messages on topic {topic!r} not understood, skipped")
    for name, chunks in found.sampled.items():
        meta = sensors.pop(name, {})
        if samples:
            log.channels[name] = _join_sampled(path, name, chunks, meta, log.warnings)
        else:
            log.channels[name] = _streamed_channel(path, name, chunks, meta)
    for name, chunks in found.edges.items():
        chunks.sort(key=lambda c: c["first_edge"])
        times = [_payload(c["edge_times_s"], "<f8") for c in chunks]
        meta = sensors.pop(name, {})
        meta.pop("kind", None)
        log.edges[name] = EdgeChannel(
            name=name, edge_times_s=np.concatenate(times).astype(np.float64), meta=meta
        )
    if found.frames:
        from .frames import check_frames, frames_table

        table = frames_table(*zip(*found.frames, strict=True))
        table, frame_warnings = check_frames(table, str(path))
        log.can_frames = table
        log.warnings += frame_warnings
    return log


class _Messages:
    """The messages of an MCAP test log, by kind: sampled chunks, edge chunks and CAN frames per
    channel, the ones not understood counted per topic, and the latest time seen."""

    RAW = ("torsion.SampledChunkRaw", "torsion.EdgeChunkRaw")
    JSON_CHUNKS = ("torsion.SampledChunk", "torsion.EdgeChunk")

    def __init__(self, samples: bool):
        self.samples = samples
        self.sampled: dict[str, list[dict]] = {}
        self.edges: dict[str, list[dict]] = {}
        self.frames: list[tuple] = []
        self.skipped: dict[str, int] = {}
        self.last_time = [-np.inf]

    def add(self, record, topic: str, schema_name: str, name_unit) -> None:
        if schema_name in self.RAW:
            try:
                body = _raw_body(record.data, schema_name, *name_unit)
            except (ValueError, TypeError):
                self.skipped[topic] = self.skipped.get(topic, 0) + 1
                return
            kind = "sampled" if schema_name == "torsion.SampledChunkRaw" else "edges"
            self._chunk(kind, body, record.log_time, empty=b"")
            return
        if schema_name not in self.JSON_CHUNKS:
            frame = _written_frame(record.data)
            if frame is not None:  # the workbench's own frame text: read without json
                self.frames.append(frame)
                self.last_time[0] = max(self.last_time[0], frame[0])
                return
        try:
            body = json.loads(record.data)
        except (json.JSONDecodeError, UnicodeDecodeError):
            self.skipped[topic] = self.skipped.get(topic, 0) + 1
            return
        if schema_name == "torsion.SampledChunk":
            self._chunk("sampled", body, record.log_time, empty="")  # keep the header only
        elif schema_name == "torsion.EdgeChunk":
            self._chunk("edges", body, record.log_time, empty="")
        elif isinstance(body, dict) and _looks_like_frame(body):
            self.frames.append(_frame_from_json(body, record.log_time))
            self.last_time[0] = max(self.last_time[0], self.frames[-1][0])
        else:
            self.skipped[topic] = self.skipped.get(topic, 0) + 1

    def _chunk(self, kind: str, body: dict, log_time: int, empty) -> None:
        if kind == "sampled":
            if not self.samples:
                body["data"] = empty
            self.sampled.setdefault(body["name"], []).append(body)
            end = body["start_s"] + body["sample_count"] / body["rate_hz"]
        else:
            self.edges.setdefault(body["name"], []).append(body)
            end = log_time / 1e9
        self.last_time[0] = max(self.last_time[0], end)


def _streamed_channel(path: Path, name: str, chunks: list[dict], meta: dict) -> SampledChannel:
    """A sampled channel without its data: read later chunk by chunk (``read_testlog``'s
    ``samples=False``)."""
    meta.pop("kind", None)
    first = min(chunks, key=lambda c: c["first_sample"])
    return SampledChannel(
        name=name,
        unit=first["unit"],
        start_s=float(first["start_s"]),
        rate_hz=float(first["rate_hz"]),
        data=np.empty(0, dtype=np.float32),
        meta={
            **meta,
            "streamed_from": str(path),
            "samples": int(sum(c["sample_count"] for c in chunks)),
        },
    )


def _payload(data, dtype: str) -> np.ndarray:
    """The samples of a chunk: raw (already an array) or base64 text (format version 1)."""
    if isinstance(data, np.ndarray):
        return data
    return np.frombuffer(base64.b64decode(data), dtype=dtype)


def _raw_body(data: bytes, schema_name: str, name: str, unit: str) -> dict:
    """A raw (format version 2) message as the JSON chunk's dict, samples as an array view."""
    if schema_name == "torsion.SampledChunkRaw":
        magic, _, kind, first, count, start_s, rate_hz = RAW_SAMPLED_HEADER.unpack_from(data)
        if magic != RAW_MAGIC_SAMPLED or kind not in (RAW_FLOAT32, RAW_FLOAT64):
            raise ValueError("not a raw sampled chunk")
        dtype = "<f4" if kind == RAW_FLOAT32 else "<f8"
        samples = np.frombuffer(data, dtype=dtype, count=count, offset=RAW_SAMPLED_HEADER.size)
        return {
            "name": name,
            "unit": unit,
            "start_s": start_s,
            "rate_hz": rate_hz,
            "first_sample": first,
            "sample_count": count,
            "data": samples,
            "dtype": dtype,
        }
    magic, _, _, first, count = RAW_EDGES_HEADER.unpack_from(data)
    if magic != RAW_MAGIC_EDGES:
        raise ValueError("not a raw edge chunk")
    times = np.frombuffer(data, dtype="<f8", count=count, offset=RAW_EDGES_HEADER.size)
    return {"name": name, "first_edge": first, "edge_count": count, "edge_times_s": times}


_NUMBER = rb"(-?(?:0|[1-9][0-9]{0,17})(?:\.[0-9]{1,40})?(?:[eE][-+]?[0-9]{1,4})?)"
_INTEGER = rb"(0|[1-9][0-9]{0,17})"
# a CAN frame exactly as the workbench writes it (``_write_frames``): JSON whose every value this
# pattern pins down (numbers of JSON's grammar, short enough for float() and int(); upper-case
# hex; a channel name of printable ASCII without quotes or escapes)
_WRITTEN_FRAME = re.compile(
    rb'\{"time_s": ' + _NUMBER + rb', "arbitration_id": ' + _INTEGER
    + rb', "is_extended": (true|false), "dlc": ' + _INTEGER
    + rb', "data": "((?:[0-9A-F]{2})*)", "channel": "([ !#-\[\]-~]*)"\}'
)  # fmt: skip


def _written_frame(data: bytes) -> tuple | None:
    """The frame tuple of :func:`_frame_from_json` for a message in the workbench's own frame
    text, read by one regular expression (half the time of ``json.loads`` and the dict, issue
    29): the same numbers, since ``json`` reads those very texts with ``float`` and ``int``;
    None for any other text (read by ``json``)."""
    match = _WRITTEN_FRAME.fullmatch(data)
    if match is None:
        return None
    time_s, ident, extended, dlc, payload, channel = match.groups()
    return (
        float(time_s),
        int(ident) & 0x1FFFFFFF,
        extended == b"true",
        int(dlc),
        bytes.fromhex(payload.decode("ascii")),
        channel.decode("ascii"),
    )


def _looks_like_frame(body: dict) -> bool:
    return ("arbitration_id" in body or "id" in body) and "data" in body


def _frame_from_json(body: dict, log_time: int) -> tuple:
    data = body["data"]
    if isinstance(data, list):
        payload = bytes(data)
    else:
        try:
            payload = bytes.fromhex(data)
        except ValueError:
            payload = base64.b64decode(data)
    ident = int(body.get("arbitration_id", body.get("id", 0)))
    extended = bool(body.get("is_extended", body.get("is_extended_id", ident > 0x7FF)))
    return (
        float(body.get("time_s", log_time / 1e9)),
        ident & 0x1FFFFFFF,
        extended,
        int(body.get("dlc", len(payload))),
        payload,
        str(body.get("channel", "")),
    )


def _join_sampled(path, name, chunks, meta, warnings) -> SampledChannel:
    chunks.sort(key=lambda c: c["first_sample"])
    first = chunks[0]
    pieces, expected = [], 0
    for chunk in chunks:
        if chunk["first_sample"] != expected:
            warnings.append(
                f"{path}: channel {name!r} has a gap: samples {expected} to "
                f"{chunk['first_sample'] - 1} missing; data after the gap left out"
            )
            break
        piece = _payload(chunk["data"], chunk.get("dtype", "<f4"))
        pieces.append(piece)
        expected += len(piece)
    meta = dict(meta)
    meta.pop("kind", None)
    data = np.concatenate(pieces) if pieces else np.empty(0, dtype=np.float32)
    return SampledChannel(
        name=name,
        unit=first["unit"],
        start_s=float(first["start_s"]),
        rate_hz=float(first["rate_hz"]),
        data=data.astype(np.float32, copy=False),  # a float32 channel is not copied again
        meta=meta,
    )


def iter_channel_chunks(path: str | os.PathLike, name: str) -> Iterator[SampledChannel]:
    """Stream one sampled channel of a test log chunk by chunk (for files larger than memory).

    Yields :class:`SampledChannel` pieces in file order; chunks of one channel are written in time
    order, so pieces are contiguous unless the file is damaged (then reading stops at the gap).
    """
    from mcap.records import Channel, Message, Schema

    path = Path(path)
    warnings: list[str] = []
    schemas: dict[int, str] = {}
    wanted: dict[int, tuple[str, str]] = {}
    expected = 0
    for record in _records(path, warnings, [-np.inf]):
        if isinstance(record, Schema):
            schemas[record.id] = record.name
        elif isinstance(record, Channel):
            if record.topic == f"/channels/{name}":
                wanted[record.id] = (
                    schemas.get(record.schema_id, ""),
                    record.metadata.get("unit", ""),
                )
        elif isinstance(record, Message) and record.channel_id in wanted:
            schema_name, unit = wanted[record.channel_id]
            if schema_name == "torsion.SampledChunkRaw":
                body = _raw_body(record.data, schema_name, name, unit)
            else:
                body = json.loads(record.data)
            if body["first_sample"] != expected:
                return
            data = _payload(body["data"], body.get("dtype", "<f4"))
            expected += len(data)
            yield SampledChannel(name, body["unit"], body["start_s"], body["rate_hz"], data)


__all__ = [
    "CAN_SCHEMA",
    "CHUNK_EDGES",
    "CHUNK_SAMPLES",
    "EDGE_SCHEMA",
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "PROFILE",
    "RAW_EDGES_HEADER",
    "RAW_EDGES_LAYOUT",
    "RAW_ENCODING",
    "RAW_FLOAT32",
    "RAW_FLOAT64",
    "RAW_MAGIC_EDGES",
    "RAW_MAGIC_SAMPLED",
    "RAW_SAMPLED_HEADER",
    "RAW_SAMPLED_LAYOUT",
    "SAMPLED_SCHEMA",
    "TestLogWriter",
    "iter_channel_chunks",
    "read_testlog",
    "write_testlog",
]
