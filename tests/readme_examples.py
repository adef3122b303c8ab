"""The console examples of the README and the manual (docs/*.md), run for real: check them, or
write them anew.

    python tests/readme_examples.py [--all]     # check: exit 1 and a diff when a figure went stale
    python tests/readme_examples.py --write     # rewrite the examples from real runs

Every ```console block of README.md and of each docs/*.md whose first line is ``$ torsion …`` is
an example: its command (``&&``-joined commands run in order) runs in a scratch folder, and every
line the document shows must be a line of what it printed, figure for figure. A block may leave
lines out (a ``…`` line stands for them) and leave out part of a line (``…`` inside a line stands
for any text). Figures that change from run to run and machine to machine (wall times, sizes,
folders) are compared by shape only. ``--write`` puts the real figures into the document lines of
the same shape. ``tests/test_readme.py`` runs the check in the test suite; the demo's example (a
minute of calibration) only with ``--all``.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import os
import re
import shlex
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
NUMBER = re.compile(r"[-+]?(?:\d+\.?\d*|\.\d+)(?:e[-+]?\d+)?", re.IGNORECASE)
# lines whose figures depend on the machine or the moment: compared by shape only
VOLATILE = ("wall time", "time:", "report:", "recording:", "results:", " s)", "MB")
ELLIPSIS = ("…", "...")


def examples(text: str) -> list[tuple[int, int, str, list[str]]]:
    """(first line index, end index, command, shown lines) of each console example."""
    lines = text.split("\n")
    out = []
    i = 0
    while i < len(lines):
        if lines[i].strip() == "```console" and i + 1 < len(lines):
            j = i + 1
            while j < len(lines) and lines[j].strip() != "```":
                j += 1
            block = lines[i + 1 : j]
            if block and block[0].startswith("$ torsion "):
                out.append((i + 1, j, block[0][2:], block[1:]))
            i = j
        i += 1
    return out


def documents() -> list[Path]:
    """The files whose console examples are checked: the README, then every docs/*.md."""
    return [README, *sorted((ROOT / "docs").glob("*.md"))]


def all_examples() -> list[tuple[Path, int, int, str, list[str]]]:
    """(document, first line index, end index, command, shown lines) of every example."""
    return [
        (doc, *example)
        for doc in documents()
        for example in examples(doc.read_text(encoding="utf-8"))
    ]


def shape(line: str) -> str:
    return NUMBER.sub("#", " ".join(line.split()))


def _matches(shown: str, actual: str) -> bool:
    """``…`` inside a shown line stands for any text (a column left out, the rest of a line)."""
    volatile = any(v in shown for v in VOLATILE)
    norm = shape if volatile else (lambda t: " ".join(t.split()))
    pieces = [norm(p.strip()) for p in shown.split("…")]
    pattern = r"\s*.*?\s*".join(re.escape(p) for p in pieces)
    return re.fullmatch(pattern, norm(actual)) is not None


def compare(shown: list[str], printed: str) -> list[str]:
    """Lines an example shows that the command did not print (in order)."""
    actual = printed.split("\n")
    problems, k = [], 0
    for line in shown:
        if line.strip() in ELLIPSIS or not line.strip():
            continue
        for j in range(k, len(actual)):
            if _matches(line, actual[j]):
                k = j + 1
                break
        else:
            same_shape = [a for a in actual if shape(a) == shape(line)]
            hint = f"\n      now: {same_shape[0]}" if same_shape else " (no line of that shape)"
            problems.append(f"    shown: {line}{hint}")
    return problems


def rewrite(shown: list[str], printed: str) -> list[str]:
    """``shown`` with each line replaced by the printed line of the same shape (a line with a
    ``…`` is kept as written when it still matches, else replaced whole)."""
    actual = printed.split("\n")
    out = []
    for line in shown:
        if line.strip() in ELLIPSIS or not line.strip():
            out.append(line)
            continue
        if any(_matches(line, a) for a in actual) and ("…" in line or line in actual):
            out.append(line)
            continue
        head = shape(line.split("…")[0].strip())
        match = next((a for a in actual if shape(a.strip()).startswith(head)), None)
        out.append(line if match is None else match)
    return out


def run_example(command: str, workdir: Path) -> str:
    """Run ``command`` (``&&``-joined torsion commands) in ``workdir``; what it printed."""
    from torsion.cli.main import main

    buffer = io.StringIO()
    cwd = os.getcwd()
    os.chdir(workdir)
    try:
        for part in command.split("&&"):
            argv = shlex.split(part)
            assert argv[0] == "torsion", part
            with contextlib.redirect_stdout(buffer), contextlib.redirect_stderr(io.StringIO()):
                rc = main(argv[1:])
            if rc:
                raise SystemExit(f"{part.strip()}: exit {rc}")
    finally:
        os.chdir(cwd)
    return buffer.getvalue()


def cheap(command: str) -> bool:
    """The examples the check runs by default (the demo's only with ``--all``)."""
    return not command.startswith("torsion demo")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--write", action="store_true", help="rewrite the documents' figures")
    parser.add_argument("--all", action="store_true", help="also the demo's example (slow)")
    args = parser.parse_args(argv)
    failed, written = [], []
    with tempfile.TemporaryDirectory() as scratch:
        for doc in documents():
            text = doc.read_text(encoding="utf-8")
            lines = text.split("\n")
            name = doc.relative_to(ROOT).as_posix()
            for start, end, command, shown in reversed(examples(text)):
                if not (args.all or cheap(command)):
                    continue
                # each example from a folder of its own, as a reader tries it (an example's
                # output is not an input to another's, which would need --force)
                printed = run_example(command, Path(tempfile.mkdtemp(dir=scratch)))
                if args.write:
                    lines[start + 1 : end] = rewrite(shown, printed)
                else:
                    problems = compare(shown, printed)
                    if problems:
                        head = f"{name} line {start + 1}: $ {command}"
                        failed.append(head + "\n" + "\n".join(problems))
            if args.write and "\n".join(lines) != text:
                doc.write_text("\n".join(lines), encoding="utf-8")
                written.append(name)
    if args.write:
        print("wrote " + (", ".join(written) if written else "nothing (every example current)"))
        return 0
    for f in failed:
        print(f, file=sys.stderr)
    if failed:
        print("regenerate with: python tests/readme_examples.py --write", file=sys.stderr)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
