"""The one error base of the workbench.

Every failure the user can act on (a file, option, key or value that cannot be used) is a
:class:`TorsionError`. Its message is one line that names the place (file, line, option, key) and
says what was expected; ``torsion.cli.main`` prints it without a traceback and exits with 2. Any
other exception is a defect of the workbench: the command line asks for a bug report.

The package error bases (``ParameterError``, ``NetworkError``, ``IngestError``, ``TrackingError``,
``CalibrationError``, ``SimulationError`` …) subclass it; most also subclass ``ValueError`` so that
existing callers that catch ``ValueError`` keep working.
"""

from __future__ import annotations


class TorsionError(Exception):
    """A failure caused by the input, with a one-line message naming the place."""


class InputError(TorsionError, ValueError):
    """A command-line option, file or value that cannot be used."""


class OutputError(TorsionError, ValueError):
    """An output that would overwrite an input, a measured log, or a folder another run holds."""


class ResourceError(TorsionError, ValueError):
    """A grid, simulation or output larger than the limit (``--max-memory`` / ``--max-points``)."""
