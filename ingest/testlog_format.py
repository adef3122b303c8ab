"""The test-log format's definitions, shared by its writer (:mod:`ingest.testlog_writer`) and
its reader (:mod:`ingest.testlog`): the format's name and version, the JSON schemas of the
messages (format version 1, and CAN frames in either), the raw binary layouts of version 2.
The format itself: ``docs/formats.md``.
"""

from __future__ import annotations

import struct

FORMAT_NAME = "torsion-testlog"
FORMAT_VERSION = "2"  # 2: raw binary sample and edge payloads; 1: base64 in JSON (still read)
PROFILE = "torsion"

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


__all__ = [
    "CAN_SCHEMA",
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
]
