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
the raw messages carry their layout as the schema text. :class:`TestLogWriter` writes a log as
the data comes (bounded memory for any duration); :func:`write_testlog` writes a whole one. A
write is atomic (temporary file, then ``os.replace``). Reading is a single forward pass (what
``mcap``'s ``NonSeekingReader`` does), so a truncated file yields everything before the cut, with
a warning naming the file and the last good timestamp; a corrupted chunk is an error naming the
chunk and its byte offset.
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
import pandas as pd

from .errors import CorruptFileError, IngestError
from .types import EdgeChannel, SampledChannel, TestLog

FORMAT_NAME = "torsion-testlog"
FORMAT_VERSION = "2"  # 2: raw binary sample and edge payloads; 1: base64 in JSON (still read)
PROFILE = "torsion"
CHUNK_SAMPLES = 65536  # samples per sampled-channel message (1.28 s at 51.2 kHz, 256 KiB)
CHUNK_EDGES = 32768

SAMPLED_SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "torsion.SampledChunk",
    "description": "A contiguous chunk of a uniformly sampled channel.",
    "type": "object",
    "properties": {
        "name": {"type": "string", "description": "channel name, e.g. flywheel"},
        "unit": {"type": "string", "description": "unit of the samples: V, rpm, deg …"},
        "start_s": {"type": "number", "description": "time of this chunk's first sample [s]"},
        "rate_hz": {"type": "number", "description": "sample rate [Hz]"},
        "first_sample": {"type": "integer", "description": "index of the first sample"},
        "sample_count": {"type": "integer"},
        "data": {
            "type": "string",
            "contentEncoding": "base64",
            "description": "samples as little-endian IEEE 754 float32",
        },
    },
    "required": ["name", "unit", "start_s", "rate_hz", "first_sample", "sample_count", "data"],
}

EDGE_SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "torsion.EdgeChunk",
    "description": "Edge timestamps of a counter-type encoder card, one per tooth edge.",
    "type": "object",
    "properties": {
        "name": {"type": "string"},
        "first_edge": {"type": "integer"},
        "edge_count": {"type": "integer"},
        "edge_times_s": {
            "type": "string",
            "contentEncoding": "base64",
            "description": "edge times [s] as little-endian IEEE 754 float64",
        },
    },
    "required": ["name", "first_edge", "edge_count", "edge_times_s"],
}

CAN_SCHEMA = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "torsion.CanFrame",
    "description": "One CAN data frame.",
    "type": "object",
    "properties": {
        "time_s": {"type": "number", "description": "receive time [s]"},
        "arbitration_id": {"type": "integer", "description": "11- or 29-bit identifier"},
        "is_extended": {"type": "boolean"},
        "dlc": {"type": "integer", "description": "data length [bytes]"},
        "data": {"type": "string", "description": "data bytes as hexadecimal text"},
        "channel": {"type": "string", "description": "bus / interface name"},
    },
    "required": ["time_s", "arbitration_id", "is_extended", "dlc", "data"],
}


# Raw binary payloads (format version 2). Message encoding and schema encoding "torsion.raw"; the
# schema data is the layout below as UTF-8 text; the channel's MCAP metadata holds name and unit.
RAW_ENCODING = "torsion.raw"
RAW_MAGIC_SAMPLED = b"TSC2"
RAW_MAGIC_EDGES = b"TEC2"
RAW_SAMPLED_HEADER = struct.Struct("<4sHHQQdd")  # 40 bytes
RAW_EDGES_HEADER = struct.Struct("<4sHHQQ")  # 24 bytes
RAW_FLOAT32, RAW_FLOAT64 = 1, 2
RAW_SAMPLED_LAYOUT = (
    "torsion.SampledChunkRaw v2, little-endian: magic 4s 'TSC2', version u16 (2), sample type "
    "u16 (1 float32, 2 float64), first_sample u64, sample_count u64, start_s f64, rate_hz f64 "
    "(40 bytes), then sample_count samples. Channel metadata: name, unit."
)
RAW_EDGES_LAYOUT = (
    "torsion.EdgeChunkRaw v2, little-endian: magic 4s 'TEC2', version u16 (2), reserved u16 (0), "
    "first_edge u64, edge_count u64 (24 bytes), then edge_count float64 edge times [s]. Channel "
    "metadata: name."
)


