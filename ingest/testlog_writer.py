"""Writing the workbench's test log (an MCAP file, ``docs/formats.md``): :class:`TestLogWriter`
as the data comes (bounded memory for any duration), :func:`write_testlog` a whole
:class:`~ingest.types.TestLog`. A write is atomic (temporary file, then ``os.replace``). The
reader is :mod:`ingest.testlog`, which re-exports both names.
"""

from __future__ import annotations

import base64
import json
import os
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .errors import IngestError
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
    RAW_MAGIC_EDGES,
    RAW_MAGIC_SAMPLED,
    RAW_SAMPLED_HEADER,
    RAW_SAMPLED_LAYOUT,
    SAMPLED_SCHEMA,
)
from .types import TestLog

CHUNK_SAMPLES = 65536  # samples per sampled-channel message (1.28 s at 51.2 kHz, 256 KiB)
CHUNK_EDGES = 32768


def _log_time(time_s: float) -> int:
    return max(0, round(time_s * 1e9))


def _encode_metadata(values: dict[str, Any]) -> dict[str, str]:
    try:
        return {str(k): json.dumps(v) for k, v in values.items()}
    except TypeError as exc:
        raise IngestError(f"metadata must be JSON-serialisable: {exc}") from exc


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


__all__ = ["CHUNK_EDGES", "CHUNK_SAMPLES", "TestLogWriter", "write_testlog"]
