"""Reading the runs ``torsion track`` works on: speed CSVs, MCAP test logs, ingested runs.

Speed CSV (what ``torsion ingest --out DIR`` writes as ``DIR/runs/<name>.csv``, and what a user
exports from a test system): a header row ``time [s]`` followed by ``name [rpm]`` columns, then
one row of numbers per sample, uniformly sampled. Lines starting with ``#`` before the header
are comments. Reading is strict: a missing unit, a non-numeric or non-finite value, a short row,
time that does not increase or is not uniformly sampled each stop reading with the file, line
and column in the message. ``rad/s`` columns are converted to rpm.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
from torsion.ingest.types import Run

from .errors import SpeedFileError

_HEADER = re.compile(r"^\s*(?P<name>[^\[\]]*?)\s*\[\s*(?P<unit>[^\[\]]+?)\s*\]\s*$")
_TO_RPM = {"rpm": 1.0, "1/min": 1.0, "min^-1": 1.0, "rad/s": 60.0 / (2.0 * math.pi)}
_TIME_NAMES = ("time", "t")


def _split(line: str, delimiter: str) -> list[str]:
    return [cell.strip() for cell in line.rstrip("\r\n").split(delimiter)]


def read_speed_csv(path: str | Path, reference: str | None = None) -> Run:
    """Read a speed CSV (``time [s]``, then ``name [rpm]`` columns) into a :class:`Run`.

    The run's reference is ``reference``, else ``flywheel`` when present, else the first speed
    column. Raises :class:`SpeedFileError` naming the file, line and column of any problem.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise SpeedFileError(f"{path}: not a text CSV file ({exc.reason})") from None
    lines = text.splitlines()
    header_index = 0
    comments: list[str] = []
    while header_index < len(lines) and (
        lines[header_index].lstrip().startswith("#") or not lines[header_index].strip()
    ):
        comments.append(lines[header_index].lstrip("# ").rstrip())
        header_index += 1
    if header_index >= len(lines):
        raise SpeedFileError(f"{path}: empty file; expected a header 'time [s],name [rpm],…'")
    header_line = lines[header_index]
    delimiter = next((d for d in (",", ";", "\t") if d in header_line), ",")
    cells = _split(header_line, delimiter)
    line_no = header_index + 1
    names: list[str] = []
    units: list[str] = []
    for col, cell in enumerate(cells, start=1):
        m = _HEADER.match(cell)
        if not m or not m.group("name"):
            raise SpeedFileError(
                f"{path}, line {line_no}, column {col}: header {cell!r} has no unit; "
                f"expected 'name [unit]' such as 'time [s]' or 'gearbox_input [rpm]'"
            )
        names.append(m.group("name"))
        units.append(m.group("unit"))
    if names[0].lower() not in _TIME_NAMES or units[0] != "s":
        raise SpeedFileError(
            f"{path}, line {line_no}, column 1: expected 'time [s]' as the first column, "
            f"found {cells[0]!r}"
        )
    if len(names) < 2:
        raise SpeedFileError(f"{path}, line {line_no}: no speed columns after 'time [s]'")
    factors = []
    for col, (name, unit) in enumerate(zip(names[1:], units[1:], strict=True), start=2):
        factor = _TO_RPM.get(unit)
        if factor is None:
            raise SpeedFileError(
                f"{path}, line {line_no}, column {col}: speed {name!r} is in {unit!r}; "
                f"expected rpm (or rad/s)"
            )
        factors.append(factor)
    seen: set[str] = set()
    for col, name in enumerate(names, start=1):
        if name in seen:
            raise SpeedFileError(f"{path}, line {line_no}, column {col}: duplicate column {name!r}")
        seen.add(name)

    body = lines[header_index + 1 :]
    first_data_line = header_index + 2
    data = _parse_body(path, body, delimiter, len(names), first_data_line)
    if len(data) < 16:
        raise SpeedFileError(f"{path}: {len(data)} data rows; a run needs at least 16 samples")
    time_s = data[:, 0]
    steps = np.diff(time_s)
    bad = np.flatnonzero(steps <= 0)
    if len(bad):
        i = int(bad[0]) + 1
        raise SpeedFileError(
            f"{path}, line {_line_of(body, i, first_data_line)}, column 1: time must increase; "
            f"found {time_s[i]!r} s after {time_s[i - 1]!r} s"
        )
    from torsion.ingest.sampled import printed_resolution, uniform_rate

    rows = [line for line in body[:1000] if line.strip()]
    resolution = printed_resolution(_split(line, delimiter)[0] for line in rows)
    rate_hz, tolerance = uniform_rate(time_s, resolution)
    ideal = time_s[0] + np.arange(len(time_s)) / rate_hz
    deviation = np.abs(time_s - ideal)
    worst = int(np.argmax(deviation))
    if deviation[worst] > max(0.25 / rate_hz, tolerance):
        raise SpeedFileError(
            f"{path}, line {_line_of(body, worst, first_data_line)}, column 1: time is not "
            f"uniformly sampled (expected {ideal[worst]:.6f} s at {rate_hz:g} Hz, found "
            f"{time_s[worst]:.6f} s); resample the speeds to a uniform rate first"
        )
    speeds = {
        name: data[:, col] * factor
        for col, (name, factor) in enumerate(zip(names[1:], factors, strict=True), start=1)
    }
    if reference is None:
        reference = "flywheel" if "flywheel" in speeds else names[1]
    metadata: dict = {"comments": comments} if comments else {}
    sidecar = path.with_name(f"{path.stem}.sensors.json")
    if sidecar.is_file():  # written by `torsion ingest`: teeth of the pulse sensors
        import json

        try:
            metadata["teeth"] = {
                str(k): int(v)
                for k, v in json.loads(sidecar.read_text(encoding="utf-8"))["teeth"].items()
            }
        except (ValueError, KeyError, TypeError) as exc:
            raise SpeedFileError(f"{sidecar}: not a sensors file ({exc})") from None
    return Run(
        name=path.stem,
        start_s=float(time_s[0]),
        rate_hz=float(rate_hz),
        speeds_rpm=speeds,
        reference=reference,
        source=str(path),
        metadata=metadata,
    )


