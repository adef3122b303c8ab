"""The ingest folder as a type: what ``torsion ingest --out DIR`` writes, read in one place.

Layout of an ingest folder (``docs/formats.md``):

- ``runs.csv``: one row per run, columns :data:`RUNS_COLUMNS` (older folders may lack the later
  ones: ``kind``, ``ramp_s``, ``onset_s``, ``onset_rpm``, ``pedal_held_pct``); read as
  :class:`RunRow` records, typed, each knowing its line;
- ``runs/<run>.csv``: the run's speeds, a speed CSV (below), read by :meth:`IngestFolder.run`;
- ``runs/<run>.sensors.json``: ``{"teeth": {"<place>": N}}``, the pulse sensors' teeth, when
  the run's speeds came from pulses (tracking refuses orders above teeth/2 of a shaft), and
  ``"source_rate_hz": {"<channel>": Hz}``: a CAN engine speed's message rate, a sampled rpm
  channel's logger rate when below the run's grid (tracking refuses orders above 45 % of it);
- ``signals.parquet`` and ``summary.json``: the decoded CAN signals and what ingest did.

A campaign keeps the saved tracking of each run beside the ingest folder, in
``tracking/<run>.json`` (+ ``.npz``); :meth:`IngestFolder.tracking` returns it only when it was
made with the very settings asked for (a run is tracked once, then loaded).

Speed CSV (also what a user exports from a test system): a header row ``time [s]`` followed by
``name [rpm]`` columns (``rad/s`` is converted to rpm), then one row of numbers per sample,
uniformly sampled; lines starting with ``#`` before the header are comments.
:func:`read_speed_table` reads a NaN cell as NaN (a gap in that channel: a pulse sensor that
lost its signal) and records where the first one of each channel is; a caller needing some
channels whole asks :meth:`~torsion.ingest.types.Run.require_finite`. Everything else is strict:
a missing unit, a cell that is not a number, an infinite value, a short row, time that is not a
finite number, does not increase, or is not uniformly sampled each stop reading with the file,
line and column in the message. :func:`read_speed_csv` is the same reader refusing any gap.
:func:`write_speed_csv` and :func:`open_speed_csv` are the one writer (by default every float64
exactly, as its shortest round-trip text; a simulation writes ``digits=9``, ``%.9g``).
"""

from __future__ import annotations

import contextlib
import json
import math
import re
from collections.abc import Callable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np

from .errors import IngestFolderError, SpeedFileError
from .types import Run

RUNS_COLUMNS = (
    "run",
    "file",
    "start_s",
    "end_s",
    "gear",
    "load",
    "throttle",
    "start_rpm",
    "end_rpm",
    "pedal_mean_pct",
    "kind",
    "ramp_s",
    "onset_s",
    "onset_rpm",
    "pedal_held_pct",
)
RUN_KINDS = ("run_up", "tip_in")
_FLOAT_COLUMNS = (
    "start_s",
    "end_s",
    "start_rpm",
    "end_rpm",
    "pedal_mean_pct",
    "ramp_s",
    "onset_s",
    "onset_rpm",
    "pedal_held_pct",
)
CONDITIONS = ("gear", "load", "throttle")  # what a run needs to be simulated and calibrated


@dataclass(frozen=True)
class PedalOnset:
    """The driver's pedal rise into a run (``ingest.runs``): the speed before it [rpm], its ramp
    [s], and the lead from its onset to the run's start [s]."""

    onset_rpm: float
    ramp_s: float
    lead_s: float


