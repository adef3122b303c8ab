"""A user DBC that matches none of a log's frames, or lacks a quantity runs are cut by, is said
per file; one that cantools cannot parse stops the batch once, before any file.

Truth: the generated candump log (tests.ingest.test_run_rows) carries EEC1, EEC2, ETC1, ETC2 and
CCVS1; the DBCs are written here with known messages, so which SPNs are missing is known.
"""

from __future__ import annotations

import json

import pytest

from tests.ingest.test_run_rows import write_drive_log
from torsion.cli.main import main

HEADER = 'VERSION ""\n\nNS_ :\n\nBS_:\n\nBU_:\n\n'
ONLY_EEC1 = (
    HEADER + "BO_ 2364540158 EEC1: 8 Vector__XXX\n"
    ' SG_ EngineSpeed : 24|16@1+ (0.125,0) [0|8031.875] "rpm" Vector__XXX\n\n'
    'BA_DEF_ SG_  "SPN" INT 0 524287;\nBA_ "SPN" SG_ 2364540158 EngineSpeed 190;\n'
)
UNRELATED = (
    HEADER + "BO_ 2566841342 EC1: 40 Vector__XXX\n"
    ' SG_ EngineSpeedAtPoint5 : 96|16@1+ (0.125,0) [0|8031.875] "rpm" Vector__XXX\n'
)


@pytest.fixture(scope="module")
def drive_log(tmp_path_factory):
    return write_drive_log(tmp_path_factory.mktemp("dbc") / "drive.log", seconds=4.0)


def _ingest(tmp_path, log, text):
    dbc = tmp_path / "user.dbc"
    dbc.write_text(text)
    code = main(["ingest", str(log), "--dbc", str(dbc), "--out", str(tmp_path / "out"), "--quiet"])
    summary = json.loads((tmp_path / "out" / "summary.json").read_text(encoding="utf-8"))
    return code, dbc, summary["warnings"]


def test_a_dbc_matching_no_frame_is_said(tmp_path, drive_log):
    frames = len(drive_log.read_text().splitlines())
    code, dbc, warnings = _ingest(tmp_path, drive_log, UNRELATED)
    assert code == 0
    (note,) = [w for w in warnings if "decodes none" in w]
    assert note.startswith(f"{drive_log}: the DBC {dbc} decodes none of the log's {frames} frames")
    assert "0xF004" in note  # the log's PGNs are listed


def test_a_dbc_without_the_gear_and_pedal_names_them(tmp_path, drive_log):
    code, dbc, warnings = _ingest(tmp_path, drive_log, ONLY_EEC1)
    assert code == 0
    (note,) = [w for w in warnings if "does not decode" in w]
    assert note.startswith(f"{drive_log}: ") and str(dbc) in note
    assert "the current gear (SPN 523 TransmissionCurrentGear, PGN 0xF005 ETC2)" in note
    assert "the accelerator pedal (SPN 91 AcceleratorPedalPosition1, PGN 0xF003 EEC2)" in note
    assert "the clutch switch (SPN 598" in note and "SPN 190" not in note  # EEC1 it decodes
    assert "SPN 1760" not in note  # the log carries no CVW: nothing to miss


def test_the_workbench_dbc_given_explicitly_warns_nothing(tmp_path, drive_log):
    from torsion.ingest.j1939 import workbench_dbc_path

    code, _, warnings = _ingest(tmp_path, drive_log, workbench_dbc_path().read_text())
    assert code == 0
    assert not [w for w in warnings if "does not decode" in w or "decodes none" in w]


def test_an_unparsable_dbc_fails_once_before_any_file(tmp_path, drive_log, capsys):
    dbc = tmp_path / "broken.dbc"
    dbc.write_text("BO_ garbage\n")
    out = tmp_path / "out"
    args = ["ingest", str(drive_log), str(drive_log.with_name("drive.log"))]
    code = main([*args, "--dbc", str(dbc), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count(f"{dbc}: cannot read the DBC file") == 1
    assert "Invalid syntax" in err  # cantools' reason
    assert not (out / "summary.json").exists()
