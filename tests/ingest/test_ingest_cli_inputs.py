"""What ``torsion ingest`` says of inputs it cannot read (a new user's first tries): a folder or
a missing file named for what it is; nothing to read at all is a usage error before any output
folder is made; a batch with one bad input goes on, that input's failure said once."""

from __future__ import annotations

import json

from torsion.cli.main import main


def _candump(path):
    lines = [f"({1.0 + 0.01 * k:.6f}) can0 0CF00400#FF7D7D{k % 256:02X}1A00FFFF" for k in range(50)]
    path.write_text("\n".join(lines) + "\n", encoding="ascii")
    return path


def test_a_folder_or_missing_file_alone_is_a_usage_error(tmp_path, capsys):
    (tmp_path / "logs").mkdir()
    out = tmp_path / "out"
    assert main(["ingest", str(tmp_path / "logs"), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "logs: a folder, not a log file" in err and "manifest" in err
    assert main(["ingest", str(tmp_path / "nothere.log"), "--out", str(out)]) == 2
    assert "nothere.log: no such file" in capsys.readouterr().err
    assert not out.exists()


def test_one_missing_file_in_a_batch_is_said_once_and_the_rest_ingested(tmp_path, capsys):
    good = _candump(tmp_path / "bus.log")
    out = tmp_path / "out"
    assert main(["ingest", str(tmp_path / "gone.log"), str(good), "--out", str(out)]) == 1
    captured = capsys.readouterr()
    printed = captured.out + captured.err
    # the progress line and the failed line, not a third time as a warning
    assert printed.count("no such file") == 2 and "not ingested" not in printed
    assert "failed: " in captured.out and "no such file" in captured.out
    summary = json.loads((out / "summary.json").read_text())
    assert [f["file"] for f in summary["failures"]] == [str(tmp_path / "gone.log")]
    assert any("gone.log: not ingested" in w for w in summary["warnings"])  # kept in the file
    assert len(summary["files"]) == 1
