"""`torsion ingest` names a file that could not be read once, with the reason, and exits 1."""

import contextlib
import io
import json

from torsion.cli.main import main


def test_failed_file_named_once(tmp_path):
    bad = tmp_path / "notes.txt"
    bad.write_text("not a log\n")
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        code = main(["ingest", str(bad), "--out", str(tmp_path / "ingest")])
    assert code == 1
    lines = [line for line in out.getvalue().splitlines() if "failed:" in line]
    assert len(lines) == 1
    assert lines[0].count(str(bad)) == 1
    assert "unknown log format '.txt'" in lines[0]
    assert "IngestError" not in lines[0]

    summary = json.loads((tmp_path / "ingest" / "summary.json").read_text())
    (warning,) = summary["warnings"]
    assert warning.count(str(bad)) == 1 and "not ingested: unknown log format" in warning