def _log_time(time_s: float) -> int:
    return max(0, round(time_s * 1e9))


def _encode_metadata(values: dict[str, Any]) -> dict[str, str]:
    try:
        return {str(k): json.dumps(v) for k, v in values.items()}
    except TypeError as exc:
        raise IngestError(f"metadata must be JSON-serialisable: {exc}") from exc


def _decode_metadata(values: dict[str, str]) -> dict[str, Any]:
    decoded = {}
    for key, text in values.items():
        try:
            decoded[key] = json.loads(text)
        except json.JSONDecodeError:
            decoded[key] = text  # written by another tool: keep the text
    return decoded


class TestLogWriter:
    """Write an MCAP test log as the data comes: metadata and channels first, then samples and
    edges appended in pieces of any length (written in chunks of :data:`CHUNK_SAMPLES`), so the
    memory does not grow with the duration. Atomic: the file appears at ``path`` on
    :meth:`close` (a temporary file until then; removed if the writer is abandoned by an error).

    ``channels``: name -> (unit, rate_hz, start_s, sensor meta); ``edges``: name -> sensor meta.
    ``payload``: ``"raw"`` (format version 2, the default) or ``"json"`` (version 1).
    """

    def __init__(
        self,
        path: str | os.PathLike,
        metadata: dict[str, Any],
        channels: dict[str, tuple[str, float, float, dict]],
        edges: dict[str, dict] | None = None,
        payload: str = "raw",
    ):
        from mcap.well_known import MessageEncoding, SchemaEncoding
        from mcap.writer import CompressionType, Writer

        if payload not in ("raw", "json"):
            raise IngestError(f"test-log payload {payload!r}: expected raw or json")
        self.path = Path(path)
        self.payload = payload
        self.path.parent.mkdir(parents=True, exist_ok=True)
        from torsion.fileio import temp_name

        self._handle = open(temp_name(self.path), "xb")  # closed in close() or _abandon()
        try:
            # zstd chunks (raw float samples compress little, but CAN frames and metadata do)
            self._writer = writer = Writer(self._handle, compression=CompressionType.ZSTD)
            writer.start(profile=PROFILE, library="torsion-workbench")
            # Metadata first, so that a file cut short still carries it.
            version = FORMAT_VERSION if payload == "raw" else "1"
            writer.add_metadata("torsion.format", {"format": FORMAT_NAME, "version": version})
            writer.add_metadata("torsion.test", _encode_metadata(metadata))
            edges = edges or {}
            for kind, table in (
                ("sampled", {n: c[3] for n, c in channels.items()}),
                ("edges", edges),
            ):
                for name, meta in table.items():
                    record = {"channel": name, "kind": kind, **meta}
                    writer.add_metadata("torsion.sensor", _encode_metadata(record))
            if payload == "raw":
                sampled_schema = writer.register_schema(
                    "torsion.SampledChunkRaw", RAW_ENCODING, RAW_SAMPLED_LAYOUT.encode()
                )
                edge_schema = writer.register_schema(
                    "torsion.EdgeChunkRaw", RAW_ENCODING, RAW_EDGES_LAYOUT.encode()
                )
                encoding = RAW_ENCODING
            else:

                def schema(definition: dict) -> int:
                    return writer.register_schema(
                        definition["title"],
                        SchemaEncoding.JSONSchema,
                        json.dumps(definition).encode(),
                    )

                sampled_schema, edge_schema = schema(SAMPLED_SCHEMA), schema(EDGE_SCHEMA)
                encoding = MessageEncoding.JSON
            self._channels = {}
            for name, (unit, rate_hz, start_s, _) in channels.items():
                channel_id = writer.register_channel(
                    f"/channels/{name}", encoding, sampled_schema, {"name": name, "unit": unit}
                )
                self._channels[name] = [channel_id, unit, float(rate_hz), float(start_s), 0, []]
            self._edges = {}
            for name in edges:
                channel_id = writer.register_channel(
                    f"/edges/{name}", encoding, edge_schema, {"name": name}
                )
                self._edges[name] = [channel_id, 0, []]
            self._schema = schema if payload == "json" else None
        except BaseException:
            self._abandon()
            raise

    # ---- data
    def append(self, name: str, samples: np.ndarray) -> None:
        """Append samples to sampled channel ``name`` (written out in full chunks)."""
        state = self._channels[name]
        state[5].append(np.ascontiguousarray(samples, dtype="<f4"))
        if sum(len(p) for p in state[5]) >= CHUNK_SAMPLES:
            self._flush_channel(name, final=False)

    def append_edges(self, name: str, times_s: np.ndarray) -> None:
        state = self._edges[name]
        state[2].append(np.ascontiguousarray(times_s, dtype="<f8"))
        if sum(len(p) for p in state[2]) >= CHUNK_EDGES:
            self._flush_edges(name, final=False)

    def _flush_channel(self, name: str, final: bool) -> None:
        channel_id, unit, rate, start, written, pending = self._channels[name]
        data = np.concatenate(pending) if pending else np.empty(0, "<f4")
        cut = len(data) if final else len(data) - len(data) % CHUNK_SAMPLES
        # an empty channel still gets one (empty) message, so that it exists in the file
        stop = 1 if final and written == 0 and cut == 0 else cut
        for first in range(0, stop, CHUNK_SAMPLES):
            piece = data[first : min(first + CHUNK_SAMPLES, cut)]
            index = written + first
            start_s = start if index == 0 else start + index / rate
            stamp = _log_time(start_s)
            if self.payload == "raw":
                header = RAW_SAMPLED_HEADER.pack(
                    RAW_MAGIC_SAMPLED, 2, RAW_FLOAT32, index, len(piece), start_s, rate
                )
                message = header + piece.tobytes()
            else:
                message = json.dumps(
                    {
                        "name": name,
                        "unit": unit,
                        "start_s": start_s,
                        "rate_hz": rate,
                        "first_sample": index,
                        "sample_count": len(piece),
                        "data": base64.b64encode(piece.tobytes()).decode("ascii"),
                    }
                ).encode()
            self._writer.add_message(channel_id, stamp, message, stamp)
        self._channels[name][4] = written + cut
        self._channels[name][5] = [data[cut:]] if cut < len(data) else []

    def _flush_edges(self, name: str, final: bool) -> None:
        channel_id, written, pending = self._edges[name]
        times = np.concatenate(pending) if pending else np.empty(0, "<f8")
        cut = len(times) if final else len(times) - len(times) % CHUNK_EDGES
        stop = 1 if final and written == 0 and cut == 0 else cut
        for first in range(0, stop, CHUNK_EDGES):
            piece = times[first : min(first + CHUNK_EDGES, cut)]
            index = written + first
            stamp = _log_time(float(piece[0])) if len(piece) else 0
            if self.payload == "raw":
                message = (
                    RAW_EDGES_HEADER.pack(RAW_MAGIC_EDGES, 2, 0, index, len(piece))
                    + piece.tobytes()
                )
            else:
                message = json.dumps(
                    {
                        "name": name,
                        "first_edge": index,
                        "edge_count": len(piece),
                        "edge_times_s": base64.b64encode(piece.tobytes()).decode("ascii"),
                    }
                ).encode()
            self._writer.add_message(channel_id, stamp, message, stamp)
        self._edges[name][1] = written + cut
        self._edges[name][2] = [times[cut:]] if cut < len(times) else []

    def can_frames(self, frames: pd.DataFrame) -> None:
        """Write CAN frames (JSON ``torsion.CanFrame`` messages, in either payload)."""
        if frames is None or not len(frames):
            return
        from mcap.well_known import SchemaEncoding

        schema_id = self._writer.register_schema(
            CAN_SCHEMA["title"], SchemaEncoding.JSONSchema, json.dumps(CAN_SCHEMA).encode()
        )
        _write_frames(self._writer, schema_id, frames)

    def append_frames(self, frames: pd.DataFrame) -> None:
        """Append CAN frames as they come (one ``/can`` channel for every call)."""
        if frames is None or not len(frames):
            return
        if getattr(self, "_can_channel", None) is None:
            from mcap.well_known import MessageEncoding, SchemaEncoding

            schema_id = self._writer.register_schema(
                CAN_SCHEMA["title"], SchemaEncoding.JSONSchema, json.dumps(CAN_SCHEMA).encode()
            )
            self._can_channel = self._writer.register_channel(
                "/can", MessageEncoding.JSON, schema_id
            )
        _write_frames(self._writer, None, frames, self._can_channel)

    # ---- end
    def close(self) -> Path:
        try:
            for name in self._channels:
                self._flush_channel(name, final=True)
            for name in self._edges:
                self._flush_edges(name, final=True)
            self._writer.finish()
            self._handle.close()
            umask = os.umask(0)  # the temporary file is 0600; give it a normal file's permissions
            os.umask(umask)
            os.chmod(self._handle.name, 0o666 & ~umask)
            os.replace(self._handle.name, self.path)
        except BaseException:
            self._abandon()
            raise
        return self.path

    def _abandon(self) -> None:
        self._handle.close()
        Path(self._handle.name).unlink(missing_ok=True)

    def __enter__(self) -> TestLogWriter:
        return self

    def __exit__(self, kind, value, traceback) -> None:
        if kind is None:
            self.close()
        else:
            self._abandon()