@dataclass(frozen=True)
class RunRow:
    """One row of ``runs.csv``, typed: numbers are floats (NaN when the cell is empty), ``gear``
    an int or None, ``load`` and ``throttle`` the words as written (None when empty), ``kind``
    ``run_up`` or ``tip_in``. ``line`` is the row's line in the file; ``text`` the row as written
    (column → stripped text), for the columns this record does not type."""

    run: str
    file: str = ""
    start_s: float = math.nan
    end_s: float = math.nan
    gear: int | None = None
    load: str | None = None
    throttle: str | None = None
    start_rpm: float = math.nan
    end_rpm: float = math.nan
    pedal_mean_pct: float = math.nan
    kind: str = "run_up"
    ramp_s: float = math.nan
    onset_s: float = math.nan
    onset_rpm: float = math.nan
    pedal_held_pct: float = math.nan
    line: int = 0
    text: Mapping[str, str] = field(default_factory=dict, compare=False, repr=False)

    @property
    def duration_s(self) -> float:
        return self.end_s - self.start_s

    @property
    def is_tip_in(self) -> bool:
        return self.kind == "tip_in"

    def missing_conditions(self) -> list[str]:
        """Which of gear, load and throttle the row lacks (a run needs all three to be
        simulated and calibrated)."""
        return [k for k in CONDITIONS if getattr(self, k) in (None, "")]

    def onset(self) -> PedalOnset | None:
        """The pedal rise that led into the run, or None when ingest recorded none."""
        values = (self.onset_rpm, self.ramp_s, self.onset_s, self.start_s)
        if not all(math.isfinite(v) for v in values) or self.ramp_s <= 0 or self.onset_rpm <= 0:
            return None
        return PedalOnset(self.onset_rpm, self.ramp_s, max(self.start_s - self.onset_s, 0.0))


def _cell_error(path, line: int, column: int, name: str, expected: str, cell: str) -> str:
    return f"{path}, line {line}, column {column} ({name}): expected {expected}, found {cell!r}"


def _run_row(path: Path, line: int, cells: dict[str, str], columns: list[str], problems) -> RunRow:
    """One typed row; a cell that is not what its column holds is reported to ``problems``
    (with file, line and column) and left empty."""
    values: dict[str, Any] = {}

    def bad(name: str, expected: str) -> None:
        problems(_cell_error(path, line, columns.index(name) + 1, name, expected, cells[name]))

    for name in _FLOAT_COLUMNS:
        text = cells.get(name, "")
        if not text:
            continue
        try:
            values[name] = float(text)
        except ValueError:
            bad(name, "a number")
    gear = cells.get("gear", "")
    if gear:
        try:
            number = float(gear)
            if not number.is_integer():
                raise ValueError(gear)
            values["gear"] = int(number)
        except ValueError:
            bad("gear", "a whole gear number")
    kind = cells.get("kind", "")
    if kind and kind not in RUN_KINDS:
        bad("kind", " or ".join(RUN_KINDS))
    elif kind:
        values["kind"] = kind
    return RunRow(
        run=cells.get("run") or cells.get("name") or "",
        file=cells.get("file", ""),
        load=cells.get("load") or None,
        throttle=cells.get("throttle") or None,
        line=line,
        text=dict(cells),
        **values,
    )


def read_runs_csv(path: str | Path, warnings: list[str] | None = None) -> list[RunRow]:
    """The rows of a ``runs.csv``, typed (:class:`RunRow`).

    Strict without ``warnings``: a missing ``run`` column, or a cell that is not what its column
    holds, raises :class:`IngestFolderError` naming the file, line and column. With a
    ``warnings`` list (a report, which shows what it can), such a cell is left empty with a
    warning instead, and an unreadable file gives a warning and no rows.
    """
    import csv

    path = Path(path)

    def fail(message: str) -> None:
        if warnings is None:
            raise IngestFolderError(message)
        warnings.append(message)

    try:
        with open(path, encoding="utf-8-sig", newline="") as handle:
            reader = csv.reader(handle)
            header = [cell.strip() for cell in next(reader, [])]
            if "run" not in header and "name" not in header:
                fail(f"{path}, line 1: no 'run' column (columns: {', '.join(header) or 'none'})")
                return []
            rows = []
            for cells in reader:
                if not any(c.strip() for c in cells):
                    continue
                line = reader.line_num
                text = {n: (c or "").strip() for n, c in zip(header, cells, strict=False) if n}
                rows.append(_run_row(path, line, text, header, fail))
            return rows
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        if warnings is None:
            raise IngestFolderError(f"{path}: not readable as runs.csv ({exc})") from None
        warnings.append(f"{path}: not read ({exc})")
        return []


