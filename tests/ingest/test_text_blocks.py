"""The vectorised ASC, TRC and python-can CSV parsers (ingest.textblocks) against the reference
they replaced (python-can's readers through the line audit) and against the messages python-can's
writers wrote: frame for frame, warning for warning, chunk for chunk (issue 29)."""

from __future__ import annotations

import base64
import re
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from torsion.ingest import canblocks, canlogs, textblocks
from torsion.ingest.errors import MalformedLineError

from . import can_text_logs
from .conftest import external_file

pytest.importorskip("can")


def _read(path, vectorised: bool, compiled: bool = False, **kwargs):
    """(tables, warnings, error text) of a text log read one way: the reference, the numpy
    parsers, or (``compiled``) the compiled scanner whatever the file's size."""
    tables, warnings, _, error = can_text_logs.read_one_way(
        path,
        (MalformedLineError,),
        (canlogs, "VECTORISED_TEXT", vectorised),
        (textblocks, "COMPILED_MIN_BYTES", 0 if compiled else 1 << 62),
        **kwargs,
    )
    return tables, warnings, error


def _bytes_out(text):
    """The text without its byte offsets: the reference's count restarts after the header (its
    readers iterate the line audit twice), the blocks count from the file's start (checked
    against the file in test_byte_offsets_are_the_files)."""
    if text is None:
        return None
    if isinstance(text, list):
        return [_bytes_out(t) for t in text]
    return re.sub(r"byte \d+", "byte N", text)


def _assert_same(path, **kwargs):
    """The numpy parsers' and the compiled scanner's frames, warnings and errors are the
    reference's; returns the scanner's tables."""
    _assert_same_way(path, False, **kwargs)
    return _assert_same_way(path, True, **kwargs)


def _assert_same_way(path, compiled: bool, **kwargs):
    old_tables, old_warnings, old_error = _read(path, False, **kwargs)
    new_tables, new_warnings, new_error = _read(path, True, compiled, **kwargs)
    old_error, old_warnings = _bytes_out(old_error), _bytes_out(old_warnings)
    new_error, new_warnings = _bytes_out(new_error), _bytes_out(new_warnings)
    assert new_error == old_error
    if old_error is not None:
        return None
    assert [len(t) for t in new_tables] == [len(t) for t in old_tables]
    for old, new in zip(old_tables, new_tables, strict=True):
        pd.testing.assert_frame_equal(new, old)
        # bit for bit, and the same Python types in the object columns
        assert new.time_s.to_numpy().tobytes() == old.time_s.to_numpy().tobytes()
        assert [type(d) for d in new.data] == [type(d) for d in old.data]
        assert new.data.tolist() == old.data.tolist()
        assert [type(c) for c in new.channel] == [type(c) for c in old.channel]
        assert new.channel.tolist() == old.channel.tolist()
    assert new_warnings == old_warnings
    return new_tables


class _Counted:
    """Counts the lines a form hands to python-can's handling (the reference way)."""

    def __init__(self, monkeypatch) -> None:
        self.lines = 0
        for form in (textblocks.AscForm, textblocks.TrcForm, textblocks.CsvForm):
            original = form.line

            def line(self_, text, _original=original):
                self.lines += 1
                return _original(self_, text)

            monkeypatch.setattr(form, "line", line)

        def no_fallback(*args, **kwargs):
            raise AssertionError("the file was read the reference way")

        monkeypatch.setattr(canlogs, "_text_chunks", no_fallback)


@pytest.mark.parametrize(
    "relative", ["python-can/logfile.asc", "python-can/logfile_errorframes.asc"]
)
def test_real_asc_logs_frame_for_frame(relative):
    tables = _assert_same(external_file(relative))
    assert sum(map(len, tables)) > 0
    _assert_same(external_file(relative), chunk_frames=2)


CASES = [("log.asc", "2.1"), ("log.csv", "2.1"), ("log.trc", "2.1"), ("log.trc", "1.0")]


