"""Track every run of an ingest folder (``runs.csv`` + ``runs/*.csv``) with one settings object.

:func:`track_folder` is what ``torsion track INGEST_DIR --out DIR`` does: each run is read,
tracked with the same :class:`~.settings.TrackingSettings` and saved as ``DIR/<run>.json`` +
``DIR/<run>.npz`` (:meth:`~.result.TrackingResult.save`). A run that cannot be tracked is named
with the reason, and the others go on.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from torsion.ingest.folder import IngestFolder

from .errors import SpeedFileError, TrackingError
from .settings import TrackingSettings


@dataclass
class FolderRun:
    """One run of a folder: where its saved result went, or why it was not tracked."""

    name: str
    csv: Path
    saved: Path | None = None
    error: str | None = None
    warnings: tuple[str, ...] = ()


def is_ingest_folder(path: str | Path) -> bool:
    """A folder written by ``torsion ingest --out DIR``: ``runs.csv`` and ``runs/*.csv``."""
    return IngestFolder.is_one(path)


def folder_runs(folder: str | Path) -> list[Path]:
    """The run CSVs of an ingest folder, in ``runs.csv`` order (then any others by name)."""
    return IngestFolder.open(folder).speed_files()


def track_one(csv_path: str | Path, out: str | Path, settings: TrackingSettings) -> FolderRun:
    """Track one run CSV with ``settings`` and save the result as ``out`` (a ``.json`` path);
    a run that cannot be tracked gives ``error`` instead (a batch goes on). The channels the
    settings track (and their reference) must hold no gap (NaN)."""
    from torsion.ingest.folder import read_speed_table

    from .track import track_run

    csv_path = Path(csv_path)
    entry = FolderRun(csv_path.stem, csv_path)
    try:
        run = read_speed_table(csv_path, settings.reference)
        needed = None if settings.channels is None else {*settings.channels, run.reference}
        run.require_finite(needed)
        result = track_run(run, settings)
        entry.saved = result.save(out)
        entry.warnings = tuple(result.warnings)
    except (TrackingError, SpeedFileError) as exc:
        entry.error = str(exc)
    return entry


def track_folder(
    folder: str | Path, out: str | Path, settings: TrackingSettings | None = None
) -> list[FolderRun]:
    """Track every run of ``folder`` with ``settings`` and save each result into ``out``."""
    from .track import resolve_settings

    settings = resolve_settings(settings)
    out = Path(out)
    return [
        track_one(csv_path, out / f"{csv_path.stem}.json", settings)
        for csv_path in folder_runs(folder)
    ]