def _line_of(body: list[str], row: int, first_data_line: int) -> int:
    """File line number of data row ``row`` (blank lines are skipped when parsing)."""
    count = -1
    for k, line in enumerate(body):
        if line.strip():
            count += 1
            if count == row:
                return first_data_line + k
    return first_data_line + row


def _parse_body(
    path: Path, body: list[str], delimiter: str, ncols: int, first_line: int
) -> np.ndarray:
    rows = [line for line in body if line.strip()]
    if not rows:
        raise SpeedFileError(f"{path}: no data rows after the header")
    try:
        data = np.loadtxt(rows, delimiter=delimiter, dtype=float, ndmin=2)
        if data.shape[1] == ncols and np.all(np.isfinite(data)):
            return data
    except ValueError:
        pass
    # Slow path: find the first offending cell and say where it is.
    for k, line in enumerate(body):
        if not line.strip():
            continue
        cells = _split(line, delimiter)
        if len(cells) != ncols:
            raise SpeedFileError(
                f"{path}, line {first_line + k}: expected {ncols} values, found {len(cells)}"
            )
        for col, cell in enumerate(cells, start=1):
            try:
                value = float(cell)
            except ValueError:
                raise SpeedFileError(
                    f"{path}, line {first_line + k}, column {col}: expected a number, "
                    f"found {cell!r}"
                ) from None
            if not math.isfinite(value):
                raise SpeedFileError(
                    f"{path}, line {first_line + k}, column {col}: expected a finite number, "
                    f"found {cell!r}"
                )
    raise SpeedFileError(f"{path}: could not read the data rows as numbers")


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
