"""Order tracking: speed fluctuation, tracked colormaps, order cuts, Vold-Kalman, resonances.

The entry point is :func:`track_run` (a :class:`~ingest.types.Run` → :class:`TrackingResult`);
:func:`track_speeds` takes plain arrays. Names are imported lazily so that ``torsion --help``
(which imports :mod:`ingest.tracking.cli`) does not load numpy and scipy.
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "track_run": "track",
    "TrackingSettings": "settings",
    "track_speeds": "track",
    "resolve_settings": "track",
    "TrackingResult": "result",
    "ChannelTracking": "result",
    "OrderTrack": "result",
    "order_key": "result",
    "TrackedMap": "maps",
    "TrackingPoints": "maps",
    "tracking_points": "maps",
    "frequency_map": "maps",
    "order_map": "maps",
    "to_angle_domain": "maps",
    "Resonance": "resonance",
    "find_resonance": "resonance",
    "vold_kalman": "vkf",
    "VoldKalmanResult": "vkf",
    "amplitude_spectrum": "spectrum",
    "averaged_spectrum": "spectrum",
    "correction_factors": "spectrum",
    "window_array": "spectrum",
    "speed_trend": "fluctuation",
    "speed_fluctuation": "fluctuation",
    "clutch_relative_speed": "fluctuation",
    "reference_angle_rev": "fluctuation",
    "read_speed_csv": "io",
    "load_run": "io",
    "track_folder": "batch",
    "TrackingError": "errors",
    "SpeedFileError": "errors",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{module}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