@pytest.mark.parametrize("compiled", [False, True])
@pytest.mark.parametrize(("name", "version"), CASES)
def test_generated_logs_against_the_messages_written(
    tmp_path, monkeypatch, name, version, compiled
):
    """The frames python-can's writer was given, and the reference's frames, bit for bit; every
    data frame line the fast way (python-can sees the header and the error and remote frames),
    the numpy parsers' and the compiled scanner's."""
    msgs = can_text_logs.messages(6000, seed=1, fd=name.endswith(".asc"))
    path = can_text_logs.write(tmp_path / name, msgs, version)
    frames, errors, remote = can_text_logs.expected(msgs, path.suffix, version)
    tables = _assert_same_way(path, compiled)
    monkeypatch.setattr(textblocks, "COMPILED_MIN_BYTES", 0 if compiled else 1 << 62)
    counted = _Counted(monkeypatch)
    tables = list(canlogs.CanFrameStream(path))
    got = pd.concat(tables, ignore_index=True)
    assert len(got) == len(frames)
    tolerance = 6e-4 if version == "1.0" and path.suffix == ".trc" else 1e-6  # as written
    t = np.array([f[0] for f in frames])
    assert np.max(np.abs(got.time_s.to_numpy() - t)) < tolerance
    assert got.arbitration_id.tolist() == [f[1] for f in frames]
    assert got.is_extended.tolist() == [f[2] for f in frames]
    assert got.dlc.tolist() == [f[3] for f in frames]
    assert got.data.tolist() == [f[4] for f in frames]
    assert got.channel.tolist() == [f[5] for f in frames]
    fd = sum(m.is_fd for m in msgs) if path.suffix == ".asc" else 0
    header = 40  # at most, in every format
    assert counted.lines <= errors + remote + fd + header


@pytest.mark.parametrize(("name", "version"), CASES)
def test_chunks_and_small_blocks(tmp_path, monkeypatch, name, version):
    """Chunk ends (FrameBatch's rule, error and remote frames included) and blocks that end
    inside lines, as the reference cuts them."""
    msgs = can_text_logs.messages(3000, seed=2)
    path = can_text_logs.write(tmp_path / name, msgs, version)
    monkeypatch.setattr(canblocks, "BLOCK_BYTES", 4000)
    monkeypatch.setattr(canblocks, "MIN_BLOCK_BYTES", 4000)
    for chunk in (7, 500):
        tables = _assert_same(path, chunk_frames=chunk)
        assert len(tables) > 2


def _damaged(path: Path, bad: dict[int, bytes], cut: bool, name: str = "damaged") -> Path:
    """``path`` with lines inserted before the given line numbers, the last line cut short."""
    lines = path.read_bytes().splitlines(keepends=True)
    for at in sorted(bad, reverse=True):
        lines.insert(at, bad[at])
    data = b"".join(lines)
    if cut:
        data = data[: len(data) - 7]
    out = path.with_name(name + path.suffix)
    out.write_bytes(data)
    return out


BAD_LINES = {
    ".asc": [
        b" 1.500000 1  12G Rx d 1 00\n",  # identifier not hexadecimal: malformed
        b" 1.600000 1  123 Rx d 8 01 02\n",  # fewer bytes than the DLC: malformed
        b" 1.700000 1  123\tRx d 1 00\n",  # a tab: the reference way
        b" 1.800000 1  123 rx D 2 0a 0B   Length = 5\n",  # lower case: the fast way
        b"\n",
        b"// a comment \xe9\n",
        b" 1.900000 1  123 Rx d 1 00\r",  # a lone carriage return ends a line
    ],
    ".csv": [
        b"1.5,0x12G,0,0,0,1,AA==\n",  # malformed
        b"1.6,123,0,0,0,2,AAE=\r\n",  # identifier without 0x
        b"\n",  # an empty line: malformed in a CSV
        b"1e-3,0x123,0,0,0,1,AA==\n",  # exponent: the reference way
    ],
    ".trc": [
        b"  x)  1.0 DT 1 0123 Rx - 1 00\n",  # no message number: malformed
        b"     5   1.000 DT 1     0123 Rx -  8    01 02\n",  # DLC 8, 2 bytes: a mismatch
        b";comment in the middle\n",
        b"\n",
    ],
}
STOPPING = {
    ".asc": b" 1.990000 1  123xx Rx d 1 00\n",  # passes the audit, python-can cannot read it
    ".csv": b"1.99,0x123,0,0,0,1,AAAAA\n",  # bad base64 padding
    ".trc": b"     9   1.990 DT 1     ZZZZ Rx -  1    00\n",
}


