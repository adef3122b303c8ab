"""The demo's closing lines (report, recording, results) stay readable with a long ``--out``:
a path of 150 characters (an absolute folder deep in a project, a test's temporary folder)
puts the note on a line of its own, so no line repeats a long path beside its note."""

from __future__ import annotations

from torsion.workflow.demo import OUTPUT_LINE, _print_output


def test_a_short_path_keeps_its_note_on_the_line(capsys):
    _print_output("results", "torsion-demo/", "184 MB: ingest, tracking; delete it when done")
    assert capsys.readouterr().out == (
        "results:   torsion-demo/ (184 MB: ingest, tracking; delete it when done)\n"
    )


def test_a_long_path_puts_its_note_on_the_next_line(capsys):
    path = "/" + "/".join(["a_rather_long_folder_name"] * 6)  # 156 characters
    note = "184 MB: ingest, tracking, calibration, simulation, report; delete it when done"
    _print_output("results", path, note)
    lines = capsys.readouterr().out.splitlines()
    assert lines == [f"results:   {path}", f"           ({note})"]
    assert len(lines[1]) <= OUTPUT_LINE < len(f"results:   {path} ({note})")
