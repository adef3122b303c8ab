"""A command's outputs, checked before any work (the writing itself: :mod:`torsion.fileio`).

- :func:`check_outputs`: an output option that resolves (through symlinks and hard links) to one
  of the command's inputs is refused, naming both; an existing measured log is never overwritten
  unless ``force``; an output that cannot be written (:func:`check_writable`: its folder is
  read-only, a file, not creatable) is refused.
"""

from __future__ import annotations

import contextlib
import os
import secrets
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from torsion.errors import OutputError
from torsion.fileio import (
    DATA_SUFFIXES_SKIPPED,
    LOG_SUFFIXES,
    STDOUT,
    _files_under,
    check_output_kind,
)


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def is_measured_log(path: Path) -> bool:
    """Measured data: a file in a format ingest reads (:data:`LOG_SUFFIXES`: CAN and test logs,
    MF4, speed and CAN CSV, NumPy arrays)."""
    return path.suffix.lower() in LOG_SUFFIXES


def check_outputs(
    outputs: dict[str, Any],
    inputs: Iterable[str | os.PathLike],
    *,
    force: bool = False,
    output_folders: Iterable[str] = (),
) -> None:
    """Refuse an output that is one of the inputs (resolved, through symlinks and hard links).

    ``outputs`` maps an option (``--json``) to its path; ``inputs`` are the files and folders the
    command reads. A folder input protects the data files inside it. ``output_folders`` names the
    options that are folders. An existing measured log (:data:`LOG_SUFFIXES`, CAN CSV) is refused
    unless ``force``.
    """
    input_paths = [Path(p) for p in inputs if p is not None and str(p) != ""]
    folders = set(output_folders)
    for option, value in outputs.items():
        if value is None or str(value) == "" or (str(value) == STDOUT and option not in folders):
            continue
        out = Path(value)
        if option in folders:
            if out.exists() and not out.is_dir():
                raise OutputError(f"{option} {out}: exists and is not a folder")
            _refuse_input_folder(option, out, input_paths, force)
        else:
            check_output_kind(out, option)
        resolved = out.resolve()
        for source in input_paths:
            if not source.exists():
                continue
            if source.is_dir():
                src = source.resolve()
                if option in folders:
                    if resolved == src:
                        raise OutputError(
                            f"{option} {out}: is the input folder {source}; choose another folder"
                        )
                    continue
                if out.exists() and out.is_file() and resolved.is_relative_to(src):
                    for inner in _files_under(src):
                        if inner.suffix.lower() in DATA_SUFFIXES_SKIPPED:
                            continue  # outputs of the command itself
                        if _same_file(out, inner):
                            raise OutputError(
                                f"{option} {out}: would overwrite the input {inner} (in {source})"
                            )
                continue
            if resolved == source.resolve() or _same_file(out, source):
                raise OutputError(
                    f"{option} {out}: is the input {source} (the same file); refusing to "
                    "overwrite an input, choose another output"
                )
        if option not in folders and out.is_file() and not force and is_measured_log(out):
            raise OutputError(
                f"{option} {out}: the file exists and is a measured log; refusing to overwrite "
                "it (give --force to replace it)"
            )
        check_writable(out, option, folder=option in folders)


def check_writable(path: str | os.PathLike, option: str = "", folder: bool = False) -> None:
    """Before any work: the output ``path`` (a file, or with ``folder`` a folder) can be
    written. Its folder, or the nearest existing one above it that would hold the folders to
    create, must be a folder in which a file can be made: a temporary file is created there
    and removed (which catches permissions, read-only mounts and a full inode table alike).
    Else an :class:`OutputError` naming ``option`` and the path as given, and the reason."""
    if str(path) == STDOUT or str(path) == "":
        return
    target = Path(path)
    name = f"{option} {path}" if option else str(path)
    where = target if folder else target.parent
    while not os.path.lexists(where) and where != where.parent:
        where = where.parent
    if not where.is_dir():
        what = "is not a folder" if where.exists() else "is a dangling symlink"
        raise OutputError(f"{name}: cannot write there: {where} {what}")
    probe = where / f".torsion-probe.{secrets.token_hex(4)}.tmp"
    try:
        fd = os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o600)
    except OSError as exc:
        reason = exc.strerror or type(exc).__name__
        inside = "inside it" if where == target else f"in the folder {where}"
        raise OutputError(f"{name}: cannot write {inside} ({reason})") from None
    os.close(fd)
    with contextlib.suppress(OSError):
        probe.unlink()


def _refuse_input_folder(option: str, out: Path, inputs: list[Path], force: bool) -> None:
    """A results folder may not be the folder an input file lies in, unless ``force``: the
    command would write its files (report.html, runs/ …) among the user's."""
    if force:
        return
    resolved = out.resolve()
    for source in inputs:
        if source.is_file() and source.resolve().parent == resolved:
            raise OutputError(
                f"{option} {out}: is the folder of the input {source}; choose a separate "
                "results folder (or give --force to write next to the inputs)"
            )
