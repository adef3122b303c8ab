"""Track every run of an ingest folder (``runs.csv`` + ``runs/*.csv``) with one settings object.

:func:`track_folder` is what ``torsion track INGEST_DIR --out DIR`` does: each run is read,
tracked with the same :class:`~.settings.TrackingSettings` and saved as ``DIR/<run>.json`` +
``DIR/<run>.npz`` (:meth:`~.result.TrackingResult.save`). A run that cannot be tracked is named
with the reason, and the others go on.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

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
    path = Path(path)
    return path.is_dir() and (path / "runs.csv").is_file() and (path / "runs").is_dir()


def folder_runs(folder: str | Path) -> list[Path]:
    """The run CSVs of an ingest folder, in ``runs.csv`` order (then any others by name)."""
    import csv

    folder = Path(folder)
    if not is_ingest_folder(folder):
        raise SpeedFileError(
            f"{folder}: not an ingest folder; expected runs.csv and runs/<name>.csv as written "
            f"by 'torsion ingest --out DIR'"
        )
    present = {p.stem: p for p in sorted((folder / "runs").glob("*.csv"))}
    ordered: list[Path] = []
    with (folder / "runs.csv").open(encoding="utf-8-sig", newline="") as handle:
        for row in csv.DictReader(handle):
            name = (row.get("run") or row.get("name") or "").strip()
            if name in present and present[name] not in ordered:
                ordered.append(present[name])
    ordered += [p for p in present.values() if p not in ordered]
    if not ordered:
        raise SpeedFileError(f"{folder}: runs.csv lists no run with a CSV in {folder / 'runs'}")
    return ordered


def track_one(csv_path: str | Path, out: str | Path, settings: TrackingSettings) -> FolderRun:
    """Track one run CSV with ``settings`` and save the result as ``out`` (a ``.json`` path);
    a run that cannot be tracked gives ``error`` instead (a batch goes on)."""
    from .io import read_speed_csv
    from .track import track_run

    csv_path = Path(csv_path)
    entry = FolderRun(csv_path.stem, csv_path)
    try:
        run = read_speed_csv(csv_path, settings.reference)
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
