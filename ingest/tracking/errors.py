"""Errors of the tracking package: ``ValueError`` subclasses whose messages a user can act on.

The command line prints them without a traceback; each names the file, line, column, channel or
option concerned, what was expected and what was found.
"""

from __future__ import annotations

from torsion.ingest.errors import SpeedFileError

from torsion.errors import TorsionError

__all__ = ["SpeedFileError", "TrackingError"]


class TrackingError(TorsionError, ValueError):
    """A tracking request that cannot be carried out (unknown channel, order above Nyquist …)."""