def write_testlog(path: str | os.PathLike, testlog: TestLog, payload: str = "raw") -> Path:
    """Write a :class:`TestLog` as an MCAP test log, atomically. Returns the path.
    ``payload``: ``"raw"`` binary samples (format version 2) or ``"json"`` (version 1)."""
    channels = {
        name: (c.unit, c.rate_hz, c.start_s, c.meta) for name, c in testlog.channels.items()
    }
    edges = {name: e.meta for name, e in testlog.edges.items()}
    with TestLogWriter(path, testlog.metadata, channels, edges, payload) as writer:
        for name, channel in testlog.channels.items():
            writer.append(name, channel.data)
        for name, edge in testlog.edges.items():
            writer.append_edges(name, edge.edge_times_s)
        writer.can_frames(testlog.can_frames)
    return Path(path)


def _write_frames(writer: Any, schema_id, frames: pd.DataFrame, channel_id=None) -> None:
    from mcap.well_known import MessageEncoding

    if channel_id is None:
        channel_id = writer.register_channel("/can", MessageEncoding.JSON, schema_id)
    channels = frames["channel"] if "channel" in frames else [""] * len(frames)
    for t, ident, extended, dlc, data, bus in zip(
        frames["time_s"].to_numpy(dtype=float),
        frames["arbitration_id"].to_numpy(dtype=np.int64),
        frames["is_extended"].to_numpy(dtype=bool),
        frames["dlc"].to_numpy(dtype=np.int64),
        frames["data"],
        channels,
        strict=True,
    ):
        text = (
            f'{{"time_s": {float(t)!r}, "arbitration_id": {int(ident)}, '
            f'"is_extended": {"true" if extended else "false"}, "dlc": {int(dlc)}, '
            f'"data": "{bytes(data).hex().upper()}", "channel": {json.dumps(str(bus))}}}'
        )
        stamp = _log_time(float(t))
        writer.add_message(channel_id, stamp, text.encode(), stamp)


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
        raise IngestError(f"{path}: file not found")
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