def read_sensors(path: str | Path) -> dict[str, int]:
    """The teeth per place of a run's sensors sidecar (``runs/<run>.sensors.json``); ``{}``
    when there is none. A sidecar that is not one raises :class:`SpeedFileError`."""
    path = Path(path)
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        return {str(k): int(v) for k, v in data["teeth"].items()}
    except (ValueError, KeyError, TypeError, AttributeError) as exc:
        raise SpeedFileError(f"{path}: not a sensors file ({exc})") from None


def read_source_rates(path: str | Path) -> dict[str, float]:
    """Each channel's source rate [Hz] from a run's sensors sidecar (``source_rate_hz``: the
    CAN signal's message rate; a sampled channel's logger rate, when below the run's grid);
    ``{}`` without a sidecar or that entry. A sidecar that is not one raises
    :class:`SpeedFileError`."""
    path = Path(path)
    if not path.is_file():
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        rates = {str(k): float(v) for k, v in (data.get("source_rate_hz") or {}).items()}
    except (ValueError, TypeError, AttributeError) as exc:
        raise SpeedFileError(f"{path}: not a sensors file ({exc})") from None
    bad = [k for k, v in rates.items() if not (np.isfinite(v) and v > 0)]
    if bad:
        raise SpeedFileError(
            f"{path}: source_rate_hz of {bad[0]!r} is {rates[bad[0]]!r}, expected a positive rate"
        )
    return rates


def write_sensors(
    path: str | Path, teeth: Mapping[str, int], content: Mapping | None = None
) -> Path:
    """Write a run's sensors sidecar (atomic): ``content`` (the channels' diagnostics,
    :func:`ingest.diagnostics.run_sensors`, which holds the teeth too) or the teeth alone."""
    from torsion.fileio import atomic_path

    path = Path(path)
    data = dict(content) if content is not None else {"teeth": dict(teeth)}
    # written as the run CSVs are (atomic, the journal's one fsync per file; issue 29)
    with atomic_path(path) as tmp:
        tmp.write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
    return path


def saved_tracking(saved: str | Path | None, settings):
    """The :class:`~torsion.ingest.tracking.result.TrackingResult` saved at ``saved`` if it was
    tracked with ``settings`` (track once: a result is reused only for the very settings it was
    made with), else None (also for a missing or unreadable file)."""
    if saved is None or not Path(saved).is_file():
        return None
    from .tracking.result import TrackingResult

    try:
        result = TrackingResult.load(saved)
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return result if result.tracking == settings else None


