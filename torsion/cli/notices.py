"""The one rule for a command's warnings (every ``torsion`` command goes through it).

A command collects its warnings in ``args.notices`` (a :class:`Notices`, set by
:func:`torsion.cli.main.main`) and says which file holds all of them (``where``). When the command
has finished, :func:`emit` prints them on stderr, after the command's progress and output, ranked
by consequence (:mod:`torsion.warning_kinds`: result, data, note):

- every **result** warning in full (one that changed what was calibrated, simulated or
  reported), each text once;
- the others in full too when there are at most :data:`SHOWN` warnings in all; else one line
  per kind with its count per category ("22 data warnings: tooth spacing 15, sweep rate 5, … —
  see warnings.txt"); a command whose warnings are in no file prints them all;
- no line longer than :data:`WIDTH` characters (longer texts wrap, nothing is cut), and the
  files under the folders the command names (:meth:`Notices.relative_to`: the campaign's)
  written relative to them;
- ``--quiet`` prints none of them;
- ``--strict`` makes them an error: one line naming the count, the first one and the file, exit 2.

Library code never prints: it returns or records its warnings, the command hands them here.
"""

from __future__ import annotations

import sys
import textwrap
from collections.abc import Iterable
from pathlib import Path
from typing import IO

SHOWN = 10  # at most this many warnings in all: every one printed in full
WIDTH = 160  # characters per printed line at most (longer warnings wrap)


class WarningsAsErrors(Exception):
    """Raised by :func:`emit` under ``--strict`` (main prints its one line and exits 2)."""


class Notices:
    """The warnings of one command, in order, each text once."""

    def __init__(self) -> None:
        self._items: dict[str, None] = {}
        self.where: list[str] = []  # the files that hold every warning (summary.json, report)
        self.folders: list[str] = []  # paths under these are printed relative to them

    def add(self, text: str) -> None:
        text = " ".join(str(text).split())
        if text:
            self._items.setdefault(text, None)

    def extend(self, texts: Iterable[str], where: str | Path | None = None) -> None:
        for text in texts or ():
            self.add(text)
        if where is not None:
            self.kept_in(where)

    def kept_in(self, where: str | Path) -> None:
        """Name a file that holds every warning of the command."""
        if str(where) not in self.where:
            self.where.append(str(where))

    def relative_to(self, *folders: str | Path | None) -> None:
        """Print the paths under ``folders`` (the campaign's folder, the results folder)
        relative to them."""
        for folder in folders:
            if folder is not None and str(Path(folder).resolve()) not in self.folders:
                self.folders.append(str(Path(folder).resolve()))

    @property
    def items(self) -> list[str]:
        return list(self._items)

    def __len__(self) -> int:
        return len(self._items)


def notices_of(args) -> Notices:
    """The command's collector (a fresh one when a command function is called directly)."""
    notices = getattr(args, "notices", None)
    if notices is None:
        notices = Notices()
        args.notices = notices
    return notices


def add_options(parser) -> None:
    """``--quiet`` and ``--strict`` on a subcommand that does not define them itself."""
    dests = {action.dest for action in parser._actions}
    if "quiet" not in dests:
        parser.add_argument(
            "--quiet", action="store_true", help="no progress lines and no warnings on stderr"
        )
    if "strict" not in dests:
        parser.add_argument(
            "--strict", action="store_true", help="warnings are errors (exit status 2)"
        )


def _wrapped(text: str, first: str, stream: IO) -> None:
    for line in textwrap.wrap(
        text, WIDTH, initial_indent=first, subsequent_indent="      ", break_on_hyphens=False
    ):
        print(line, file=stream)


def emit(args, notices: Notices, stream: IO | None = None) -> None:
    """Print ``notices`` by the rule of this module; raise :class:`WarningsAsErrors` under
    ``--strict`` when there is any."""
    from torsion.warning_kinds import RESULT, group, relative

    stream = stream or sys.stderr
    items = notices.items
    if not items:
        return
    where = " and ".join(notices.where)
    if getattr(args, "strict", False):
        rest = f"; all {len(items)} in {where}" if where and len(items) > 1 else ""
        raise WarningsAsErrors(f"{len(items)} warning(s), errors under --strict: {items[0]}{rest}")
    if getattr(args, "quiet", False):
        return
    every = not where or len(items) <= SHOWN
    print(f"{len(items)} warning(s):", file=stream)
    for kinds in group(relative(t, notices.folders) for t in items):
        if kinds.kind == RESULT or every:
            if not every:
                _wrapped(f"{kinds.headline()} (each changed a result):", "  ", stream)
            for item in kinds.items:
                _wrapped(item.text, "  warning: ", stream)
        else:
            _wrapped(f"{kinds.headline()} — see {where}", "  ", stream)
    if where and every:
        print(f"  (also in {where})", file=stream)
    stream.flush()
