"""The console examples of the README and of docs/*.md are what the commands print today
(tests/readme_examples.py).

A changed figure fails here until the documents are regenerated with
``python tests/readme_examples.py --write``.
"""

from __future__ import annotations

import importlib.util
import re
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
    where = {c: f"expected in {d}, found in {found.get(c, 'no file')}" for c, d in missing.items()}
    assert not missing, f"examples no longer checked where expected: {where}"


def test_the_checker_reads_the_docs_folder():
    ex = _examples_module()
    text = "intro\n\n```console\n$ torsion modes --gear 3\nmode …\n```\n"
    text += "\n```bash\n$ torsion x\n```\n"  # not a console block: not an example
    assert ex.examples(text) == [(3, 5, "torsion modes --gear 3", ["mode …"])]
    names = [d.relative_to(ex.ROOT).as_posix() for d in ex.documents()]
    assert names[0] == "README.md"
    assert "docs/commands.md" in names


def _slug(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    text = heading.strip().lower()
    text = re.sub(r"[^\w\- ]", "", text)
    return text.replace(" ", "-")


def test_slug_is_githubs():
    assert _slug("`torsion demo` — the whole workbench") == "torsion-demo--the-whole-workbench"
    assert _slug("`torsion optimize clutch` — the study's") == "torsion-optimize-clutch--the-studys"


def test_links_between_the_documents_resolve():
    """Every relative link of the README, docs/*.md and benchmarks/README.md names an existing
    file and, with ``#anchor``, one of its headings."""
    root = HERE.parent
    docs = [root / "README.md", root / "benchmarks" / "README.md", *(root / "docs").glob("*.md")]
    broken = []
    for doc in docs:
        for number, line in enumerate(doc.read_text(encoding="utf-8").split("\n"), start=1):
            for target in re.findall(r"\]\(([^)\s]+)\)", line):
                if re.match(r"[a-z]+:", target):
                    continue  # an absolute URL
                path, _, anchor = target.partition("#")
                file = (doc.parent / path).resolve() if path else doc
                where = f"{doc.relative_to(root)} line {number}: ({target})"
                if not file.exists():
                    broken.append(f"{where}: no file {path}")
                elif anchor:
                    headings = re.findall(r"^#+ (.+)$", file.read_text(encoding="utf-8"), re.M)
                    if anchor not in {_slug(h) for h in headings}:
                        broken.append(f"{where}: no heading with the anchor #{anchor}")
    assert not broken, "\n".join(broken)


@pytest.mark.slow
def test_readme_console_examples_are_current(capsys):
    ex = _examples_module()
    rc = ex.main([])
    assert rc == 0, capsys.readouterr().err