class IngestFolder:
    """A folder written by ``torsion ingest --out DIR``.

    ``IngestFolder(path).runs`` is the typed ``runs.csv`` (strict: a bad cell names its file,
    line and column), ``.run(name)`` a run's speeds as a :class:`~torsion.ingest.types.Run`
    (NaN gaps kept; :meth:`~torsion.ingest.types.Run.require_finite` for the channels a caller
    needs), ``.sensors(name)`` its pulse sensors' teeth, ``.tracking(name, settings)`` its
    saved tracking when made with ``settings``.
    """

    def __init__(self, path: str | Path) -> None:
        self.path = Path(path)

    def __repr__(self) -> str:
        return f"IngestFolder({str(self.path)!r})"

    @staticmethod
    def is_one(path: str | Path) -> bool:
        """A folder with ``runs.csv`` and ``runs/``."""
        path = Path(path)
        return path.is_dir() and (path / "runs.csv").is_file() and (path / "runs").is_dir()

    @classmethod
    def open(cls, path: str | Path) -> IngestFolder:
        """The folder at ``path``, checked: :class:`IngestFolderError` when it is not one."""
        if not cls.is_one(path):
            raise IngestFolderError(
                f"{path}: not an ingest folder; expected runs.csv and runs/<name>.csv as written "
                f"by 'torsion ingest --out DIR'"
            )
        return cls(path)

    @property
    def runs_csv(self) -> Path:
        return self.path / "runs.csv"

    @property
    def runs_dir(self) -> Path:
        return self.path / "runs"

    @property
    def summary_json(self) -> Path:
        return self.path / "summary.json"

    @property
    def signals_parquet(self) -> Path:
        return self.path / "signals.parquet"

    @cached_property
    def runs(self) -> list[RunRow]:
        """Every row of ``runs.csv`` (strict, see :func:`read_runs_csv`)."""
        return read_runs_csv(self.runs_csv)

    def read_runs(self, warnings: list[str] | None = None) -> list[RunRow]:
        """The rows of ``runs.csv``, lenient with a ``warnings`` list (:func:`read_runs_csv`)."""
        return read_runs_csv(self.runs_csv, warnings)

    def row(self, name: str) -> RunRow | None:
        """The ``runs.csv`` row of run ``name``, or None."""
        return next((r for r in self.runs if r.run == name), None)

    def run_csv(self, name: str) -> Path:
        return self.runs_dir / f"{name}.csv"

    def sensors_json(self, name: str) -> Path:
        return self.runs_dir / f"{name}.sensors.json"

    def run(self, name: str, reference: str | None = None) -> Run:
        """Run ``name``'s speeds (``runs/<name>.csv``), gaps as NaN (:func:`read_speed_table`)."""
        return read_speed_table(self.run_csv(name), reference)

    def sensors(self, name: str) -> dict[str, int]:
        """Teeth per place of run ``name``'s pulse sensors (``{}`` without a sidecar)."""
        return read_sensors(self.sensors_json(name))

    def speed_files(self) -> list[Path]:
        """The run CSVs, in ``runs.csv`` order, then any others by name; an error naming the
        folder when there is none."""
        present = {p.stem: p for p in sorted(self.runs_dir.glob("*.csv"))}
        ordered: list[Path] = []
        for row in read_runs_csv(self.runs_csv, []):  # the order only: lenient
            if row.run in present and present[row.run] not in ordered:
                ordered.append(present[row.run])
        ordered += [p for p in present.values() if p not in ordered]
        if not ordered:
            raise IngestFolderError(
                f"{self.path}: runs.csv lists no run with a CSV in {self.runs_dir}"
            )
        return ordered

    def tracking_dir(self) -> Path:
        """Where a campaign saves the runs' tracking: ``tracking/`` beside this folder."""
        return self.path.parent / "tracking"

    def tracking(self, name: str, settings, folder: str | Path | None = None):
        """Run ``name``'s saved tracking (``<folder>/<name>.json``, ``folder`` by default
        :meth:`tracking_dir`) when it was made with ``settings``, else None."""
        folder = Path(folder) if folder is not None else self.tracking_dir()
        return saved_tracking(folder / f"{name}.json", settings)


# -- speed CSVs ---------------------------------------------------------------------------------

_HEADER = re.compile(r"^\s*(?P<name>[^\[\]]*?)\s*\[\s*(?P<unit>[^\[\]]+?)\s*\]\s*$")
_TIME_NAMES = ("time", "t")


def _to_rpm(unit: str) -> float | None:
    from torsion.vocabulary import RPM_PER_RAD_S

    return {"rpm": 1.0, "1/min": 1.0, "min^-1": 1.0, "rad/s": RPM_PER_RAD_S}.get(unit)


def _split(line: str, delimiter: str) -> list[str]:
    return [cell.strip() for cell in line.rstrip("\r\n").split(delimiter)]


@dataclass
class _Header:
    names: list[str]
    factors: list[float]
    delimiter: str
    line: int  # the header's line number (1-based)
    comments: list[str]


def _read_header(path: Path, lines: list[str]) -> _Header:
    index = 0
    comments: list[str] = []
    while index < len(lines) and (
        lines[index].lstrip().startswith("#") or not lines[index].strip()
    ):
        comments.append(lines[index].lstrip("# ").rstrip())
        index += 1
    if index >= len(lines):
        raise SpeedFileError(f"{path}: empty file; expected a header 'time [s],name [rpm],…'")
    header_line = lines[index]
    delimiter = next((d for d in (",", ";", "\t") if d in header_line), ",")
    cells = _split(header_line, delimiter)
    line_no = index + 1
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
        factor = _to_rpm(unit)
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
    return _Header(names, factors, delimiter, line_no, comments)


def _data_lines(body: list[str], first_data_line: int) -> np.ndarray:
    """File line number of each data row (blank lines are skipped when parsing)."""
    return np.array([first_data_line + k for k, line in enumerate(body) if line.strip()])


