"""BLF read in bulk (ingest.blfbulk) against python-can's BLFReader (the reference way) and against
the messages python-can's writer wrote: frame for frame, warning for warning, error for error,
chunk for chunk (issue 29)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from torsion.ingest import blfbulk, canlogs
from torsion.ingest.errors import CorruptFileError

from . import can_text_logs
from .conftest import external_file

can = pytest.importorskip("can")


def _read(path, bulk: bool, **kwargs):
    """(tables, warnings, metadata, error text) of a BLF log read one way."""
    return can_text_logs.read_one_way(
        path, (CorruptFileError,), (canlogs, "VECTORISED_BLF", bulk), **kwargs
    )


def _assert_same(path, **kwargs):
    old = _read(path, False, **kwargs)
    new = _read(path, True, **kwargs)
    assert new[3] == old[3]
    if old[3] is not None:
        return None
    assert [len(t) for t in new[0]] == [len(t) for t in old[0]]
    for a, b in zip(old[0], new[0], strict=True):
        pd.testing.assert_frame_equal(b, a)
        assert b.time_s.to_numpy().tobytes() == a.time_s.to_numpy().tobytes()
        assert [type(d) for d in b.data] == [type(d) for d in a.data]
        assert b.data.tolist() == a.data.tolist()
        assert b.channel.tolist() == a.channel.tolist()
    assert new[1] == old[1]
    assert new[2] == old[2]
    return new[0]


def _write(path, msgs, container_bytes=None):
    kwargs = {} if container_bytes is None else {"max_container_size": container_bytes}
    with can.BLFWriter(str(path), **kwargs) as writer:
        for msg in msgs:
            writer.on_message_received(msg)
    return path


def test_real_blf_frame_for_frame():
    tables = _assert_same(external_file("python-can/test_CanMessage.blf"))
    assert sum(map(len, tables)) > 0


def test_generated_blf_against_the_messages_written(tmp_path, monkeypatch):
    """CAN FD, error and remote frames among classic frames, containers cut inside objects."""
    msgs = can_text_logs.messages(5000, seed=7, fd=True)
    path = _write(tmp_path / "log.blf", msgs, container_bytes=3000)
    _assert_same(path)
    calls = []
    original = blfbulk._one_object
    monkeypatch.setattr(blfbulk, "_one_object", lambda *a: calls.append(1) or original(*a))
    frames = pd.concat(list(canlogs.CanFrameStream(path)), ignore_index=True)
    data = [m for m in msgs if not (m.is_error_frame or m.is_remote_frame)]
    assert len(frames) == len(data)
    assert np.max(np.abs(frames.time_s.to_numpy() - [m.timestamp for m in data])) < 1e-5
    assert frames.arbitration_id.tolist() == [m.arbitration_id for m in data]
    assert frames.is_extended.tolist() == [m.is_extended_id for m in data]
    assert frames.data.tolist() == [bytes(m.data) for m in data]
    assert frames.channel.tolist() == [str(m.channel) for m in data]
    special = sum(m.is_fd or m.is_error_frame for m in msgs)
    assert len(calls) <= special + 2 * 5000 * 48 // 3000  # the bulk way took the rest


@pytest.mark.parametrize("chunk", [9, 700])
def test_chunks(tmp_path, chunk):
    msgs = can_text_logs.messages(3000, seed=8)
    path = _write(tmp_path / "log.blf", msgs, container_bytes=2000)
    tables = _assert_same(path, chunk_frames=chunk)
    assert len(tables) > 2


def test_damaged_blf_as_the_reference(tmp_path):
    """A truncated file (read the python-can way), a corrupted container and an object that is
    not where the one before ends: the same frames, warnings and errors."""
    msgs = can_text_logs.messages(3000, seed=9)
    whole = _write(tmp_path / "log.blf", msgs, container_bytes=4000)
    data = whole.read_bytes()
    cut = tmp_path / "cut.blf"
    cut.write_bytes(data[: len(data) * 2 // 3])
    _assert_same(cut)
    structure = canlogs._blf_structure(whole)
    offset, size, _ = structure["containers"][3]
    broken = bytearray(data)
    broken[offset + size // 2 : offset + size // 2 + 16] = bytes(16)
    (tmp_path / "broken.blf").write_bytes(bytes(broken))
    assert _read(tmp_path / "broken.blf", True)[3] is not None
    _assert_same(tmp_path / "broken.blf")
    # an uncompressed container whose second object's signature is gone
    plain = tmp_path / "plain.blf"
    with can.BLFWriter(str(plain), compression_level=0) as writer:
        for msg in msgs[:50]:
            writer.on_message_received(msg)
    raw = bytearray(plain.read_bytes())
    first = canlogs._blf_structure(plain)["containers"][0][0]
    at = raw.find(b"LOBJ", first + 32 + 48)  # an object inside the container
    raw[at : at + 4] = b"XXXX"
    (tmp_path / "lost.blf").write_bytes(bytes(raw))
    _assert_same(tmp_path / "lost.blf")


@pytest.mark.parametrize("level", [0, 6])
def test_mutated_blf_as_the_reference(tmp_path, level):
    """Random bytes changed (objects of unknown versions, lost signatures, bad compression) or cut
    off, in compressed and uncompressed containers: the same frames, warnings and errors both
    ways (a longer run of this found no difference in 800 files)."""
    import random

    msgs = can_text_logs.messages(300, seed=12, fd=True)
    path = tmp_path / "log.blf"
    with can.BLFWriter(str(path), max_container_size=1500, compression_level=level) as writer:
        for msg in msgs:
            writer.on_message_received(msg)
    base = path.read_bytes()
    for seed in range(15):
        rnd = random.Random(seed)
        data = bytearray(base)
        for _ in range(rnd.randint(1, 4)):
            at = rnd.randrange(144, len(data))
            op = rnd.random()
            if op < 0.7:
                data[at] = rnd.randrange(256)
            elif op < 0.85:
                data[at : at + 4] = b"LOBJ"
            else:
                data = data[:at]
        mutated = tmp_path / f"mutated{seed}.blf"
        mutated.write_bytes(bytes(data))
        for kwargs in ({}, {"chunk_frames": 23}):
            _assert_same(mutated, **kwargs)