@pytest.mark.parametrize(("name", "version"), [c for c in CASES if c[1] == "2.1"])
@pytest.mark.parametrize("strict", [False, True])
def test_damaged_logs_warning_for_warning(tmp_path, name, version, strict):
    msgs = can_text_logs.messages(2000, seed=3)
    path = can_text_logs.write(tmp_path / name, msgs, version)
    suffix = path.suffix
    spots = [900, 1200, 1500, 1700, 1800, 1850, 1900]
    bad = dict(zip(spots, BAD_LINES[suffix], strict=False))
    damaged = _damaged(path, bad, cut=True)
    _assert_same(damaged, strict=strict)
    _assert_same(damaged, strict=strict, chunk_frames=300)
    if not strict:
        _, warnings, _ = _read(damaged, True)
        assert any("malformed lines skipped, first at line" in w for w in warnings)
        assert any("truncated or damaged at line" in w for w in warnings)
    stopped = _damaged(path, {1000: STOPPING[suffix], **bad}, cut=False, name="stopped")
    tables = _assert_same(stopped, strict=strict)
    if not strict:
        _, warnings, _ = _read(stopped, True)
        assert any("stopped reading: unreadable line" in w for w in warnings)
        assert sum(map(len, tables)) < 1000


@pytest.mark.parametrize(("name", "version"), [c for c in CASES if c[1] == "2.1"])
def test_byte_offsets_are_the_files(tmp_path, name, version):
    """The byte offset a damage warning gives is where its line starts in the file."""
    msgs = can_text_logs.messages(500, seed=4)
    path = can_text_logs.write(tmp_path / name, msgs, version)
    cut = _damaged(path, {}, cut=True)
    stopped = _damaged(path, {300: STOPPING[path.suffix]}, cut=False, name="stopped")
    for damaged, text in ((cut, "truncated or damaged"), (stopped, "stopped reading")):
        _, warnings, _ = _read(damaged, True)
        (warning,) = [w for w in warnings if text in w]
        line, byte = map(int, re.search(r"at line (\d+), byte (\d+)", warning).groups())
        data = damaged.read_bytes()
        starts = [0] + [m.end() for m in re.finditer(rb"\r\n|\n|\r(?!\n)", data)]
        assert byte == starts[line - 1]


def test_fast_way_declines_what_it_does_not_plan(tmp_path):
    """A decimal ASC and a TRC header python-can cannot read go the reference way whole."""
    dec = tmp_path / "dec.asc"
    dec.write_text(
        "date Mon Jan 1 00:00:00.000 2024\nbase dec  timestamps absolute\n"
        "internal events logged\nBegin Triggerblock\n 0.000000 Start of measurement\n"
        " 0.001000 1  291 Rx d 2 10 20\n 0.002000 1  292 Rx d 1 99\nEnd TriggerBlock\n"
    )
    tables = _assert_same(dec)
    frames = pd.concat(tables)
    assert frames.arbitration_id.tolist() == [291, 292]
    assert frames.data.tolist() == [bytes([10, 20]), bytes([99])]
    bad = tmp_path / "v2.trc"
    bad.write_text(";$FILEVERSION=2.1\n;$STARTTIME=45000\n     1   1.000 DT 1 0123 Rx - 1 00\n")
    _assert_same(bad)


def test_timestamps_are_float_of_the_text():
    """``D.F`` and ``D`` tokens give the double float() gives, bit for bit."""
    rng = np.random.default_rng(5)
    texts = []
    for _ in range(4000):
        whole = str(int(rng.integers(0, 10 ** int(rng.integers(1, 11)))))
        digits = int(rng.integers(0, 9))
        frac = "".join(str(d) for d in rng.integers(0, 10, digits))
        texts.append(whole + ("." + frac if frac else ""))
    tokens = _one_token_lines(texts)
    ok = np.ones(len(texts), bool)
    t = textblocks.decimals(tokens, 0, ok, dot_required=False)
    exact = np.array([int(x.replace(".", "")) <= 2**53 for x in texts])
    assert exact.mean() > 0.5
    assert (ok == exact).all()  # beyond 2**53 the reference parses it
    assert t[ok].tobytes() == np.array([float(x) for x in texts])[ok].tobytes()