def _parse_body(path: Path, body: list[str], delimiter: str, ncols: int, first_line: int):
    rows = [line for line in body if line.strip()]
    if not rows:
        raise SpeedFileError(f"{path}: no data rows after the header")
    try:
        data = np.loadtxt(rows, delimiter=delimiter, dtype=float, ndmin=2)
        if data.shape[1] == ncols and not np.isinf(data).any():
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
            if math.isinf(value):
                raise SpeedFileError(
                    f"{path}, line {first_line + k}, column {col}: expected a finite number "
                    f"(or nan for a gap), found {cell!r}"
                )
    raise SpeedFileError(f"{path}: could not read the data rows as numbers")


def _check_time(path: Path, time_s: np.ndarray, lines: np.ndarray, body, header: _Header):
    """The sample rate of a time column that is finite, increasing and uniform, else an error
    naming the line."""
    bad = np.flatnonzero(~np.isfinite(time_s))
    if len(bad):
        raise SpeedFileError(
            f"{path}, line {lines[bad[0]]}, column 1: expected a finite number, found "
            f"{time_s[bad[0]]!r}"
        )
    steps = np.diff(time_s)
    bad = np.flatnonzero(steps <= 0)
    if len(bad):
        i = int(bad[0]) + 1
        raise SpeedFileError(
            f"{path}, line {lines[i]}, column 1: time must increase; "
            f"found {time_s[i]!r} s after {time_s[i - 1]!r} s"
        )
    from .sampled import printed_resolution, uniform_rate

    rows = [line for line in body[:1000] if line.strip()]
    resolution = printed_resolution(_split(line, header.delimiter)[0] for line in rows)
    rate_hz, tolerance = uniform_rate(time_s, resolution)
    ideal = time_s[0] + np.arange(len(time_s)) / rate_hz
    deviation = np.abs(time_s - ideal)
    worst = int(np.argmax(deviation))
    if deviation[worst] > max(0.25 / rate_hz, tolerance):
        raise SpeedFileError(
            f"{path}, line {lines[worst]}, column 1: time is not "
            f"uniformly sampled (expected {ideal[worst]:.6f} s at {rate_hz:g} Hz, found "
            f"{time_s[worst]:.6f} s); resample the speeds to a uniform rate first"
        )
    return rate_hz


