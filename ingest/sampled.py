"""Sampled channels from CSV and NumPy files (formats in ``docs/formats.md``).

CSV: first column ``time [s]``, then ``name [unit]`` columns (``V`` for raw pickup signals, ``rpm``
for speeds). NumPy ``.npz``: one array per channel plus ``time_s`` or ``rate_hz`` (and ``start_s``),
units as ``unit_<name>``, teeth as ``teeth_<name>``, edge-timestamp arrays as ``edges_<name>``.
NumPy ``.npy``: a 1-D array is edge timestamps [s]; a 2-D array is time [s] then channels.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from .errors import IngestError, MalformedLineError
from .folder import write_speed_csv as write_sampled_csv  # the one speed-CSV writer
from .types import EdgeChannel, SampledChannel, TestLog

__all__ = ["read_numpy", "read_sampled_csv", "write_sampled_csv"]

_HEADER = re.compile(r"^\s*(?P<name>[^\[\]]+?)\s*\[(?P<unit>[^\]]*)\]\s*$")


def printed_resolution(texts) -> float:
    """The resolution of numbers as printed: ``10**-d`` for ``d`` decimals (0 if unknown).

    ``texts`` are a sample of the printed values; exponent notation gives 0 (full precision).
    """
    decimals = 0
    for text in texts:
        text = str(text).strip()
        if "e" in text.lower():
            return 0.0
        if "." in text:
            decimals = max(decimals, len(text) - text.index(".") - 1)
    return 10.0**-decimals if decimals else 1.0


def uniform_rate(time_s: np.ndarray, resolution_s: float = 0.0) -> tuple[float, float]:
    """Rate of a time column and the deviation from it that its printed precision explains.

    The rate is the mean over the whole column (first to last sample), which rounding of each
    time to ``resolution_s`` changes by only ``resolution / duration``; it is snapped to a whole
    number of Hz when within that. The returned tolerance is half the resolution (rounding) plus
    1 % of a period.
    """
    n = len(time_s)
    duration = float(time_s[-1] - time_s[0])
    rate = (n - 1) / duration
    slack = rate * (resolution_s + 4 * np.finfo(float).eps * abs(float(time_s[-1]))) / duration
    if abs(rate - round(rate)) <= max(slack, 1e-9 * rate):
        rate = float(round(rate))
    return rate, 0.5 * resolution_s + 0.01 / rate


def _uniform(
    time_s: np.ndarray,
    source: str,
    name: str,
    warnings: list[str],
    resolution_s: float = 0.0,
) -> tuple[float, float, np.ndarray | None]:
    """Start and rate of a time column; the uniform time base if it had to be resampled.

    Times uniform to their printed precision (``resolution_s``, e.g. 1e-8 s for 8 decimals)
    are uniform: no resampling, no warning.
    """
    if len(time_s) < 2:
        raise IngestError(f"{source}: channel {name!r} needs at least two samples")
    steps = np.diff(time_s)
    if np.any(steps <= 0):
        first = int(np.flatnonzero(steps <= 0)[0])
        raise IngestError(
            f"{source}: time column not increasing at row {first + 2} "
            f"({time_s[first]!r} s then {time_s[first + 1]!r} s)"
        )
    rate, tolerance = uniform_rate(time_s, resolution_s)
    uniform = time_s[0] + np.arange(len(time_s)) / rate
    deviation = float(np.max(np.abs(time_s - uniform)))
    if deviation > tolerance:
        warnings.append(
            f"{source}: time column not uniform (up to {deviation:.3g} s from {rate:.6g} Hz, "
            f"more than its printed precision explains); channels resampled linearly"
        )
        return float(time_s[0]), rate, uniform
    return float(time_s[0]), rate, None


# units a sampled CSV channel may have: speeds, pickup voltages, edges, and the workbench's
# other measured quantities; anything else is refused rather than silently dropped
KNOWN_UNITS = {
    "rpm",
    "1/min",
    "rad/s",
    "Hz",
    "V",
    "mV",
    "edges",
    "",
    "deg",
    "rad",
    "%",
    "N m",
    "Nm",
    "km/h",
    "m/s",
    "bar",
    "Pa",
    "s",
}
# the largest magnitude stored (channels are float32): beyond it a value would become infinite
_LARGEST = 1e30


def _check_columns(path: Path, parsed) -> None:
    """Duplicated channel names and unknown units, named by line 1 and the column."""
    seen: dict[str, int] = {}
    for column, match in enumerate(parsed, start=1):
        name, unit = match["name"].strip(), match["unit"].strip()
        if name in seen:
            raise IngestError(
                f"{path}, line 1, column {column}: duplicate column {name!r} (first in column "
                f"{seen[name]})"
            )
        seen[name] = column
        if unit not in KNOWN_UNITS:
            raise IngestError(
                f"{path}, line 1, column {column}: {name!r} in unknown unit {unit!r}; expected "
                f"one of {', '.join(sorted(u for u in KNOWN_UNITS if u))}"
            )


def _check_values(path: Path, values, parsed) -> None:
    """Non-finite or unrepresentable values, named by line and column."""
    matrix = values.to_numpy(dtype=np.float64)
    bad = ~np.isfinite(matrix) | (np.abs(matrix) > _LARGEST)
    if bad.any():
        row, column = (int(v) for v in np.argwhere(bad)[0])
        line = int(values.index[row]) + 2
        raise IngestError(
            f"{path}, line {line}, column {column + 1} ({parsed[column]['name'].strip()}): "
            f"value {float(matrix[row, column])!r} is not a finite measurement"
        )


def partial_last_row(path: str | os.PathLike) -> bool:
    """The file's last row is cut: it does not end with a line break (every writer ends its
    rows with one, so a truncated copy or an interrupted write shows this way)."""
    with open(path, "rb") as handle:
        handle.seek(0, os.SEEK_END)
        if handle.tell() == 0:
            return False
        handle.seek(-1, os.SEEK_END)
        return handle.read(1) not in (b"\n", b"\r")


def read_sampled_csv(path: str | os.PathLike, strict: bool = False) -> TestLog:
    """A CSV of sampled channels: ``time [s]`` then ``name [unit]`` columns."""
    import pandas as pd

    path = Path(path)
    with open(path, encoding="utf-8", errors="replace") as handle:
        header = handle.readline().strip().split(",")
    parsed = [_HEADER.match(h) for h in header]
    if not parsed or parsed[0] is None or parsed[0]["name"].lower() != "time":
        raise IngestError(
            f"{path}, line 1: expected a first column 'time [s]', found {header[0]!r}"
        )
    if parsed[0]["unit"] != "s":
        raise IngestError(f"{path}, line 1: the time column must be in s, found {header[0]!r}")
    for column, match in zip(header[1:], parsed[1:], strict=True):
        if match is None:
            raise IngestError(
                f"{path}, line 1: expected a column header 'name [unit]', found {column!r}"
            )
    _check_columns(path, parsed)
    table = pd.read_csv(path, dtype=str, keep_default_na=False, skipinitialspace=True)
    warnings: list[str] = []
    if len(table) and partial_last_row(path):
        message = (
            f"{path}, line {len(table) + 1}: the last row is cut (the file does not end with a "
            "line break: truncated?); the row is dropped"
        )
        if strict:
            raise MalformedLineError(message)
        warnings.append(message)
        table = table.iloc[:-1]
    values = table.apply(pd.to_numeric, errors="coerce")
    bad_rows = np.flatnonzero(values.isna().any(axis=1).to_numpy())
    if len(bad_rows):
        lines = bad_rows + 2  # header is line 1
        if strict:
            raise MalformedLineError(
                f"{path}, line {lines[0]}: expected numbers in every column, found "
                f"{','.join(table.iloc[bad_rows[0]].tolist())!r}"
            )
        shown = ", ".join(str(n) for n in lines[:5]) + (", …" if len(lines) > 5 else "")
        warnings.append(f"{path}: {len(lines)} malformed lines skipped, first at line {shown}")
        values = values.drop(index=values.index[bad_rows])
    _check_values(path, values, parsed)
    time_s = values.iloc[:, 0].to_numpy(dtype=np.float64)
    resolution = printed_resolution(table.iloc[:1000, 0]) if len(table) else 0.0
    start, rate, uniform = _uniform(time_s, str(path), header[0], warnings, resolution)
    log = TestLog(source=str(path), warnings=warnings)
    for column, match in zip(values.columns[1:], parsed[1:], strict=True):
        data = values[column].to_numpy(dtype=np.float64)
        if uniform is not None:
            data = np.interp(uniform, time_s, data)
        name = match["name"].strip()
        log.channels[name] = SampledChannel(
            name=name,
            unit=match["unit"].strip(),
            start_s=start,
            rate_hz=rate,
            data=data.astype(np.float32),
        )
    return log


# the most a NumPy file may unpack to (bytes): beyond any speed log of a test day
MAX_NUMPY_BYTES = 4e9


def _check_numpy_sizes(path: Path) -> None:
    """Refuse a NumPy file whose arrays declare more than they hold (an "NPZ bomb": a header
    promising terabytes, or a tiny archive that inflates beyond :data:`MAX_NUMPY_BYTES`),
    naming the array, before anything is allocated."""
    import zipfile

    from numpy.lib import format as npformat

    def declared(handle, name: str) -> int:
        try:
            version = npformat.read_magic(handle)
            reader = (
                npformat.read_array_header_1_0
                if version == (1, 0)
                else npformat.read_array_header_2_0
            )
            shape, _order, dtype = reader(handle)
        except (ValueError, OSError, EOFError, SyntaxError):
            return -1  # not an array header: np.load names the problem
        count = 1
        for n in shape:
            count *= int(n)
        return count * dtype.itemsize

    def refuse(name: str, claim: float, holds: float) -> None:
        raise IngestError(
            f"{path}: array {name!r} declares {claim:.4g} bytes but the file holds {holds:.4g}"
            f" (a damaged or crafted file; limit {MAX_NUMPY_BYTES:.3g} bytes)"
        )

    if path.suffix.lower() == ".npy":
        with open(path, "rb") as handle:
            claim = declared(handle, path.stem)
            size = os.fstat(handle.fileno()).st_size
        if claim > size or claim > MAX_NUMPY_BYTES:
            refuse(path.stem, claim, size)
        return
    try:
        archive = zipfile.ZipFile(path)
    except (zipfile.BadZipFile, OSError, ValueError):
        return  # np.load names the problem
    with archive:
        total = 0.0
        for info in archive.infolist():
            total += info.file_size
            if total > MAX_NUMPY_BYTES:
                refuse(info.filename, total, path.stat().st_size)
            if not info.filename.endswith(".npy"):
                continue
            try:
                with archive.open(info) as handle:
                    claim = declared(handle, info.filename)
            except (zipfile.BadZipFile, OSError, ValueError, EOFError, RuntimeError):
                continue  # np.load names the problem
            if claim > info.file_size or claim > MAX_NUMPY_BYTES:
                refuse(info.filename.removesuffix(".npy"), claim, info.file_size)


def read_numpy(path: str | os.PathLike, channel_names: list[str] | None = None) -> TestLog:
    """A ``.npy`` or ``.npz`` file (conventions in the module notes)."""
    path = Path(path)
    log = TestLog(source=str(path))
    _check_numpy_sizes(path)
    try:
        loaded = np.load(path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as exc:
        raise IngestError(f"{path}: not a readable NumPy file: {exc}") from exc
    if path.suffix.lower() == ".npy":
        array = np.asarray(loaded)
        if array.ndim == 1:
            name = (channel_names or [path.stem])[0]
            log.edges[name] = EdgeChannel(name=name, edge_times_s=array.astype(np.float64))
            return log
        if array.ndim != 2 or array.shape[1] < 2:
            raise IngestError(
                f"{path}: expected a 1-D array of edge times or a 2-D array (time [s], channels), "
                f"found shape {array.shape}"
            )
        names = channel_names or [f"channel_{i}" for i in range(1, array.shape[1])]
        if len(names) != array.shape[1] - 1:
            raise IngestError(
                f"{path}: {array.shape[1] - 1} channel columns but {len(names)} names given"
            )
        start, rate, uniform = _uniform(array[:, 0], str(path), "time", log.warnings)
        for i, name in enumerate(names, start=1):
            data = array[:, i] if uniform is None else np.interp(uniform, array[:, 0], array[:, i])
            log.channels[name] = SampledChannel(name, "", start, rate, data.astype(np.float32))
        log.warnings.append(f"{path}: a .npy file carries no units; channels have unit ''")
        return log
    with loaded as archive:
        keys = set(archive.files)
        if "time_s" in keys:
            start, rate, uniform = _uniform(archive["time_s"], str(path), "time_s", log.warnings)
            time_s = archive["time_s"]
        elif "rate_hz" in keys:
            rate = float(archive["rate_hz"])
            start = float(archive["start_s"]) if "start_s" in keys else 0.0
            uniform = time_s = None
        else:
            rate = None
        special = {"time_s", "rate_hz", "start_s"}
        for key in sorted(keys - special):
            if key.startswith(("unit_", "teeth_", "location_")):
                continue
            array = np.asarray(archive[key])
            if key.startswith("edges_"):
                name = key[len("edges_") :]
                meta = _npz_meta(archive, keys, name)
                log.edges[name] = EdgeChannel(name, array.astype(np.float64), meta)
                continue
            if array.ndim != 1:
                log.warnings.append(f"{path}: array {key!r} is not 1-D; skipped")
                continue
            if rate is None:
                raise IngestError(
                    f"{path}: channel {key!r} needs a 'time_s' array or a 'rate_hz' scalar"
                )
            if uniform is not None:
                array = np.interp(uniform, time_s, array)
            unit = str(archive[f"unit_{key}"]) if f"unit_{key}" in keys else ""
            log.channels[key] = SampledChannel(
                key, unit, start, rate, array.astype(np.float32), _npz_meta(archive, keys, key)
            )
    return log


def _npz_meta(archive, keys: set[str], name: str) -> dict:
    meta = {}
    if f"teeth_{name}" in keys:
        meta["teeth"] = int(archive[f"teeth_{name}"])
    if f"location_{name}" in keys:
        meta["location"] = str(archive[f"location_{name}"])
    return meta
