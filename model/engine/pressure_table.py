"""A user-supplied cylinder-pressure table (CSV) instead of the Wiebe model.

Layout (comma-separated, UTF-8; blank lines and lines starting with ``#`` are ignored)::

    # measured on the test bench, 2024-05-03
    crank angle [deg],p [bar] @ 1000 rpm 0 %,p [bar] @ 1000 rpm 100 %,p [bar] @ 1400 rpm 0 %,...
    -360,1.02,2.31,1.01,...
    -359.5,1.02,2.31,1.01,...
    ...
    359.5,1.03,2.40,1.02,...

* The header's first cell is ``crank angle [deg]``: the cylinder-local crank angle from firing
  TDC (negative before TDC); the values may start anywhere (-360 or 0 are usual), must be
  strictly increasing and cover one 720 deg cycle (the gap from the last angle to the first
  + 720 deg must not exceed the largest step), and are taken as periodic.
* Every other header cell is ``p [UNIT] @ SPEED rpm LOAD %`` with UNIT one of Pa, kPa, bar, MPa
  (absolute pressure). The (speed, load) pairs must form a full grid: every load at every
  speed, each exactly once. Include 0 % (motored) and 100 % (full load): the throttle is the
  load fraction and is clamped to the loads of the table, speeds to its speed range.
* Every data row has one number per header cell; pressures finite and > 0.
"""

from __future__ import annotations

import csv
import math
import re
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from torsion.errors import TorsionError

from .parameters import _CYCLE, _DEG, _RPM


# ---------------------------------------------------------------------------------------------
# User-supplied pressure table
# ---------------------------------------------------------------------------------------------
class PressureTableError(TorsionError, ValueError):
    """A pressure-table CSV that cannot be read; the message names file, line and column."""


@dataclass(frozen=True, eq=False)
class PressureTable:
    """Cylinder pressure vs crank angle on a (load, speed) grid, SI.

    Attributes
    ----------
    crank_angle : numpy.ndarray
        Cylinder-local crank angles [rad ATDC firing], strictly increasing, covering 720 deg.
    speed : numpy.ndarray
        Engine speeds [rad/s], increasing.
    load : numpy.ndarray
        Loads as fractions [-] (0 motored, 1 full load), increasing; the throttle is the load.
    pressure : numpy.ndarray
        Absolute cylinder pressure [Pa], shape (load, speed, angle).
    source : str
        File the table was read from.
    """

    crank_angle: np.ndarray
    speed: np.ndarray
    load: np.ndarray
    pressure: np.ndarray
    source: str = ""


_PRESSURE_UNITS = {"pa": 1.0, "kpa": 1.0e3, "bar": 1.0e5, "mpa": 1.0e6}
_NUMBER_TEXT = r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?"
_ANGLE_HEADER = re.compile(r"^crank[ _]angle\s*\[deg\]$", re.IGNORECASE)
_PRESSURE_HEADER = re.compile(
    rf"^p\s*\[(?P<unit>pa|kpa|bar|mpa)\]\s*@\s*(?P<speed>{_NUMBER_TEXT})\s*rpm\s+"
    rf"(?P<load>{_NUMBER_TEXT})\s*%$",
    re.IGNORECASE,
)


