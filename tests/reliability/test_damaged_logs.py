"""Issue 15 pt 4: damaged logs, one rule for every format.

Read up to the last complete record and warn with the line/byte and the last good timestamp;
``--strict`` makes it an error; a file with no readable record is an error (exit 1).
The truth for the number of frames kept is counted independently from the text: the frame lines
that end (with their line break) before the cut.
"""

from __future__ import annotations

import re

import pytest
from torsion.ingest.errors import CorruptFileError, IngestError

from torsion import ingest

from .helpers import run_cli, write_can_log

TEXT_FORMATS = [".asc", ".trc", ".csv", ".log"]


def _frame_lines_before(text: str, cut: int) -> int:
    complete = text[:cut].rsplit("\n", 1)[0] if "\n" in text[:cut] else ""
    return sum(1 for line in complete.splitlines() if "cf00400" in line.lower())


@pytest.mark.parametrize("suffix", TEXT_FORMATS)
@pytest.mark.parametrize("fraction", [0.31, 0.5, 0.77])
def test_text_log_cut_mid_line_keeps_complete_records_and_warns(tmp_path, suffix, fraction):
    whole = write_can_log(tmp_path / f"whole{suffix}")
    text = whole.read_text()
    cut = int(len(text) * fraction)
    while text[cut - 1] == "\n" or text[cut] == "\n":  # a cut inside a line
        cut += 1
    broken = tmp_path / f"cut{suffix}"
    broken.write_text(text[:cut])
    log = ingest.read(broken)
    expected = _frame_lines_before(text, cut)
    assert expected > 0
    assert len(log.can_frames) == expected
    reference = ingest.read(whole).can_frames
    assert log.can_frames.data.tolist() == reference.data.iloc[:expected].tolist()
    warning = next(w for w in log.warnings if "truncated" in w)
    line_number = text[:cut].count("\n") + 1
    assert f"line {line_number}" in warning and re.search(r"byte \d+", warning)
    assert "last good timestamp" in warning
    with pytest.raises(CorruptFileError):
        ingest.read(broken, strict=True)


@pytest.mark.parametrize("suffix", TEXT_FORMATS)
def test_unparseable_line_keeps_records_before(tmp_path, suffix):
    whole = write_can_log(tmp_path / f"whole{suffix}")
    lines = whole.read_text().splitlines(keepends=True)
    frame_rows = [i for i, line in enumerate(lines) if "cf00400" in line.lower()]
    bad = frame_rows[len(frame_rows) // 2]
    lines[bad] = lines[bad].replace("CF00400", "CFZZ400").replace("cf00400", "cfzz400")
    broken = tmp_path / f"bad{suffix}"
    broken.write_text("".join(lines))
    log = ingest.read(broken)  # malformed line skipped (or reading stopped there), never lost all
    assert len(log.can_frames) >= len(frame_rows) // 2
    assert any("line" in w for w in log.warnings)
    with pytest.raises(IngestError, match=r"line \d+"):
        ingest.read(broken, strict=True)


@pytest.mark.parametrize("suffix", [*TEXT_FORMATS, ".mcap", ".blf", ".npz", ".mf4"])
@pytest.mark.parametrize("content", [b"", b"\x00garbage\xff\nnot a log at all\n" * 20])
def test_empty_or_garbage_log_is_an_error_exit_1(tmp_path, suffix, content):
    path = tmp_path / f"junk{suffix}"
    path.write_bytes(content)
    with pytest.raises(IngestError):
        ingest.read(path)
    code, out, err = run_cli(["ingest", path, "--out", tmp_path / "out", "--quiet"])
    assert code == 1, (out, err)
    assert "failed:" in out and "Traceback" not in err + out


def test_truncated_mcap_and_trc_fail_under_strict(tmp_path):
    for suffix in (".mcap", ".trc"):
        whole = write_can_log(tmp_path / f"w{suffix}", count=3000)
        data = whole.read_bytes()
        broken = tmp_path / f"cut{suffix}"
        broken.write_bytes(data[: int(len(data) * 0.6)])
        log = ingest.read(broken)
        assert 0 < len(log.can_frames) <= 3000  # an MCAP cut in its summary keeps every frame
        assert any("truncated" in w and "last good timestamp" in w for w in log.warnings)
        with pytest.raises(CorruptFileError):
            ingest.read(broken, strict=True)
        code, _, err = run_cli(["ingest", broken, "--out", tmp_path / f"o{suffix}", "--strict"])
        assert code != 0 and "Traceback" not in err


def test_strict_truncated_npz_is_a_message_not_a_traceback(tmp_path):
    import numpy as np

    np.savez(tmp_path / "a.npz", t=np.arange(50000.0), x=np.ones(50000))
    data = (tmp_path / "a.npz").read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 3])
    code, out, err = run_cli(["ingest", tmp_path / "cut.npz", "--out", tmp_path / "o", "--strict"])
    assert code in (1, 2) and "Traceback" not in err
    assert "cut.npz" in err + out


@pytest.mark.parametrize("compiled", [False, True])
@pytest.mark.parametrize("suffix", TEXT_FORMATS)
def test_a_cut_anywhere_in_a_line_warns(tmp_path, monkeypatch, suffix, compiled):
    """Every cut inside one line, its leading spaces included (a cut there loses the record as
    surely as one in its digits; it once passed silently), keeps the records before it and
    names that line; on the numpy path and on the compiled scanner's (forced for a small
    file by its size threshold)."""
    import torsion.ingest.textblocks as textblocks

    if compiled:
        if suffix == ".log":
            pytest.skip("candump has no compiled scanner")
        monkeypatch.setattr(textblocks, "COMPILED_MIN_BYTES", 0)
    whole = write_can_log(tmp_path / f"whole{suffix}", count=24)
    text = whole.read_text()
    lines = text.splitlines(keepends=True)
    middle = max(i for i, line in enumerate(lines) if "cf00400" in line.lower()) - 3
    start = sum(len(line) for line in lines[:middle])
    kept = _frame_lines_before(text, start + 1)
    broken = tmp_path / f"cut{suffix}"
    for k in range(1, len(lines[middle]) - 1):
        broken.write_text(text[: start + k])
        log = ingest.read(broken)
        assert len(log.can_frames) == kept, k
        warning = [w for w in log.warnings if "truncated" in w]
        assert len(warning) == 1 and f"line {middle + 1}," in warning[0], (k, log.warnings)
