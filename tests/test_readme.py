"""The console examples of the README and of docs/*.md are what the commands print today
(tests/readme_examples.py).

A changed figure fails here until the documents are regenerated with
``python tests/readme_examples.py --write``.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent

# Every example the check ran when the README held the whole manual (issue 26 moved most of them
# into docs/): an example dropped, or moved into a file the check does not read, fails here.
CHECKED_EXAMPLES = {
    "torsion demo --out torsion-demo": "README.md",
    "torsion modes --gear 10 --load full": "docs/commands.md",
    "torsion simulate --gear 10 --load full --throttle wot --out run.csv": "docs/commands.md",
    "torsion simulate --out run.csv && torsion track run.csv --orders 3 --method vkf "
    "--json track.json --plot plots/": "docs/commands.md",
}


def _examples_module():
    spec = importlib.util.spec_from_file_location("readme_examples", HERE / "readme_examples.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_checker_catches_a_stale_figure():
    ex = _examples_module()
    printed = "   7      44.71 Hz    21.1%  clutch       s (90.1%)\nwall time 3.40 s\n"
    assert ex.compare(["   7      44.71 Hz     8.3%  clutch       s (90.1%)"], printed)
    assert not ex.compare(["   7      44.71 Hz    21.1%  clutch       s (90.1%)", "…"], printed)
    assert not ex.compare(["wall time 1.6 s"], printed)  # machine-dependent: shape only
    assert not ex.compare(["   7      44.71 Hz  …  clutch  …"], printed)


def test_every_example_is_still_checked():
    ex = _examples_module()
    found = {
        command: doc.relative_to(ex.ROOT).as_posix()
        for doc, _start, _end, command, _shown in ex.all_examples()
    }
    missing = {c: d for c, d in CHECKED_EXAMPLES.items() if found.get(c) != d}
    assert not missing, "examples no longer checked where expected (command: file): " + str(
        {c: f"expected in {d}, found in {found.get(c, 'no checked file')}" for c, d in missing.items()}
    )


def test_the_checker_reads_the_docs_folder(tmp_path):
    ex = _examples_module()
    text = "intro\n\n```console\n$ torsion modes --gear 3\nmode …\n```\n\n```bash\n$ torsion x\n```\n"
    assert ex.examples(text) == [(3, 5, "torsion modes --gear 3", ["mode …"])]
    names = [d.relative_to(ex.ROOT).as_posix() for d in ex.documents()]
    assert names[0] == "README.md"
    assert "docs/commands.md" in names


@pytest.mark.slow
def test_readme_console_examples_are_current(capsys):
    ex = _examples_module()
    rc = ex.main([])
    assert rc == 0, capsys.readouterr().err
