"""What ``torsion live`` says: the readers' warnings of a replayed log (a truncated BLF, an ASC
log's error frames) as ``torsion ingest`` gives them, every warning (the session's and each
run's) on the console by the one warnings rule, and a cut that is no resonance as ``torsion
track`` prints it."""

from __future__ import annotations

import io
import re
import shutil

from .conftest import external_file


def _truncated_blf(tmp_path, size: int = 300):
    """A copy of python-can's two-frame BLF cut at ``size`` of its 420 bytes: inside the second
    log container, whose first (bytes 144-272) holds whole frames."""
    copy = tmp_path / "cut.blf"
    shutil.copyfile(external_file("python-can/test_CanMessage.blf"), copy)
    with open(copy, "r+b") as f:
        f.truncate(size)
    return copy


def _replay(path):
    from torsion.workflow.live import LiveSession, LiveSettings, ManualClock
    from torsion.workflow.live.sources import ReplaySource

    return LiveSession([ReplaySource(path, rate=None)], LiveSettings(), clock=ManualClock()).run()


def test_a_truncated_blf_is_said(tmp_path):
    from torsion.ingest.readers import read

    path = _truncated_blf(tmp_path)
    summary = _replay(path)
    cut = [w for w in summary["warnings"] if "truncated" in w]
    assert cut and "truncated at byte 272 of 300 (header says 420 bytes" in cut[0]
    assert f"{path}" in cut[0]
    # ingest's reader says the same, once each, in the same order
    assert summary["warnings"][: len(read(path).warnings)] == read(path).warnings


def test_error_frames_of_an_asc_log_are_said():
    path = external_file("python-can/logfile.asc")
    summary = _replay(path)
    # logfile.asc holds 4 ErrorFrame lines (3 at 2.501 s and one at 30.806898 s)
    (errors,) = [w for w in summary["warnings"] if "error frames" in w]
    assert "4 error frames, at 2.501000 s, 2.501010 s, 2.501020 s, 30.806898 s" in errors


def test_the_console_gets_every_warning_grouped_as_ingest_s(tmp_path, capsys):
    """The command hands the session's and each run's warnings to torsion.cli.notices."""
    from torsion.cli.main import main

    path = _truncated_blf(tmp_path)
    summary = tmp_path / "s.json"
    assert main(["live", "--replay", str(path), "--rate", "max", "--summary", str(summary)]) == 0
    err = capsys.readouterr().err
    assert "3 warning(s):" in err
    assert "truncated at byte 272 of 300" in err and f"(also in {summary})" in err


def test_run_warnings_reach_the_console():
    from torsion.workflow.live.cli_support import summary_warnings

    summary = {
        "warnings": ["replay:x: stopped before the end of the log: 3 of its 9 frames"],
        "runs": [
            {"name": "r01", "warnings": ["r01: the session was stopped", "cut leaves its band"]}
        ],
    }
    assert summary_warnings(summary) == [
        "replay:x: stopped before the end of the log: 3 of its 9 frames",
        "r01: the session was stopped",
        "r01: cut leaves its band",
    ]


def test_no_resonance_is_printed_as_track_prints_it():
    from torsion.ingest.tracking.resonance import Resonance

    from torsion.workflow.live.cli_support import print_summary

    nan = float("nan")
    flat = Resonance(3.0, nan, nan, 65.03, "peak", nan, nan, nan, nan, nan, False, 65.03, 780.4)
    peak = Resonance(3.0, 914.8, 45.74, 88.66, "peak", 289, 14.5, 780, 1069, 0.16)
    summary = {
        "runs": [
            {
                "name": "r01",
                "start_s": 1.0,
                "end_s": 3.0,
                "gear": 10,
                "load": "full",
                "throttle": "wot",
                "channels": {"a": {"3": flat.to_json_dict()}, "b": {"3": peak.to_json_dict()}},
            }
        ],
        "dropped": {},
        "latency_p50_ms": None,
        "latency_p99_ms": None,
        "warnings": [],
    }
    out = io.StringIO()
    print_summary(summary, out)
    lines = out.getvalue().splitlines()
    assert lines[1].endswith(
        "a               order 3: critical - rpm, - Hz, peak 65.03 rpm, no "
        "resonance (max at 780 rpm)"
    )
    assert not re.search(r"\bnan\b", out.getvalue())
    assert lines[2].endswith("critical 914.8 rpm, 45.74 Hz, peak 88.66 rpm")
