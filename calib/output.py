"""Writing a calibration's results, each file atomically (a temporary file, then a rename).

- ``parameters.toml``: the calibrated set, loadable by every command with ``--params``. Over a
  shipped preset it is an override in short form (``[meta] base = "<preset>"`` and the keys that
  differ from the preset, in SI with the engineers' unit in a comment); over a complete custom
  set it is that set in full with the calibrated values.
- ``cases.csv`` / ``cases.parquet``: one row per target (case, gear, load, quantity, target,
  sigma, before, after, residuals in sigmas, the per-case fit's value).
- ``convergence.csv``: best cost against iteration and evaluations, per fit.
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path

import numpy as np


def _toml_string(text: str) -> str:
    return json.dumps(str(text), ensure_ascii=False)


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        if math.isnan(value):
            return "nan"
        if math.isinf(value):
            return "inf" if value > 0 else "-inf"
        return repr(value)
    if isinstance(value, str):
        return _toml_string(value)
    if isinstance(value, list | tuple):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"cannot write {type(value).__name__} to TOML")


def _si_raw(p, value):
    """A parameter value in SI as an override entry: quantity strings, or plain numbers."""
    if isinstance(value, np.ndarray):
        return [f"{float(v)!r} {p.si_unit}" if p.si_unit else float(v) for v in value]
    return f"{float(value)!r} {p.si_unit}" if p.si_unit else float(value)


def _display(p, written=None) -> str:
    """``p``'s value in the unit the base set writes it in (``written``: that Parameter)."""
    if written is not None and written.unit and written.si_unit == p.si_unit:
        from dataclasses import replace

        p = replace(p, unit=written.unit)
    value = p.display_value()
    unit = f" {p.unit}" if p.unit else ""
    if isinstance(value, list):
        return "[" + ", ".join(f"{v:.6g}" for v in value) + "]" + unit
    return f"{value:.6g}{unit}"


def preset_name(params) -> str | None:
    """The shipped preset ``params`` derive from, or None for a custom complete set."""
    from importlib import resources

    origin = Path(params.origin)
    try:
        presets = Path(str(resources.files("torsion.model.presets")))
    except (ModuleNotFoundError, TypeError):
        return None
    if origin.parent.resolve() == presets.resolve() and origin.suffix == ".toml":
        return origin.stem
    return None


def parameters_toml(calibrated, header: list[str], base=None) -> str:
    """The text of ``parameters.toml`` (module doc)."""
    from torsion.model.params import ParameterSet

    lines = [f"# {h}" for h in header]
    base_name = preset_name(calibrated)
    if base_name is not None:
        preset = ParameterSet.preset(base_name)
        keys = [k for k in calibrated.differences(preset) if k in preset]
        lines += ["", "[meta]", f"base = {_toml_string(base_name)}"]
        sections: dict[str, list[str]] = {}
        for key in keys:
            p = calibrated.parameter(key)
            section, _, rest = key.partition(".")
            written = base.parameter(key) if base is not None and key in base else None
            entry = f"{rest} = {_toml_value(_si_raw(p, p.value))}  # {_display(p, written)}"
            sections.setdefault(section, []).append(entry)
        for section, entries in sections.items():
            lines += ["", f"[{section}]", *entries]
        return "\n".join(lines) + "\n"
    # a complete set: every value, with its unit, meaning and source
    lines += ["", "[meta]"]
    for k, v in calibrated.meta.items():
        if isinstance(v, str | int | float | bool | list):
            lines.append(f"{k} = {_toml_value(v)}")
    for p in calibrated:
        lines += ["", f"[{p.key}]"]
        if isinstance(p.value, np.ndarray):
            lines.append(f"value = {_toml_value([float(v) for v in p.display_value()])}")
            if p.unit:
                lines.append(f"unit = {_toml_string(p.unit)}")
        elif p.unit:
            lines.append(f"value = {_toml_string(f'{p.display_value()!r} {p.unit}')}")
        else:
            lines.append(f"value = {_toml_value(float(p.value))}")
        if p.si_unit:
            lines.append(f"si_unit = {_toml_string(p.si_unit)}")
        for name in ("meaning", "source", "assumption", "per"):
            text = getattr(p, name)
            if text:
                lines.append(f"{name} = {_toml_string(text)}")
    return "\n".join(lines) + "\n"


def write_parameters(path, calibrated, header: list[str], base=None) -> Path:
    from torsion.fileio import write_atomic

    return write_atomic(path, parameters_toml(calibrated, header, base).encode("utf-8"))


def write_table(folder, stem: str, rows: list[dict], columns: list[str], parquet: bool = True):
    """``stem.csv`` (and ``stem.parquet``) from ``rows`` with ``columns`` in that order."""
    from torsion.fileio import write_atomic

    folder = Path(folder)
    buffer = io.StringIO()
    writer = csv.DictWriter(buffer, fieldnames=columns, extrasaction="ignore", lineterminator="\n")
    writer.writeheader()
    for row in rows:
        writer.writerow({k: _csv_cell(row.get(k)) for k in columns})
    write_atomic(folder / f"{stem}.csv", buffer.getvalue().encode("utf-8"))
    if parquet:
        import pyarrow as pa
        import pyarrow.parquet as pq

        data = {k: [_parquet_cell(row.get(k)) for row in rows] for k in columns}
        table = pa.table(data)
        sink = pa.BufferOutputStream()
        pq.write_table(table, sink)
        write_atomic(folder / f"{stem}.parquet", sink.getvalue().to_pybytes())


def _csv_cell(value):
    if value is None:
        return ""
    if isinstance(value, float):
        return "" if not math.isfinite(value) else repr(value)
    return value


def _parquet_cell(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
