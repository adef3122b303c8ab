"""The test-log reader's walk over an MCAP chunk (``ingest.testlog._chunk_records``) against
mcap's ``breakup_chunk``: the same records on the sample logs and on chunks of every compression,
and the same records or the same error on chunks with bytes changed, lost or cut."""

from __future__ import annotations

import io
import json
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from mcap.records import Chunk
from mcap.stream_reader import StreamReader, breakup_chunk
from mcap.writer import CompressionType, Writer
from torsion.ingest.testlog import _chunk_records

ROOT = Path(__file__).resolve().parents[2]


def _chunks(data: bytes) -> list[Chunk]:
    return [
        r for r in StreamReader(io.BytesIO(data), emit_chunks=True).records if isinstance(r, Chunk)
    ]


def _written(compression: CompressionType, seed: int) -> bytes:
    rng = np.random.default_rng(seed)
    out = io.BytesIO()
    writer = Writer(out, compression=compression, chunk_size=4096)
    writer.start()
    schema = writer.register_schema("s", "jsonschema", b"{}")
    channels = [writer.register_channel(f"/t{i}", "json", schema, {"k": str(i)}) for i in range(3)]
    for i in range(400):
        size = int(rng.integers(0, 300))
        writer.add_message(
            channels[i % 3], log_time=i * 1000, data=rng.bytes(size), publish_time=i, sequence=i
        )
    writer.finish()
    return out.getvalue()


def _outcome(function, chunk):
    try:
        return ("records", function(chunk))
    except Exception as exc:  # the same kind of error with the same words
        return ("error", type(exc).__name__, str(exc))


def test_sample_logs_read_as_mcap_reads_them():
    count = 0
    for path in sorted((ROOT / "sample_data" / "logs").glob("*.mcap")):
        for chunk in _chunks(path.read_bytes()):
            ours = _chunk_records(chunk)
            assert ours == breakup_chunk(chunk, validate_crc=True), path.name
            count += len(ours)
    assert count > 20_000


@pytest.mark.parametrize(
    "compression", [CompressionType.ZSTD, CompressionType.LZ4, CompressionType.NONE]
)
def test_every_compression(compression):
    chunks = _chunks(_written(compression, 1))
    assert len(chunks) > 5
    for chunk in chunks:
        assert _chunk_records(chunk) == breakup_chunk(chunk, validate_crc=True)


@pytest.mark.parametrize("compression", [CompressionType.ZSTD, CompressionType.NONE])
def test_damaged_chunks_give_mcaps_records_or_error(compression):
    rng = np.random.default_rng(7)
    chunks = _chunks(_written(compression, 2))
    kinds = set()
    for trial in range(300):
        chunk = chunks[trial % len(chunks)]
        data = bytearray(chunk.data)
        how = trial % 4
        at = int(rng.integers(0, len(data)))
        if how == 0:  # a byte changed
            data[at] ^= 1 + int(rng.integers(0, 255))
        elif how == 1:  # bytes lost
            del data[at : at + int(rng.integers(1, 40))]
        elif how == 2:  # cut
            del data[at:]
        else:  # bytes copied in
            data[at:at] = data[: int(rng.integers(1, 40))]
        damaged = replace(chunk, data=bytes(data))
        if trial % 8 >= 4:
            damaged = replace(damaged, uncompressed_crc=0)  # no CRC: the walk itself is tested
        ours, theirs = (
            _outcome(_chunk_records, damaged),
            _outcome(lambda c: breakup_chunk(c, validate_crc=True), damaged),
        )
        assert ours == theirs, (trial, how)
        kinds.add(ours[0] if ours[0] == "records" else ours[1])
    assert "records" in kinds and len(kinds) >= 2  # some read, some refused


def _json_frame(data: bytes, log_time: int = 0):
    from torsion.ingest.testlog import _frame_from_json

    return _frame_from_json(json.loads(data), log_time)


def test_written_frames_read_as_json_reads_them():
    """The workbench's frame text read without json: the same tuples as json.loads and
    ``_frame_from_json`` on every frame of a sample log; other texts are left to json."""
    from mcap.records import Message
    from torsion.ingest.testlog import _records, _written_frame

    path = ROOT / "sample_data" / "logs" / "t10_full_tipin.mcap"
    frames = [
        r.data
        for r in _records(path, [], [-np.inf])
        if isinstance(r, Message) and r.data.startswith(b"{")
    ]
    assert len(frames) > 500
    for data in frames:
        assert _written_frame(data) == _json_frame(data)

    def text(time_s="0.5", ident="217056256", extended="true", dlc="8", data="FF00A1", bus=""):
        return (
            f'{{"time_s": {time_s}, "arbitration_id": {ident}, "is_extended": {extended}, '
            f'"dlc": {dlc}, "data": "{data}", "channel": "{bus}"}}'
        )

    variants = {
        "integer time": text(time_s="3"),
        "exponent time": text(time_s="-1.25e-3"),
        "negative zero": text(time_s="-0.0"),
        "empty data": text(data="", dlc="0"),
        "standard id": text(ident="291", extended="false"),
        "a channel": text(bus="can1 [x]"),
    }
    for name, variant in variants.items():
        data = variant.encode()
        assert _written_frame(data) is not None, name
        assert _written_frame(data) == _json_frame(data), name
    left_to_json = [
        text(data="0a"),  # lower-case hex
        text(bus="c\\u00e9"),  # an escape
        text().replace(", ", ",  ", 1),  # other spacing
        text(time_s="NaN"),
        text(time_s="1" * 30),  # past the digits the pattern takes
        text(extended="1"),
        text() + " ",
    ]
    for text in left_to_json:
        assert _written_frame(text.encode()) is None, text