def load_pressure_table(csv_path) -> PressureTable:
    """Read a cylinder-pressure table (pressure vs crank angle per speed and load) from CSV.

    The layout is the module's (comma-separated, UTF-8, ``crank angle [deg]`` then
    ``p [UNIT] @ SPEED rpm LOAD %`` columns over one 720 deg cycle, a full speed × load grid).
    Returns a :class:`PressureTable` (angles [rad], speeds [rad/s], loads [-], pressures [Pa]).
    Raises :class:`PressureTableError` naming the file, the line (1-based) and the column
    (1-based and its header) of the first problem, what was expected and what was found.
    """
    path = Path(csv_path)
    try:
        text = path.read_text(encoding="utf-8-sig")
    except OSError as error:
        raise PressureTableError(f"{path}: cannot read the pressure table ({error})") from error
    except UnicodeDecodeError as error:
        raise PressureTableError(f"{path}: not a UTF-8 text file ({error})") from error
    header = None
    header_line = 0
    columns = []  # (speed_rpm, load_pct, factor)
    angles, rows = [], []
    for line_no, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if not stripped or stripped.startswith("#"):
            continue
        cells = [cell.strip() for cell in next(csv.reader([line]))]
        where = f"{path}, line {line_no}"
        if header is None:
            header, header_line = cells, line_no
            columns = _header_columns(cells, where)
            continue
        if len(cells) != len(header):
            raise PressureTableError(
                f"{where}: expected {len(header)} cells like the header (line {header_line}), "
                f"found {len(cells)}"
            )
        values = _row_values(cells, header, where)
        if angles and values[0] <= angles[-1][1]:
            raise PressureTableError(
                f"{where}: column 1 ('crank angle [deg]'): angles must increase strictly, found "
                f"{cells[0]} after {angles[-1][1]:g} (line {angles[-1][0]})"
            )
        angles.append((line_no, values[0]))
        rows.append(values[1:])
    if header is None:
        raise PressureTableError(f"{path}: empty file, expected a header 'crank angle [deg],...'")
    if len(rows) < 3:
        raise PressureTableError(
            f"{path}: expected at least 3 data rows after the header "
            f"(line {header_line}), found {len(rows)}"
        )
    angle_deg = np.array([a for _, a in angles])
    _check_cycle(angle_deg, f"{path}, line {angles[-1][0]}", angles[0][0])
    speeds, loads, pressure = _pressure_grid(columns, np.array(rows), f"{path}, line {header_line}")
    return PressureTable(
        crank_angle=angle_deg * _DEG,
        speed=np.array(speeds) * _RPM,
        load=np.array(loads) / 100.0,
        pressure=pressure,
        source=str(path),
    )


def _header_columns(cells: list[str], where: str) -> list[tuple[float, float, float]]:
    """The pressure columns of a header line: ``(speed rpm, load %, unit factor to Pa)``."""
    if not _ANGLE_HEADER.match(cells[0]):
        raise PressureTableError(
            f"{where}: column 1: expected the header 'crank angle [deg]', found {cells[0]!r}"
        )
    if len(cells) < 2:
        raise PressureTableError(
            f"{where}: expected at least one pressure column 'p [bar] @ 1000 rpm 100 %'"
        )
    seen: dict[tuple[float, float], int] = {}
    columns = []
    for col, cell in enumerate(cells[1:], start=2):
        match = _PRESSURE_HEADER.match(cell)
        if not match:
            raise PressureTableError(
                f"{where}: column {col}: expected a header like 'p [bar] @ 1000 rpm 100 %', "
                f"found {cell!r}"
            )
        key = (float(match["speed"]), float(match["load"]))
        if key in seen:
            raise PressureTableError(
                f"{where}: column {col} ({cell!r}) repeats the operating point of column "
                f"{seen[key]}"
            )
        seen[key] = col
        if key[0] <= 0:
            raise PressureTableError(f"{where}: column {col} ({cell!r}): the speed must be > 0 rpm")
        columns.append((key[0], key[1], _PRESSURE_UNITS[match["unit"].lower()]))
    return columns


def _row_values(cells: list[str], header: list[str], where: str) -> list[float]:
    """The numbers of a data row: finite, the pressures (after column 1) positive."""
    values = []
    for col, cell in enumerate(cells, start=1):
        name = header[col - 1]
        try:
            value = float(cell)
        except ValueError:
            raise PressureTableError(
                f"{where}: column {col} ({name!r}): expected a number, found {cell!r}"
            ) from None
        if not math.isfinite(value):
            raise PressureTableError(
                f"{where}: column {col} ({name!r}): expected a finite number, found {cell!r}"
            )
        if col > 1 and value <= 0:
            raise PressureTableError(
                f"{where}: column {col} ({name!r}): expected an absolute pressure > 0, "
                f"found {cell!r}"
            )
        values.append(value)
    return values