def test_base64_as_b64decode():
    rng = np.random.default_rng(6)
    texts = [base64.b64encode(bytes(rng.integers(0, 256, n, dtype=np.uint8))) for n in range(9)]
    texts += [b"AB==", b"AAB=", b"QUJD", b"A===", b"=AAA", b"AA=A", b"AAAAA", b"AA*A"]
    tokens = _one_token_lines([x.decode() for x in texts])
    ok = np.ones(len(texts), bool)
    data, count = textblocks.base64_bytes(tokens, 0, ok)
    for i, text in enumerate(texts):
        if ok[i]:
            assert bytes(data[i, : count[i]]) == base64.b64decode(text), text
    assert ok[:12].all()
    assert not ok[[-5, -4, -3, -2, -1]].any()


def _one_token_lines(texts: list[str]) -> textblocks.Tokens:
    raw = ("\n".join(texts) + "\n").encode()
    buf = np.frombuffer(raw + bytes(canblocks.PAD), np.uint8)
    starts, ends, _ = canblocks._line_bounds(buf[: len(raw)], False)
    return textblocks.Tokens(buf, starts, ends, 32)


@pytest.mark.parametrize(("name", "version"), CASES)
def test_mutated_logs_as_the_reference(tmp_path, name, version):
    """Random bytes changed, lost, copied in or cut off: the same frames, warnings and errors
    both ways (a longer run of this found no difference in 1 800 files)."""
    import random

    msgs = can_text_logs.messages(200, seed=11, fd=name.endswith(".asc"))
    msgs = msgs if name.endswith(".asc") else [m for m in msgs if not m.is_fd]
    base = can_text_logs.write(tmp_path / name, msgs, version).read_bytes()
    for seed in range(12):
        rnd = random.Random(seed)
        data = bytearray(base)
        for _ in range(rnd.randint(1, 6)):
            at = rnd.randrange(len(data))
            op = rnd.random()
            if op < 0.4:
                data[at] = rnd.choice(b" \t\r\nxX0189aAfFgG.,-;=)/+#\x00\xe9")
            elif op < 0.6:
                del data[at]
            elif op < 0.8:
                data[at:at] = data[rnd.randrange(len(data)) :][: rnd.randint(1, 60)]
            elif rnd.random() < 0.2:
                data = data[: rnd.randrange(len(data))]
        path = tmp_path / f"mutated{seed}{Path(name).suffix}"
        path.write_bytes(bytes(data))
        for kwargs in ({}, {"strict": True}, {"chunk_frames": 17}):
            _assert_same(path, **kwargs)


def _scanned_csv(stamps: list[str], datas: list[str]) -> textblocks.Fast:
    """The compiled scanner's values of CSV lines with these timestamps and base64 data."""
    text = "".join(f"{t},0x1,0,0,0,1,{d}\n" for t, d in zip(stamps, datas, strict=True))
    scan = textblocks._scanner()
    buf = np.frombuffer(text.encode(), np.uint8)
    fast, _ = textblocks.Fast.scanned(scan.csv_lines, buf, False, len(stamps) + 1)
    return fast


def test_compiled_timestamps_are_float_of_the_text():
    """The scanner's ``D.F`` and ``D`` timestamps are the doubles float() gives, bit for bit,
    up to 18 digits (hard cases to round: long fractions, and a digit more than a double
    holds); longer or larger ones are left to the reference."""
    rng = np.random.default_rng(7)
    texts = []
    for _ in range(6000):
        digits = int(rng.integers(1, 20))
        whole_digits = int(rng.integers(1, digits + 1))
        number = "".join(str(d) for d in rng.integers(0, 10, digits))
        whole, frac = number[:whole_digits], number[whole_digits:]
        texts.append(whole + ("." + frac if frac else ""))
    texts += ["0.1", "0.3", "1e3", "1.", ".5", "1..2", "9007199254740993", "9007199254740992"]
    fast = _scanned_csv(texts, ["AA=="] * len(texts))
    exact = np.array(
        [
            re.fullmatch(r"\d+(\.\d+)?", x) is not None
            and len(x.replace(".", "")) <= 18
            and int(x.replace(".", "")) <= 2**53
            for x in texts
        ]
    )
    assert exact.mean() > 0.5
    assert (fast.ok == exact).all()
    expected = np.array([float(x) for x, good in zip(texts, fast.ok, strict=True) if good])
    assert fast.t[fast.ok].tobytes() == expected.tobytes()


