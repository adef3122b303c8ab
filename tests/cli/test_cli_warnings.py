"""The one warnings rule of every command (torsion.cli.notices): on stderr after the progress,
up to 10 in full, else every result warning in full and one line per kind of the rest with its
counts and the file holding them all; --quiet hides them; --strict makes them an error (one
line, exit 2)."""

from __future__ import annotations

import argparse
import io
import re
import subprocess
import sys
from pathlib import Path

import pytest

from torsion.cli.main import build_parser, main
from torsion.cli.notices import SHOWN, Notices, WarningsAsErrors, emit

SAMPLE_LOG = Path(__file__).parents[2] / "sample_data" / "logs" / "g10_full_wot.mcap"


def _emit(notices: Notices, **flags) -> str:
    stream = io.StringIO()
    emit(argparse.Namespace(quiet=False, strict=False, **flags), notices, stream)
    return stream.getvalue()


def test_ten_in_full_else_the_result_warnings_then_one_line_per_kind(tmp_path):
    notices = Notices()
    notices.extend([f"run r{i:02d}: a warning" for i in range(SHOWN)], where="out/summary.json")
    notices.add("run r00: a warning")  # the same text again: once
    lines = _emit(notices).splitlines()
    assert lines[0] == f"{SHOWN} warning(s):"
    assert lines[1 : 1 + SHOWN] == [f"  warning: run r{i:02d}: a warning" for i in range(SHOWN)]
    assert lines[-1] == "  (also in out/summary.json)"
    # more than SHOWN: every result warning in full (a long one wrapped, not cut, its file
    # relative to the campaign), the rest one line per kind with the counts per category
    campaign = tmp_path / "campaign"
    long = (
        f"calibration: run t08_r01: {campaign}/ingest/runs/t08_r01.csv: shuffle estimate 1.95 Hz "
        "rejected (" + "not consistent over the window, " * 8 + "): no shuffle target"
    )
    notices.extend(
        [long]
        + [
            f"{campaign}/logs/g{i}.mcap: channel 'rear_axle': 3 irregular tooth intervals"
            for i in (1, 2)
        ]
        + [f"{campaign}/logs/g3.mcap: channel 'gearbox_input': 1 missing pulses (dropouts) bridged"]
        + ["calibration: clutch relative RMS cannot be predicted at fidelity 'modal'"]
    )
    notices.relative_to(campaign)
    printed = _emit(notices)
    lines = printed.splitlines()
    assert lines[0] == f"{SHOWN + 5} warning(s):"
    assert lines[1] == "  1 result warning: targets dropped 1 (each changed a result):"
    data = next(i for i, line in enumerate(lines) if "data warnings" in line)
    assert data > 3  # wrapped over several lines
    assert " ".join(line.strip() for line in lines[2:data]) == "warning: " + long.replace(
        f"{campaign}/", ""
    )
    assert lines[data] == (
        f"  {SHOWN + 3} data warnings: other {SHOWN}, irregular teeth 2, dropouts 1 — see "
        "out/summary.json"
    )
    assert lines[data + 1] == (
        "  1 note: targets the fidelity cannot predict 1 — see out/summary.json"
    )
    assert len(lines) == data + 2 and max(len(line) for line in lines) <= 160
    assert str(campaign) not in printed


def test_warnings_in_no_file_are_all_printed_quiet_hides_strict_raises():
    notices = Notices()
    notices.extend(f"w{i}" for i in range(12))
    assert len(_emit(notices).splitlines()) == 13  # nothing is hidden when no file holds them
    assert _emit(notices, **{}) != ""
    stream = io.StringIO()
    emit(argparse.Namespace(quiet=True, strict=False), notices, stream)
    assert stream.getvalue() == ""
    notices.kept_in("out/report.html")
    with pytest.raises(WarningsAsErrors, match=r"^12 warning\(s\).*: w0; all 12 in out/report"):
        emit(argparse.Namespace(quiet=True, strict=True), notices, io.StringIO())
    emit(argparse.Namespace(quiet=False, strict=True), Notices(), io.StringIO())  # none: fine


def test_every_command_has_quiet_and_strict():
    parser = build_parser()
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    for name, command in sub.choices.items():
        dests = {a.dest for a in command._actions}
        assert {"quiet", "strict"} <= dests, name


def test_a_model_command_prints_its_warning_after_its_output(capsys):
    # 5000 N m is beyond the preset clutch's static capacity of 3200 N m (model/presets)
    assert main(["modes", "--gear", "10", "--torque", "5000"]) == 0
    out, err = capsys.readouterr()
    assert "clutch" in out
    assert err.startswith("1 warning(s):\n  warning: mean torque 5000 N m is beyond")
    assert main(["modes", "--gear", "10", "--torque", "5000", "--quiet"]) == 0
    assert capsys.readouterr().err == ""
    assert main(["modes", "--gear", "10", "--torque", "5000", "--strict"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1
    assert err.startswith("torsion modes: error: 1 warning(s), errors under --strict: mean")


def _ingest_process(out, *options):
    """``torsion ingest`` of the sample log in a real process (stderr not a TTY)."""
    assert SAMPLE_LOG.is_file(), f"{SAMPLE_LOG} missing: the sample campaign is package data"
    argv = [sys.executable, "-m", "torsion.cli.main", "ingest", str(SAMPLE_LOG), "--out", str(out)]
    return subprocess.run([*argv, *options], capture_output=True, text=True, check=False)


@pytest.mark.slow  # 10 s or more on 2 shared cores (issue 27's quick tier)
def test_ingest_prints_its_warnings_after_its_progress(tmp_path):
    """A real process, stderr not a TTY: the progress lines, then the warnings, each once."""
    done = _ingest_process(tmp_path / "a")
    assert done.returncode == 0, done.stderr
    err = done.stderr.splitlines()
    header = next(i for i, line in enumerate(err) if re.fullmatch(r"\d+ warning\(s\):", line))
    assert any(line.startswith("[1/1]") for line in err[:header])  # progress first
    n = int(err[header].split()[0])
    warnings = [line for line in err[header + 1 :] if line.startswith("  warning: ")]
    assert n == len(warnings) == len(set(warnings)) and 0 < n <= SHOWN
    assert err[-1] == f"  (also in {tmp_path / 'a' / 'summary.json'})"
    # the summary line on stdout says the same count
    assert f"{n} warning{'' if n == 1 else 's'} ->" in done.stdout
    quiet = _ingest_process(tmp_path / "b", "--quiet")
    assert quiet.returncode == 0 and quiet.stderr == ""
    strict = _ingest_process(tmp_path / "c", "--strict", "--quiet")
    assert strict.returncode == 2
    assert strict.stderr.startswith("torsion ingest: error: ") and strict.stderr.count("\n") == 1


@pytest.mark.slow  # 10 s or more on 2 shared cores (issue 27's quick tier)
def test_report_prints_the_reports_warnings_with_the_file(tmp_path, capsys):
    from tests.reports.campaign import make_campaign

    root = make_campaign(tmp_path / "results", calibration=False)
    assert main(["report", str(root), "--workers", "1"]) == 0
    out, err = capsys.readouterr()
    n = int(re.search(r"(\d+) warnings", out).group(1))
    lines = err.splitlines()
    header = lines.index(f"{n} warning(s):")
    assert lines[header - 1].startswith("report figures [1/1")  # after the progress
    lines = lines[header:]
    assert sum(line.startswith("  warning: ") for line in lines) == min(n, SHOWN)
    assert str(root / "report.html") in lines[-1]
