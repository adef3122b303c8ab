"""The vectorised candump parser (ingest.canblocks) against the line loop it replaced and against
python-can: frame for frame, warning for warning, chunk for chunk (issue 29)."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from torsion.ingest import canblocks, canlogs
from torsion.ingest.errors import MalformedLineError

from . import can_text_logs
from .conftest import external_file


def _read(path, vectorised: bool, **kwargs):
    """(tables, warnings, error text) of a candump log read one way."""
    tables, warnings, _, error = can_text_logs.read_one_way(
        path,
        (MalformedLineError,),
        (canlogs, "VECTORISED_CANDUMP", vectorised),
        catch_all=False,
        **kwargs,
    )
    return tables, warnings, error


def _assert_same(path, **kwargs):
    old_tables, old_warnings, old_error = _read(path, False, **kwargs)
    new_tables, new_warnings, new_error = _read(path, True, **kwargs)
    assert new_error == old_error
    if old_error is not None:
        return None
    assert len(new_tables) == len(old_tables)
    for old, new in zip(old_tables, new_tables, strict=True):
        pd.testing.assert_frame_equal(new, old)
        # bit for bit, and the same Python types in the object columns
        assert new.time_s.to_numpy().tobytes() == old.time_s.to_numpy().tobytes()
        assert [type(d) for d in new.data] == [type(d) for d in old.data]
        assert new.data.tolist() == old.data.tolist()
        assert new.channel.tolist() == old.channel.tolist()
    assert new_warnings == old_warnings
    return new_tables


@pytest.mark.parametrize(
    "relative", ["systemscyber/truck_drive_normal.log", "pretty_j1939/candump.log"]
)
def test_real_logs_frame_for_frame(relative):
    tables = _assert_same(external_file(relative))
    assert sum(map(len, tables)) > 0


def test_real_log_chunked_and_small_blocks(monkeypatch):
    """Chunk ends (FrameBatch's rule) and block joins that fall inside lines."""
    monkeypatch.setattr(canblocks, "BLOCK_BYTES", 1000)
    path = external_file("systemscyber/truck_drive_normal.log")
    tables = _assert_same(path, chunk_frames=1234)
    assert len(tables) > 10


_L_LINES = [
    "(1543509533.000838) can0 10FDA300#FFFF07FFFFFFFFFF",
    "(1543509533.000915) can0 18FEE000#FFFFFFFFB05C6800",  # ends in a zero byte
    "(1543509533.000915) can0 18FEE000#FFFFFFFFB05C6800",  # a duplicate
    "(1543509533.001145) vcan1 0CF00400#207D8748",  # another channel, 4 bytes
    "(1543509533.001100) can0 123#00",  # earlier: non-monotonic; 11-bit
    "(1543509533.0012) can0 123#",  # no data; a shorter fraction
    "(1543509534) can0 7FF#0102",  # no fraction
    "(1543509533.001300) can0 20000080#0000000000000000",  # an error frame
    "(1543509533.001400) can0 123#R",  # remote
    "(1543509533.001500) can0 123##1AABBCC",  # CAN FD
    "(1543509533.001600) can0 123#ABC",  # odd digits: malformed
    "(1543509533.001700) can0 12G#00",  # not hex: malformed
    "  (1543509533.001800)\tcan0 18FEF100#0011223344556677",  # tab, leading spaces
    "(1543509533.001900)  can0  18FEF100#0011223344556677 R",  # double spaces, a flag
    "(1543509533.002000) can0 18FEF100#00112233445566778899",  # 10 bytes
    "(12345678901234567.5) can0 18FEF100#00",  # beyond 2**53
    "   ",
    "",
    "(1543509533.002100) can0 18FEF100#0011223344556677\r",  # CRLF
    "(1543509533.002200) cän0 18FEF100#0011223344556677",  # not ASCII
    "garbage",
]


def test_generated_l_lines_frame_for_frame(tmp_path):
    path = tmp_path / "odd.log"
    body = "\n".join(_L_LINES * 40) + "\n"
    path.write_bytes(body.encode("utf-8"))
    tables = _assert_same(path)
    frames = pd.concat(tables)
    assert 0x0CF00400 in set(frames.arbitration_id)
    # a cut last line, and strict mode's first error
    path.write_bytes(body.encode("utf-8") + b"(1543509599.000000) can0 18FEF1")
    _assert_same(path)
    assert _read(path, True, strict=True)[2] == _read(path, False, strict=True)[2] is not None


_PLAIN_LINES = [
    " (000.000000)  can0  18FCF200   [8]  E1 FF FF FF FF FF FF FF",
    " (000.005001)  can0  18FEDF00   [8]  8A A0 28 7D 7D FF FF 00",
    " (000.005001)  can0  18FEDF00   [8]  8A A0 28 7D 7D FF FF 00",  # a duplicate
    " (000.004000)  can1       123   [2]  01 02",  # earlier, 11-bit, another channel
    " (000.006000)  can0  18FEDF00   [8]  8A A0 28",  # DLC disagrees with the bytes
    " (000.007000)  can0  18FEDF00   [10]  8A A0 28 7D 7D FF FF 00 01 02",
    " (000.008000)  can0  18FEDF00   [8]  8AA0287D7DFFFF00",  # bytes without spaces
    " (000.009000)  can0  18FEDF0Z   [8]  8A A0 28 7D 7D FF FF 00",  # malformed
    " (000.010000)  can0  18FEDF00   [8]  8A A0 28 7D 7D FF FF 00\r",  # CRLF
    " (000.011000)  can0  18FEDF00   [8]  8A A0 28 7D 7D FF FF 00\r(000.012000) can0 1 [0]",
    " (000.013000)  c\xe4n0  18FEDF00   [1]  8A",  # not ASCII
    "\t(000.014000)  can0  18FEDF00   [1]  8A",
    "",
]


def test_generated_plain_lines_frame_for_frame(tmp_path, monkeypatch):
    path = tmp_path / "plain.log"
    body = "\n".join(_PLAIN_LINES * 30) + "\n"
    path.write_bytes(body.encode("utf-8") + b" (000.020000)  can0  1 [1] \xff\xfe\n")
    _assert_same(path)
    monkeypatch.setattr(canblocks, "BLOCK_BYTES", 300)
    _assert_same(path, chunk_frames=7)
    path.write_bytes(body.encode("utf-8") + " (000.030000)  cän0  18FE".encode())
    _assert_same(path)


def test_against_python_can(tmp_path):
    """The -L frames as python-can's own reader gives them (times, IDs, data)."""
    can = pytest.importorskip("can")
    path = external_file("pretty_j1939/candump.log")
    frames = canlogs.read_candump(path).can_frames
    messages = list(can.LogReader(str(path)))
    assert frames.time_s.tolist() == [m.timestamp for m in messages]
    assert frames.arbitration_id.tolist() == [m.arbitration_id for m in messages]
    assert frames.data.tolist() == [bytes(m.data) for m in messages]
    assert frames.is_extended.tolist() == [m.is_extended_id for m in messages]


def test_timestamps_are_float_of_the_text(tmp_path):
    """D.F / 10**len(F) is the correctly rounded double of the text, for every layout."""
    rng = np.random.default_rng(5)
    stamps = [f"{rng.integers(0, 10**10)}.{rng.integers(0, 10**6):06d}" for _ in range(3000)]
    stamps += [f"{rng.integers(0, 10**4)}.{rng.integers(0, 10**9):09d}" for _ in range(3000)]
    stamps += ["0.1", "0.3", "9007199254.740993", "000.000001", "1"]
    path = tmp_path / "stamps.log"
    path.write_text("".join(f"({s}) can0 123#00\n" for s in stamps))
    frames = canlogs.read_candump(path).can_frames
    assert sorted(frames.time_s.tolist()) == sorted(float(s) for s in stamps)


@pytest.mark.parametrize(
    "body",
    [
        b"",
        b"   \n\n",
        b"(1.5) can0 123#00",  # only a line cut short
        b"(1.5) can0 123#00\r\n(1.6) can0 123#01\r\n",
        b" (1.5)  can0  123   [1]  00\r (1.6)  can0  123   [1]  01\r",  # lone CRs end lines
        b"(1.5) can0 123#00\n\n\n(1.5) can0 123#00\n",
    ],
)
def test_small_files_frame_for_frame(tmp_path, body):
    path = tmp_path / "small.log"
    path.write_bytes(body)
    _assert_same(path)