def read_speed_table(path: str | Path, reference: str | None = None) -> Run:
    """Read a speed CSV (``time [s]``, then ``name [rpm]`` columns) into a :class:`Run`, NaN
    cells kept as NaN (gaps).

    The run's reference is ``reference``, else ``flywheel`` when present, else the first speed
    column. ``metadata["gaps"]`` maps each channel with a NaN to where its first one is
    (``"line L, column C"``), ``metadata["teeth"]`` the sensors sidecar's teeth and
    ``metadata["source_rate_hz"]`` its channels' source rates (:func:`read_source_rates`). Raises
    :class:`SpeedFileError` naming the file, line and column of any other problem.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except UnicodeDecodeError as exc:
        raise SpeedFileError(f"{path}: not a text CSV file ({exc.reason})") from None
    lines = text.splitlines()
    header = _read_header(path, lines)
    body = lines[header.line :]
    warnings = []
    if body and text and text[-1] not in "\r\n":
        # every writer ends its rows with a line break: a cut copy or an interrupted write
        warnings.append(
            f"{path}, line {len(lines)}: the last row is cut (the file does not end with a line "
            "break: truncated?); the row is dropped"
        )
        body = body[:-1]
    first_data_line = header.line + 1
    data = _parse_body(path, body, header.delimiter, len(header.names), first_data_line)
    if len(data) < 16:
        raise SpeedFileError(f"{path}: {len(data)} data rows; a run needs at least 16 samples")
    line_of = _data_lines(body, first_data_line)
    time_s = data[:, 0]
    rate_hz = _check_time(path, time_s, line_of, body, header)
    names = header.names
    speeds = {
        name: data[:, col] * factor
        for col, (name, factor) in enumerate(zip(names[1:], header.factors, strict=True), start=1)
    }
    gaps = {}
    for col, (name, values) in enumerate(speeds.items(), start=2):
        missing = np.flatnonzero(np.isnan(values))
        if len(missing):
            gaps[name] = f"line {line_of[missing[0]]}, column {col}"
    if reference is None:
        reference = "flywheel" if "flywheel" in speeds else names[1]
    metadata: dict = {"comments": header.comments} if header.comments else {}
    if gaps:
        metadata["gaps"] = gaps
    sidecar = path.with_name(f"{path.stem}.sensors.json")
    teeth = read_sensors(sidecar)
    if teeth:  # written by `torsion ingest`: teeth of the pulse sensors
        metadata["teeth"] = teeth
    source_rates = read_source_rates(sidecar)
    if source_rates:  # written by `torsion ingest`: CAN message rates below the grid's
        metadata["source_rate_hz"] = source_rates
    return Run(
        name=path.stem,
        start_s=float(time_s[0]),
        rate_hz=float(rate_hz),
        speeds_rpm=speeds,
        reference=reference,
        source=str(path),
        metadata=metadata,
        warnings=warnings,
    )


def read_speed_csv(path: str | Path, reference: str | None = None) -> Run:
    """:func:`read_speed_table` refusing a gap in any channel (the error names the file, line
    and column of the first NaN)."""
    run = read_speed_table(path, reference)
    run.require_finite()
    return run


def write_speed_csv(
    path: str | Path, time_s: np.ndarray, columns: Mapping[str, np.ndarray], digits: int = 17
) -> Path:
    """Write ``time [s]`` and ``name [unit]`` columns (``columns`` maps "name [unit]" to arrays)
    atomically; ``digits`` significant digits (17: every float64 bit, as the shortest text that
    reads back as the same float64). NaN is written ``nan``."""
    with open_speed_csv(path, list(columns), digits) as write:
        write(time_s, list(columns.values()))
    return Path(path)


@contextlib.contextmanager
def open_speed_csv(
    path: str | Path, names: Sequence[str], digits: int = 17
) -> Iterator[Callable[[np.ndarray, Sequence[np.ndarray]], None]]:
    """A speed CSV written as it goes: yields ``write(time_s, columns)`` appending rows (the
    columns in the order of ``names``, each "name [unit]"); the file appears, whole, when the
    block ends without an error (atomic).

    ``digits`` 17 (the default) writes every float64 exactly, each number as the shortest text
    that reads back as the same float64 (as ``repr``: ``674.1327130705268`` where ``%.17g``
    writes ``674.13271307052685``), formatted by pyarrow's CSV writer in
    C: about 4x faster than ``%``-formatting 17 digits in Python, which took a fifth of the
    sample campaign's ingest (issue 29). Other ``digits`` write ``%.<digits>g``.
    """
    from torsion.fileio import atomic_path, write_csv_rows

    digits = int(digits)
    fmt = f"%.{digits}g"
    with atomic_path(Path(path)) as tmp, open(tmp, "w", newline="") as handle:
        handle.write(",".join(["time [s]", *names]) + "\n")

        def write(time_s: np.ndarray, columns: Sequence[np.ndarray]) -> None:
            values = [np.asarray(time_s, dtype=np.float64)] + [
                np.asarray(v, dtype=np.float64) for v in columns
            ]
            if digits >= 17:
                handle.flush()
                _write_exact_csv_rows(values, handle.buffer)
                return
            write_csv_rows(handle, np.column_stack(values), fmt)

        yield write


def _write_exact_csv_rows(values: Sequence[np.ndarray], stream) -> None:
    """Rows of the equal-length float64 ``values`` as CSV text (no header) written to the binary
    ``stream``, each number the shortest text that reads back as the same float64; ``nan``,
    ``inf``, ``-inf`` as such. pyarrow writes a batch of rows at a time into the file: the text
    of a whole run is never held in memory (13 MB of the sample campaign's peak, issue 29)."""
    import pyarrow as pa
    import pyarrow.csv as pacsv

    lengths = {len(v) for v in values}
    if len(lengths) > 1:
        raise ValueError(f"speed CSV columns of different lengths: {sorted(lengths)}")
    table = pa.table({f"c{i}": pa.array(v) for i, v in enumerate(values)})
    pacsv.write_csv(table, stream, pacsv.WriteOptions(include_header=False))
