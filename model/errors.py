"""Errors of the model package: each message says where (file, option, key) and what was wrong."""

from torsion.errors import TorsionError


class ParameterError(TorsionError, ValueError):
    """A parameter file, override or key that cannot be used."""


class NetworkError(TorsionError, ValueError):
    """A network description that cannot be assembled."""
