"""The in-memory types every reader returns and every analysis takes.

One type per concept (house style, after MNE-Python's ``Raw``): whatever the source format — the
workbench's MCAP test log, MF4, CSV, NumPy, a simulation — readers return a :class:`TestLog`;
an acceleration run cut out of it is a :class:`Run`. Analyses (speed, tracking) take these types
or plain arrays, never a file format.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np


@dataclass
class SampledChannel:
    """A uniformly sampled signal.

    ``unit`` is the unit of ``data`` as engineers label it: ``V`` for a raw magnetic-pickup signal,
    ``rpm`` for a speed, ``deg`` for an angle. ``meta`` carries sensor metadata, e.g.
    ``{"location": "gearbox_input", "teeth": 60}``.
    """

    name: str
    unit: str
    start_s: float
    rate_hz: float
    data: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)

    @property
    def time_s(self) -> np.ndarray:
        return self.start_s + np.arange(len(self.data)) / self.rate_hz

    @property
    def duration_s(self) -> float:
        return len(self.data) / self.rate_hz


@dataclass
class EdgeChannel:
    """Edge timestamps from a counter-type encoder card (one timestamp per tooth edge)."""

    name: str
    edge_times_s: np.ndarray
    meta: dict[str, Any] = field(default_factory=dict)


@dataclass
class TestLog:
    """Everything one logger file (or one simulated test) holds.

    ``can_frames`` is a table with columns ``time_s, arbitration_id, is_extended, dlc, data``
    (``data`` as ``bytes``) and optionally ``channel``; ``metadata`` holds test metadata (vehicle,
    gear, load, throttle …); ``warnings`` collects every problem met while reading, each naming the
    file and the place, so that reports can carry them.
    """

    __test__ = False  # not a pytest test class despite the name

    source: str
    channels: dict[str, SampledChannel] = field(default_factory=dict)
    edges: dict[str, EdgeChannel] = field(default_factory=dict)
    can_frames: Any = None  # pandas.DataFrame or None
    metadata: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)


@dataclass
class Run:
    """One acceleration run: speed channels in rpm on a common uniform time base.

    ``speeds_rpm`` maps a channel name (``flywheel``, ``gearbox_input`` …, each in its own shaft's
    speed) to an array sampled at ``rate_hz`` starting at ``start_s``. ``reference`` names the
    channel the run is tracked against (normally ``flywheel``; CAN engine speed when no flywheel
    pickup exists).
    """

    name: str
    start_s: float
    rate_hz: float
    speeds_rpm: dict[str, np.ndarray]
    reference: str = "flywheel"
    gear: int | None = None
    load: str | None = None  # "empty", "full" or a mass in kg as text
    load_kg: float | None = None
    throttle: str | None = None  # "wot" or "pot"
    source: str = ""
    metadata: dict[str, Any] = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)

    @property
    def time_s(self) -> np.ndarray:
        n = len(next(iter(self.speeds_rpm.values()))) if self.speeds_rpm else 0
        return self.start_s + np.arange(n) / self.rate_hz

    def require_finite(self, channels=None) -> Run:
        """The run itself when ``channels`` (default: every channel; unknown names are left to
        the caller) hold no gap (NaN); else a :class:`~torsion.ingest.errors.SpeedFileError`
        naming the file, line and column of the first gap (``metadata["gaps"]``, recorded by
        the speed-CSV reader)."""
        from .errors import SpeedFileError

        names = list(self.speeds_rpm) if channels is None else list(channels)
        gaps = self.metadata.get("gaps") or {}
        for name in names:
            values = self.speeds_rpm.get(name)
            if values is None or not np.isnan(values).any():
                continue
            where = gaps.get(name) or f"sample {int(np.flatnonzero(np.isnan(values))[0])}"
            raise SpeedFileError(
                f"{self.source or self.name}, {where}: expected a finite number in {name!r}, "
                f"found nan (a gap in the speeds)"
            )
        return self
