"""Reading the runs ``torsion track`` works on: speed CSVs, MCAP test logs, ingested runs.

Speed CSVs (what ``torsion ingest --out DIR`` writes as ``DIR/runs/<name>.csv``, and what a user
exports from a test system) are read by the one reader of :mod:`torsion.ingest.folder` (format
and strictness there); :func:`read_speed_csv` refuses a gap (NaN) in any channel.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from torsion.ingest.folder import read_speed_csv, read_speed_table
from torsion.ingest.types import Run

from .errors import SpeedFileError

__all__ = ["load_run", "read_speed_csv", "read_speed_table", "run_from_testlog"]


def run_from_testlog(path: str | Path, reference: str | None = None) -> Run:
    """The speed channels (unit rpm) of a workbench MCAP test log as a :class:`Run`.

    Channels on different time bases are interpolated onto the fastest one over the span they
    share (a warning is carried). Needs :mod:`ingest.testlog`.
    """
    path = Path(path)
    try:
        from torsion.ingest.testlog import read_testlog  # heavy (mcap): imported only when needed
    except ModuleNotFoundError as exc:
        raise SpeedFileError(
            f"{path}: reading MCAP test logs needs the module ingest.testlog, which is not "
            f"available ({exc}); export the speeds as CSV ('time [s]', 'name [rpm]' columns)"
        ) from None
    log = read_testlog(path)
    speeds = {
        name: ch
        for name, ch in log.channels.items()
        if str(getattr(ch, "unit", "")).strip().lower() in ("rpm", "1/min")
    }
    if not speeds:
        found = ", ".join(f"{n} [{c.unit}]" for n, c in log.channels.items()) or "none"
        raise SpeedFileError(
            f"{path}: no speed channels in rpm (channels found: {found}); compute the speeds "
            f"with 'torsion ingest' and track the run it writes"
        )
    from torsion.ingest.places import place_of

    # each place once, by its place name (a simulated log's `flywheel_speed` is the flywheel)
    by_place = {place_of(n, getattr(c, "meta", {}) or {}): c for n, c in speeds.items()}
    if len(by_place) == len(speeds):
        speeds = by_place
    warnings = list(log.warnings)
    rates = {round(float(c.rate_hz), 9) for c in speeds.values()}
    starts = {round(float(c.start_s), 9) for c in speeds.values()}
    lengths = {len(c.data) for c in speeds.values()}
    if len(rates) == 1 and len(starts) == 1 and len(lengths) == 1:
        first = next(iter(speeds.values()))
        start_s, rate_hz = float(first.start_s), float(first.rate_hz)
        data = {n: np.asarray(c.data, dtype=float) for n, c in speeds.items()}
    else:
        fastest = max(speeds.values(), key=lambda c: c.rate_hz)
        rate_hz = float(fastest.rate_hz)
        start_s = max(float(c.start_s) for c in speeds.values())
        end_s = min(float(c.start_s) + len(c.data) / float(c.rate_hz) for c in speeds.values())
        n = int(np.floor((end_s - start_s) * rate_hz))
        if n < 16:
            raise SpeedFileError(f"{path}: the speed channels share less than 16 samples")
        t = start_s + np.arange(n) / rate_hz
        data = {
            name: np.interp(t, c.time_s, np.asarray(c.data, dtype=float))
            for name, c in speeds.items()
        }
        warnings.append(
            f"{path}: speed channels on different time bases were interpolated onto "
            f"{rate_hz:g} Hz from {start_s:.3f} s to {end_s:.3f} s"
        )
    if reference is None:
        reference = "flywheel" if "flywheel" in data else next(iter(data))
    meta = dict(log.metadata)
    slower = {n: float(c.rate_hz) for n, c in speeds.items() if float(c.rate_hz) < rate_hz}
    if slower:  # interpolated, they still carry only their own rate (tracking checks it)
        meta["source_rate_hz"] = slower
    return Run(
        name=path.stem,
        start_s=start_s,
        rate_hz=rate_hz,
        speeds_rpm=data,
        reference=reference,
        gear=meta.get("gear"),
        load=meta.get("load"),
        throttle=meta.get("throttle"),
        source=str(path),
        metadata=meta,
        warnings=warnings,
    )


def load_run(path: str | Path, reference: str | None = None) -> Run:
    """A run from a speed CSV, an MCAP test log, or an ingested run (CSV or directory).

    A directory is searched for ``runs/*.csv`` (the layout of ``torsion ingest --out DIR``) or
    ``*.csv``; it must hold exactly one run, else name the CSV of the run to track.
    """
    path = Path(path)
    if not path.exists():
        raise SpeedFileError(f"{path}: no such file or directory")
    if path.is_dir():
        candidates = sorted((path / "runs").glob("*.csv")) or sorted(path.glob("*.csv"))
        if not candidates:
            raise SpeedFileError(
                f"{path}: a directory without runs; expected runs/<name>.csv as written by "
                f"'torsion ingest --out DIR', or give a CSV or MCAP file"
            )
        if len(candidates) > 1:
            listed = ", ".join(str(c) for c in candidates[:10])
            more = f" and {len(candidates) - 10} more" if len(candidates) > 10 else ""
            raise SpeedFileError(
                f"{path}: holds {len(candidates)} runs ({listed}{more}); give the CSV of the "
                f"run to track"
            )
        return read_speed_csv(candidates[0], reference)
    suffix = path.suffix.lower()
    if suffix in (".csv", ".txt"):
        return read_speed_csv(path, reference)
    if suffix == ".mcap":
        return run_from_testlog(path, reference)
    raise SpeedFileError(
        f"{path}: unknown kind of file {suffix!r}; expected a speed CSV (.csv), a test-log "
        f"MCAP (.mcap) or an ingested run directory"
    )
