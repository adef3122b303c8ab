"""The settings that track a run: one frozen object, stored with every tracking result.

A measured run and every prediction compared with it are tracked with the same
:class:`TrackingSettings` (the calibration's like-for-like rule): the object is saved beside the
result (``TrackingResult.to_json_dict()["settings"]``) and loaded wherever the run is tracked
again. Fields are the keyword options of :func:`~torsion.ingest.tracking.track.track_run`, with
its defaults and meanings.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from typing import Any

from .errors import TrackingError


@dataclass(frozen=True)
class TrackingSettings:
    """How a run is tracked (see :func:`~torsion.ingest.tracking.track.track_run` for each)."""

    orders: tuple[float, ...] = (3.0,)
    method: str = "map"
    rpm_step: float = 5.0
    amplitude: str = "peak"
    channels: tuple[str, ...] | None = None
    reference: str | None = None
    window: str = "hann"
    correction: str = "amplitude"
    db: bool = False
    db_reference_rpm: float = 1.0
    frame_s: float | None = None
    resolution_hz: float | None = None
    frame_revolutions: float | None = None
    frame_span_rpm: float = 40.0
    cut_from: str = "order"
    band_orders: float | None = None
    band_hz: float | None = None
    bandwidth_hz: float | None = None
    bandwidth_fraction: float | None = None
    filter_order: int = 2
    joint_neighbours: bool = True
    direction: str = "auto"
    trend_cutoff_hz: float = 2.0
    max_map_order: float | None = None
    maps: bool = True
    keep_waveforms: bool = True

    def __post_init__(self) -> None:
        orders = self.orders
        if isinstance(orders, int | float):
            orders = (orders,)
        object.__setattr__(self, "orders", tuple(float(o) for o in orders))
        if self.channels is not None:
            object.__setattr__(self, "channels", tuple(str(c) for c in self.channels))

    def kwargs(self) -> dict[str, Any]:
        """The keyword arguments of ``track_run`` these settings stand for."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def with_(self, **changes: Any) -> TrackingSettings:
        """A copy with ``changes`` (unknown names are an error naming them)."""
        unknown = sorted(set(changes) - {f.name for f in fields(self)})
        if unknown:
            raise TrackingError(f"unknown tracking setting(s): {', '.join(unknown)}")
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["orders"] = list(self.orders)
        if self.channels is not None:
            out["channels"] = list(self.channels)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrackingSettings:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise TrackingError(f"unknown tracking setting(s): {', '.join(unknown)}")
        return cls(**data)
