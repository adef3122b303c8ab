"""The workbench's test-log format: an MCAP file (see ``docs/formats.md``).

- Sampled channels as chunks on topic ``/channels/<name>`` (schema ``torsion.SampledChunk``): start
  time, sample rate, unit, index of the first sample and the samples as little-endian float32,
  base64-encoded in a JSON message.
- Encoder edge timestamps on ``/edges/<name>`` (``torsion.EdgeChunk``, float64).
- CAN frames on ``/can`` (``torsion.CanFrame``), one message per frame.
- Sensor metadata (location, teeth per revolution …) as ``torsion.sensor`` metadata records, one per
  channel; test metadata (vehicle, gear, load, throttle …) as one ``torsion.test`` record. Metadata
  values are JSON-encoded text, so numbers and strings round-trip with their types.

Messages use JSON encoding with JSON schemas, so Foxglove, ``mcap`` tools and ``rerun mcap
convert`` read them. A write is atomic (temporary file, then ``os.replace``). Reading is a single
forward pass (what ``mcap``'s ``NonSeekingReader`` does), so a truncated file yields everything
before the cut, with a warning naming the file and the last good timestamp; a corrupted chunk is an
error naming the chunk and its byte offset.
"""

from __future__ import annotations

import base64
import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .errors import CorruptFileError, IngestError
from .types import EdgeChannel, SampledChannel, TestLog

FORMAT_NAME = "torsion-testlog"
FORMAT_VERSION = "1"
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


def write_testlog(path: str | os.PathLike, testlog: TestLog) -> Path:
    """Write a :class:`TestLog` as an MCAP test log, atomically. Returns the path."""
    from mcap.well_known import MessageEncoding, SchemaEncoding
    from mcap.writer import CompressionType, Writer

    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    from torsion.fileio import temp_name

    handle = open(temp_name(path), "xb")
    try:
        writer = Writer(handle, compression=CompressionType.ZSTD)
        writer.start(profile=PROFILE, library="torsion-workbench")
        # Metadata first, so that a file cut short still carries it.
        writer.add_metadata("torsion.format", {"format": FORMAT_NAME, "version": FORMAT_VERSION})
        writer.add_metadata("torsion.test", _encode_metadata(testlog.metadata))
        for kind, table in (("sampled", testlog.channels), ("edges", testlog.edges)):
            for name, channel in table.items():
                record = {"channel": name, "kind": kind, **channel.meta}
                writer.add_metadata("torsion.sensor", _encode_metadata(record))

        def schema(definition: dict) -> int:
            return writer.register_schema(
                definition["title"], SchemaEncoding.JSONSchema, json.dumps(definition).encode()
            )

        sampled_schema, edge_schema = schema(SAMPLED_SCHEMA), schema(EDGE_SCHEMA)
        for name, channel in testlog.channels.items():
            channel_id = writer.register_channel(
                f"/channels/{name}", MessageEncoding.JSON, sampled_schema
            )
            data = np.ascontiguousarray(channel.data, dtype="<f4")
            for first in range(0, max(len(data), 1), CHUNK_SAMPLES):
                piece = data[first : first + CHUNK_SAMPLES]
                start_s = channel.start_s + first / channel.rate_hz
                message = {
                    "name": name,
                    "unit": channel.unit,
                    "start_s": float(channel.start_s) if first == 0 else start_s,
                    "rate_hz": float(channel.rate_hz),
                    "first_sample": first,
                    "sample_count": len(piece),
                    "data": base64.b64encode(piece.tobytes()).decode("ascii"),
                }
                stamp = _log_time(start_s)
                writer.add_message(channel_id, stamp, json.dumps(message).encode(), stamp)
        for name, edges in testlog.edges.items():
            channel_id = writer.register_channel(
                f"/edges/{name}", MessageEncoding.JSON, edge_schema
            )
            times = np.ascontiguousarray(edges.edge_times_s, dtype="<f8")
            for first in range(0, max(len(times), 1), CHUNK_EDGES):
                piece = times[first : first + CHUNK_EDGES]
                message = {
                    "name": name,
                    "first_edge": first,
                    "edge_count": len(piece),
                    "edge_times_s": base64.b64encode(piece.tobytes()).decode("ascii"),
                }
                stamp = _log_time(float(piece[0])) if len(piece) else 0
                writer.add_message(channel_id, stamp, json.dumps(message).encode(), stamp)
        frames = testlog.can_frames
        if frames is not None and len(frames):
            _write_frames(writer, schema(CAN_SCHEMA), frames)
        writer.finish()
        handle.close()
        umask = os.umask(0)  # the temporary file is 0600; give it a normal file's permissions
        os.umask(umask)
        os.chmod(handle.name, 0o666 & ~umask)
        os.replace(handle.name, path)
    except BaseException:
        handle.close()
        Path(handle.name).unlink(missing_ok=True)
        raise
    return path


