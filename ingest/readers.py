"""``read(path)``: one entry point for every log format, dispatched by extension.

Every reader returns a :class:`ingest.types.TestLog` (house style, after MNE-Python's readers);
problems met while reading are in ``TestLog.warnings``, each naming the file and the place.
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from .errors import CorruptFileError, IngestError, is_damage
from .types import TestLog

FORMATS = {
    ".mcap": "workbench MCAP test log (or MCAP with JSON CAN frames)",
    ".mf4": "ASAM MDF 4 (asammdf): CAN bus logs, sampled channels",
    ".blf": "Vector BLF (python-can)",
    ".asc": "Vector ASC (python-can)",
    ".trc": "PEAK TRC (python-can)",
    ".log": "candump -L (python-can) or plain candump text",
    ".csv": "sampled CSV (time [s], name [unit] …) or python-can CSV of frames",
    ".npy": "NumPy: edge timestamps (1-D) or time + channels (2-D)",
    ".npz": "NumPy archive of channels",
}


def _is_can_csv(path: Path) -> bool:
    with open(path, encoding="utf-8", errors="replace") as handle:
        header = handle.readline().strip().lower().replace(" ", "")
    return header.startswith("timestamp,arbitration_id")


def read(
    path: str | os.PathLike, *, strict: bool = False, channel_names: list[str] | None = None
) -> TestLog:
    """Read any supported log into a :class:`TestLog`.

    One rule for every format: a damaged file (cut short, a corrupted block, a line that cannot
    be parsed) is read up to its last complete record, with a warning naming the byte or line and
    the last good timestamp; under ``strict`` that is a :class:`CorruptFileError`, as are
    malformed text lines. A file with no readable record is a :class:`CorruptFileError`.
    ``channel_names``: names of the columns of a 2-D ``.npy`` (or of a 1-D edge array).
    """
    path = Path(path)
    with _read_errors(path):
        log = _read(path, strict, channel_names)
    frames = 0 if log.can_frames is None else len(log.can_frames)
    _final_checks(path, log.warnings, frames or len(log.channels) or len(log.edges), strict)
    return log


@contextlib.contextmanager
def _read_errors(path: Path) -> Iterator[None]:
    """A reader's own exceptions as :class:`CorruptFileError` naming the file."""
    import struct
    import zipfile
    import zlib

    try:
        yield
    except IngestError:
        raise
    except (zipfile.BadZipFile, zlib.error, struct.error, EOFError, UnicodeDecodeError) as exc:
        raise CorruptFileError(
            f"{path}: damaged {_kind(path)} ({type(exc).__name__}: {exc})"
        ) from exc
    except (ValueError, KeyError, IndexError) as exc:
        raise CorruptFileError(f"{path}: not a readable {_kind(path)}: {exc}") from exc


def _final_checks(path: Path, warnings: list[str], records: int, strict: bool) -> None:
    damage = [w for w in warnings if is_damage(w)]
    if strict and damage:
        raise CorruptFileError(f"{damage[0]} (--strict)")
    if not records:
        why = f": {warnings[0]}" if warnings else ""
        raise CorruptFileError(f"{path}: no readable record ({_kind(path)}){why}")


CAN_FRAME_SUFFIXES = (".log", ".blf", ".asc", ".trc")


def is_can_frame_log(path: str | os.PathLike) -> bool:
    """A CAN frame log that :func:`read_chunks` can stream (candump, BLF, ASC, TRC, CAN CSV)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix in CAN_FRAME_SUFFIXES:
        return True
    return suffix == ".csv" and path.is_file() and _is_can_csv(path)


class FrameChunks:
    """A CAN frame log read in chunks (:class:`ingest.canlogs.CanFrameStream`), under the rules
    of :func:`read`: reader exceptions become :class:`CorruptFileError`, and after the last chunk
    a damaged file under ``strict``, or one without a readable frame, is an error.

    Iterate once; then ``warnings``, ``frames``, ``metadata`` and ``largest_chunk_bytes``.
    """

    def __init__(self, path: str | os.PathLike, strict: bool, chunk_frames: int | None) -> None:
        from .canlogs import CanFrameStream

        self.path = Path(path)
        if not self.path.is_file():
            raise IngestError(not_a_file(self.path))
        self.strict = strict
        self.stream = CanFrameStream(path, strict, chunk_frames)

    def __iter__(self) -> Iterator[Any]:
        with _read_errors(self.path):
            yield from self.stream
        _final_checks(self.path, self.stream.warnings, self.stream.frames, self.strict)

    def __getattr__(self, name: str) -> Any:
        if name == "stream":
            raise AttributeError(name)
        return getattr(self.stream, name)


def read_chunks(
    path: str | os.PathLike, *, strict: bool = False, chunk_frames: int | None = None
) -> FrameChunks:
    """The frames of a CAN frame log in chunks of about ``chunk_frames`` (see FrameChunks)."""
    return FrameChunks(path, strict, chunk_frames)


def not_a_file(path: Path) -> str:
    """Why ``path`` cannot be read as a log: missing, or a folder (its logs or a manifest are
    what ingest takes)."""
    if path.is_dir():
        return (
            f"{path}: a folder, not a log file: give its logs ({path}/*.mcap, …) or a campaign "
            "manifest (.toml)"
        )
    if not path.exists():
        return f"{path}: no such file"
    return f"{path}: not a regular file"


def _kind(path: Path) -> str:
    return FORMATS.get(path.suffix.lower(), "log").split(" (")[0]


def _read(path: Path, strict: bool, channel_names: list[str] | None) -> TestLog:
    if not path.is_file():
        raise IngestError(not_a_file(path))
    suffix = path.suffix.lower()
    if suffix == ".mcap":
        from .testlog import read_testlog

        return read_testlog(path)
    if suffix in (".mf4", ".mdf"):
        from .mf4 import read_mf4

        return read_mf4(path, strict)
    if suffix == ".blf":
        from .canlogs import read_blf

        return read_blf(path, strict)
    if suffix == ".asc":
        from .canlogs import read_asc

        return read_asc(path, strict)
    if suffix == ".trc":
        from .canlogs import read_trc

        return read_trc(path, strict)
    if suffix == ".log":
        from .canlogs import read_candump

        return read_candump(path, strict)
    if suffix == ".csv":
        if _is_can_csv(path):
            from .canlogs import read_can_csv

            return read_can_csv(path, strict)
        from .sampled import read_sampled_csv

        return read_sampled_csv(path, strict)
    if suffix in (".npy", ".npz"):
        from .sampled import read_numpy

        return read_numpy(path, channel_names)
    known = ", ".join(sorted(FORMATS))
    raise IngestError(f"{path}: unknown log format {path.suffix!r} (known: {known})")
