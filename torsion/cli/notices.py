"""The one rule for a command's warnings (every ``torsion`` command goes through it).

A command collects its warnings in ``args.notices`` (a :class:`Notices`, set by
:func:`torsion.cli.main.main`) and says which file holds all of them (``where``). When the command
has finished, :func:`emit` prints them on stderr, after the command's progress and output:

- the first :data:`SHOWN` in full (``warning: …``), each text once;
- then how many more there are and the file that holds them all; a command whose warnings are in
  no file prints them all;
- ``--quiet`` prints none of them;
- ``--strict`` makes them an error: one line naming the count, the first one and the file, exit 2.

Library code never prints: it returns or records its warnings, the command hands them here.
"""

from __future__ import annotations

import sys
from collections.abc import Iterable
from pathlib import Path
from typing import IO

SHOWN = 10  # warnings printed in full; the rest are counted and pointed to


class WarningsAsErrors(Exception):
    """Raised by :func:`emit` under ``--strict`` (main prints its one line and exits 2)."""


class Notices:
    """The warnings of one command, in order, each text once."""

    def __init__(self) -> None:
        self._items: dict[str, None] = {}
        self.where: list[str] = []  # the files that hold every warning (summary.json, report)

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


def emit(args, notices: Notices, stream: IO | None = None) -> None:
    """Print ``notices`` by the rule of this module; raise :class:`WarningsAsErrors` under
    ``--strict`` when there is any."""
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
    shown = items if not where else items[:SHOWN]
    print(f"{len(items)} warning(s):", file=stream)
    for text in shown:
        print(f"  warning: {text}", file=stream)
    if len(items) > len(shown):
        print(f"  … and {len(items) - len(shown)} more in {where}", file=stream)
    elif where:
        print(f"  (also in {where})", file=stream)
    stream.flush()
