"""Errors the user can act on.

Every message names the file and the place (line, byte offset, block, timestamp) and says what was
expected and what was found. ``torsion.cli.main`` prints them without a traceback.
"""

from __future__ import annotations

from torsion.errors import TorsionError


class IngestError(TorsionError, ValueError):
    """A log, manifest or signal that cannot be ingested as asked."""


class CorruptFileError(IngestError):
    """A file whose structure is damaged (bad magic, corrupted compressed block …)."""


class MalformedLineError(IngestError):
    """A text log line that is not a valid record (raised under ``strict``)."""


class OrderLimitError(IngestError):
    """An order above teeth/2 was asked of a pulse sensor with that many teeth."""


class ManifestError(IngestError):
    """A campaign manifest that is not valid."""


class SpeedFileError(IngestError):
    """A speed file (CSV, MCAP, ingested run) that cannot be read as a run of speeds in rpm."""


class IngestFolderError(SpeedFileError):
    """An ingest folder (``runs.csv``, ``runs/``) that is not one, or a ``runs.csv`` cell that is
    not what its column holds."""


# Damaged logs, one rule for every format: a reader keeps every complete record before the
# damage and says where it is (byte or line, last good timestamp) in a warning holding one of
# these words; ``read(..., strict=True)`` turns such a warning into a CorruptFileError.
DAMAGE_WORDS = ("truncated", "corrupted", "unreadable", "stopped reading")


def is_damage(warning: str) -> bool:
    text = warning.lower()
    return any(word in text for word in DAMAGE_WORDS)
