"""Errors of the calibration package: each message names the file, target, option or key."""

from torsion.errors import TorsionError


class CalibrationError(TorsionError, ValueError):
    """Settings of a calibration that cannot be used (free parameters, bounds, methods …)."""


class TargetError(CalibrationError):
    """A targets file, campaign folder or target that cannot be used."""