def _check_cycle(angle_deg: np.ndarray, where: str, first_line: int) -> None:
    """The angles cover one 720 deg cycle: no gap to the next cycle wider than the largest step."""
    steps = np.diff(angle_deg)
    gap = angle_deg[0] + 720.0 - angle_deg[-1]
    if gap <= 0:
        raise PressureTableError(
            f"{where}: column 1: the angles span {angle_deg[-1] - angle_deg[0]:g} deg from "
            f"line {first_line}; one cycle is less than 720 deg"
        )
    if gap > steps.max() * (1.0 + 1e-9) + 1e-9:
        raise PressureTableError(
            f"{where}: column 1: the angles cover {angle_deg[-1] - angle_deg[0]:g} deg "
            f"(from {angle_deg[0]:g}); a full 720 deg cycle is needed (gap "
            f"{gap:g} deg exceeds the largest step {steps.max():g} deg)"
        )


def _pressure_grid(columns, data: np.ndarray, where: str):
    """Speeds [rpm], loads [%] and pressures [Pa] ``(load, speed, angle)`` of a full grid."""
    speeds = sorted({c[0] for c in columns})
    loads = sorted({c[1] for c in columns})
    index = {(c[0], c[1]): i for i, c in enumerate(columns)}
    pressure = np.empty((len(loads), len(speeds), data.shape[0]))
    for li, load in enumerate(loads):
        for si, speed in enumerate(speeds):
            if (speed, load) not in index:
                raise PressureTableError(
                    f"{where}: the (speed, load) grid is incomplete: no column for "
                    f"{speed:g} rpm {load:g} %; every load is needed at every speed"
                )
            i = index[(speed, load)]
            pressure[li, si] = data[:, i] * columns[i][2]
    return speeds, loads, pressure


def _bracket_numpy(grid, x):
    """Lower index and fraction of x in an increasing grid, x clamped to the grid (vectorised)."""
    grid = np.asarray(grid, dtype=float)
    x = np.clip(np.asarray(x, dtype=float), grid[0], grid[-1])
    if grid.size == 1:
        return np.zeros(x.shape, int), np.zeros(x.shape)
    i = np.clip(np.searchsorted(grid, x, side="right") - 1, 0, grid.size - 2)
    return i, (x - grid[i]) / (grid[i + 1] - grid[i])


def table_pressure(crank_angle, speed_rad_s, throttle, table: PressureTable):
    """Pressure from a :class:`PressureTable`, linear in load and speed, periodic-linear in angle.

    Parameters
    ----------
    crank_angle : array_like
        Cylinder-local crank angle [rad]; broadcast with speed and throttle.
    speed_rad_s : array_like
        Engine speed [rad/s], clamped to the table's speeds.
    throttle : array_like
        Load fraction [-], clamped to the table's loads.

    Returns
    -------
    numpy.ndarray
        Pressure [Pa abs].
    """
    phi, omega, load = np.broadcast_arrays(
        np.asarray(crank_angle, float), np.asarray(speed_rad_s, float), np.asarray(throttle, float)
    )
    a0 = table.crank_angle[0]
    # Periodic linear interpolation in angle on each (load, speed) trace.
    grid = np.concatenate((table.crank_angle, [a0 + _CYCLE]))
    traces = np.concatenate((table.pressure, table.pressure[..., :1]), axis=-1)
    u = np.mod(phi - a0, _CYCLE) + a0
    ia = np.clip(np.searchsorted(grid, u, side="right") - 1, 0, grid.size - 2)
    fa = (u - grid[ia]) / (grid[ia + 1] - grid[ia])
    il, fl = _bracket_numpy(table.load, load)
    is_, fs = _bracket_numpy(table.speed, omega)
    nl, ns = table.load.size, table.speed.size
    result = np.zeros(phi.shape)
    for dl, wl in ((0, 1.0 - fl), (1, fl)):
        li = np.minimum(il + dl, nl - 1)
        for ds, ws in ((0, 1.0 - fs), (1, fs)):
            si = np.minimum(is_ + ds, ns - 1)
            trace = traces[li, si, ia] * (1.0 - fa) + traces[li, si, ia + 1] * fa
            result += wl * ws * trace
    return result
