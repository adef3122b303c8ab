"""Track once, load after: a run's saved tracking reused where it is needed again.

:func:`load_or_track` is the one way a later stage (a report, a recording, calibration targets)
gets a run's :class:`~.result.TrackingResult`: the result saved at ``saved`` when it was made
with the settings asked for (and, when colormaps are wanted, holds them), else the run's speed
CSV tracked with those settings. :func:`saved_settings` recovers the settings a saved result's
JSON was made with (older files without them: their recorded options over the defaults).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

from .settings import TrackingSettings

# The options a tracking JSON recorded before it carried its TrackingSettings (settings.tracking)
LEGACY_OPTIONS = (
    "rpm_step",
    "amplitude",
    "window",
    "correction",
    "db",
    "frame_s",
    "frame_revolutions",
    "cut_from",
    "trend_cutoff_hz",
    "direction",
)


def saved_settings(tracking: dict[str, Any] | None) -> TrackingSettings:
    """The :class:`TrackingSettings` a tracking JSON (``TrackingResult.to_json_dict()``) was
    made with: its ``settings.tracking``; for a file without them, the options it recorded over
    the map method's defaults; the defaults without a JSON."""
    settings = (tracking or {}).get("settings") or {}
    if settings.get("tracking"):
        return TrackingSettings.from_dict(settings["tracking"])
    options = {k: settings[k] for k in LEGACY_OPTIONS if settings.get(k) is not None}
    orders = tuple(settings.get("orders") or (3.0,))
    reference = (tracking or {}).get("reference") or settings.get("reference")
    return TrackingSettings(orders=orders, method="map", reference=reference, **options)


def _with_maps(result, channels: Sequence[str] | None) -> bool:
    wanted = [c for c in (channels or result.channels) if c in result.channels]
    return all(result.channels[c].frequency_map is not None for c in wanted)


def load_or_track(
    csv_path: str | Path,
    settings: TrackingSettings,
    saved: str | Path | None = None,
    *,
    maps_for: Sequence[str] | None = None,
    same_settings: bool = True,
    reference: str | None = None,
):
    """The tracking of the run in ``csv_path`` with ``settings``: the result saved at ``saved``
    when it was made with them (``same_settings=False``: whatever settings made it) and, with
    ``maps_for`` (channel names; ``()`` for all), holds those channels' colormaps; else the run
    tracked now (only the ``maps_for`` channels present in the run, when given). Raises
    :class:`~.errors.SpeedFileError` / :class:`~.errors.TrackingError` for a run that cannot be
    read or tracked. ``reference``: the run's reference channel when ``settings`` name none."""
    from .io import read_speed_csv
    from .result import TrackingResult
    from .track import track_run

    if saved is not None and Path(saved).is_file():
        try:
            result = TrackingResult.load(saved)
        except (OSError, ValueError, KeyError, TypeError):
            result = None
        if (
            result is not None
            and (not same_settings or result.tracking == settings)
            and (maps_for is None or _with_maps(result, maps_for or None))
        ):
            return result
    run = read_speed_csv(csv_path, reference=reference or settings.reference)
    if maps_for is not None:
        channels = [c for c in maps_for if c in run.speeds_rpm] if maps_for else None
        settings = settings.with_(maps=True, channels=channels)
    return track_run(run, settings)