def _write_frames(writer: Any, schema_id: int, frames: pd.DataFrame) -> None:
    from mcap.well_known import MessageEncoding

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
    from mcap.stream_reader import StreamReader, breakup_chunk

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
                    inner = breakup_chunk(record, validate_crc=True)
                except Exception as exc:  # zstd/lz4 errors, CRC mismatch: lose this chunk only
                    warnings.append(
                        f"{path}: compressed chunk {chunk_number} at byte {offset} (messages "
                        f"{record.message_start_time / 1e9:.6f} s to "
                        f"{record.message_end_time / 1e9:.6f} s) is corrupted ({exc}); its "
                        "messages are left out, the other chunks are read"
                    )
                    offset = end
                    continue
                yield from inner
            else:
                yield record
            offset = end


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
    sampled: dict[str, list[dict]] = {}
    edge_chunks: dict[str, list[dict]] = {}
    frames: list[tuple] = []
    sensors: dict[str, dict] = {}
    last_time = [-np.inf]
    skipped: dict[str, int] = {}
    for record in _records(path, log.warnings, last_time):
        if isinstance(record, Schema):
            schemas[record.id] = record.name
        elif isinstance(record, Channel):
            topics[record.id] = (record.topic, schemas.get(record.schema_id, ""))
        elif isinstance(record, Metadata):
            values = _decode_metadata(record.metadata)
            if record.name == "torsion.test":
                log.metadata.update(values)
            elif record.name == "torsion.sensor":
                sensors[str(values.pop("channel", ""))] = values
        elif isinstance(record, Message):
            topic, schema_name = topics.get(record.channel_id, ("", ""))
            try:
                body = json.loads(record.data)
            except (json.JSONDecodeError, UnicodeDecodeError):
                skipped[topic] = skipped.get(topic, 0) + 1
                continue
            if schema_name == "torsion.SampledChunk":
                if not samples:
                    body["data"] = ""  # keep the chunk's header only
                sampled.setdefault(body["name"], []).append(body)
                end = body["start_s"] + body["sample_count"] / body["rate_hz"]
                last_time[0] = max(last_time[0], end)
            elif schema_name == "torsion.EdgeChunk":
                edge_chunks.setdefault(body["name"], []).append(body)
                last_time[0] = max(last_time[0], record.log_time / 1e9)
            elif isinstance(body, dict) and _looks_like_frame(body):
                frames.append(_frame_from_json(body, record.log_time))
                last_time[0] = max(last_time[0], frames[-1][0])
            else:
                skipped[topic] = skipped.get(topic, 0) + 1
    for topic, count in skipped.items():
        log.warnings.append(f"{path}: {count} messages on topic {topic!r} not understood, skipped")
    for name, chunks in sampled.items():
        meta = sensors.pop(name, {})
        if samples:
            log.channels[name] = _join_sampled(path, name, chunks, meta, log.warnings)
        else:
            meta.pop("kind", None)
            first = min(chunks, key=lambda c: c["first_sample"])
            log.channels[name] = SampledChannel(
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
    for name, chunks in edge_chunks.items():
        chunks.sort(key=lambda c: c["first_edge"])
        times = [np.frombuffer(base64.b64decode(c["edge_times_s"]), dtype="<f8") for c in chunks]
        meta = sensors.pop(name, {})
        meta.pop("kind", None)
        log.edges[name] = EdgeChannel(
            name=name, edge_times_s=np.concatenate(times).astype(np.float64), meta=meta
        )
    if frames:
        from .canlogs import check_frames, frames_table

        table = frames_table(*zip(*frames, strict=True))
        table, frame_warnings = check_frames(table, str(path))
        log.can_frames = table
        log.warnings += frame_warnings
    return log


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
        piece = np.frombuffer(base64.b64decode(chunk["data"]), dtype="<f4")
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
        data=data.astype(np.float32),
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
    wanted: set[int] = set()
    expected = 0
    for record in _records(path, warnings, [-np.inf]):
        if isinstance(record, Schema):
            schemas[record.id] = record.name
        elif isinstance(record, Channel):
            if record.topic == f"/channels/{name}":
                wanted.add(record.id)
        elif isinstance(record, Message) and record.channel_id in wanted:
            body = json.loads(record.data)
            if body["first_sample"] != expected:
                return
            data = np.frombuffer(base64.b64decode(body["data"]), dtype="<f4")
            expected += len(data)
            yield SampledChannel(name, body["unit"], body["start_s"], body["rate_hz"], data)