def test_compiled_base64_as_b64decode():
    rng = np.random.default_rng(8)
    texts = [base64.b64encode(bytes(rng.integers(0, 256, n, dtype=np.uint8))) for n in range(9)]
    texts += [b"AB==", b"AAB=", b"QUJD", b"", b"A===", b"=AAA", b"AA=A", b"AAAAA", b"AA*A"]
    texts += [base64.b64encode(bytes(9))]  # more than 8 bytes: the reference
    fast = _scanned_csv(["1.0"] * len(texts), [x.decode() for x in texts])
    for i, text in enumerate(texts):
        if fast.ok[i]:
            assert bytes(fast.data[i, : fast.count[i]]) == base64.b64decode(text), text
    assert fast.ok[:13].all()
    assert not fast.ok[13:].any()


def _trc_1x(version: str, rng, count: int) -> str:
    """A PEAK TRC 1.1 or 1.3 log (fields by position) with some lines the fast way declines."""
    lines = [f";$FILEVERSION={version}", ";$STARTTIME=45000.5123456789", ";   a comment"]
    for i in range(count):
        ident = f"{int(rng.integers(0, 0x7FF)):04X}"
        if rng.random() < 0.5:
            ident = f"{int(rng.integers(0, 0x1FFFFFFF)):08X}"
        dlc = int(rng.integers(0, 9))
        data = " ".join(f"{int(b):02X}" for b in rng.integers(0, 256, dlc))
        kind = "Rx" if rng.random() < 0.8 else "Tx"
        offset = f"{i * 1.7 + float(rng.random()):.1f}"
        if rng.random() < 0.02:
            data, kind = "RTR", "Rx"
        if rng.random() < 0.02:
            kind = "Error"
        if version == "1.1":
            lines.append(f"{i + 1:6d}) {offset:>11} {kind:<4} {ident:>8}  {dlc}  {data}")
        else:
            bus = int(rng.integers(1, 3))
            lines.append(f"{i + 1:6d}) {offset:>11} {bus} {kind:<4} {ident:>8} -  {dlc}  {data}")
    return "\r\n".join(lines) + "\r\n"


@pytest.mark.parametrize("version", ["1.1", "1.3"])
def test_trc_1x_logs_as_the_reference(tmp_path, version):
    rng = np.random.default_rng(9)
    path = tmp_path / f"v{version}.trc"
    path.write_text(_trc_1x(version, rng, 3000), newline="")
    tables = _assert_same(path)
    frames = pd.concat(tables)
    assert len(frames) > 2500
    if version == "1.3":
        assert set(frames.channel) == {"1", "2"}
    _assert_same(path, chunk_frames=100)


def test_whole_file_arrays_grow(tmp_path, monkeypatch):
    """A file read whole goes into arrays sized by the frames per byte of its first blocks: a
    long header makes them short, and they grow (the same frames as the reference)."""
    msgs = can_text_logs.messages(3000, seed=12, remote=False, errors=False)
    path = can_text_logs.write(tmp_path / "log.trc", msgs, "2.1")
    lines = path.read_bytes().splitlines(keepends=True)
    header = [b";   " + b"x" * 70 + b"\r\n"] * 150
    path.write_bytes(b"".join(lines[:3] + header + lines[3:]))
    monkeypatch.setattr(canblocks, "BLOCK_BYTES", 16000)
    monkeypatch.setattr(canblocks, "MIN_BLOCK_BYTES", 16000)
    grown = []
    room = textblocks._Whole._room

    def watched(self, k, position):
        size = 0 if self.columns is None else len(self.columns["time_s"])
        grown.append(self.n + k > size and self.columns is not None)
        return room(self, k, position)

    monkeypatch.setattr(textblocks._Whole, "_room", watched)
    tables = _assert_same(path)
    assert sum(map(len, tables)) == 3000
    assert any(grown)
