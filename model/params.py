"""Parameter sets: named physical values with units, SI inside.

A parameter set is a TOML file. Each value has a dotted key (``damper.main_stiffness``), a value
with a labelled unit (``"379 Nm/deg"``) and, in a base set such as the shipped preset, its meaning
and either its source or the assumption behind it::

    [damper.main_stiffness]
    value = "379 Nm/deg"
    si_unit = "N*m/rad"            # optional: the dimension the value must have
    meaning = "Main-stage stiffness of the clutch torsional damper"
    source = "Study, Appendix 1"

    [gearbox.ratio]
    value = [16.41, 13.80, 11.28]  # a list: one value per gear when per = "gear"
    per = "gear"
    assumption = "why this value was chosen"

An override file (``--params`` over a preset) and ``--set KEY=VALUE`` may only change keys that
exist, and only to a value of the same dimension; the short form ``main_stiffness = "330 Nm/deg"``
under ``[damper]`` is accepted there. Bad input raises :class:`ParameterError` naming the file or
option, the key, what was expected and what was found. TOML is parsed with ``tomllib``: no
evaluation of expressions, no pickles.
"""

from __future__ import annotations

import difflib
import math
import re
import tomllib
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from .errors import ParameterError
from .param_checks import check_consistency as _check_consistency
from .param_checks import check_value as _check_value
from .param_checks import implausible as _implausible
from .param_checks import physical_sign  # noqa: F401  (its home is model.param_checks)
from .units import UnitError, _unit, quantity_to_si, to_si

PRESET_PACKAGE = "torsion.model.presets"
DEFAULT_PRESET = "heavy_truck_6x4"
ENTRY_FIELDS = {
    "value",
    "unit",
    "si_unit",
    "meaning",
    "source",
    "assumption",
    "per",
    "positive",
    "sd",
    "sd_basis",
}
# Why a prior standard deviation is what it is: measured on this truck, a catalogue or drawing
# tolerance of the part, assumed (no data: the spread of trucks of one type), or exact (a count,
# a ratio of tooth numbers, a design or numerical setting of the model, not a property that
# varies from truck to truck).
SD_BASES = ("measured", "catalogue", "assumed", "exact")

# Dimensions that are physically positive: inertia, torsional and linear stiffness, mass.
_POSITIVE_DIMENSIONS = ("kg*m^2", "N*m/rad", "N/m", "kg")


@dataclass(frozen=True)
class Parameter:
    """One named value. ``value`` is SI (a float, or an array for per-gear values)."""

    key: str
    value: float | np.ndarray
    si_unit: str
    unit: str  # the unit it was written in (used to print it back)
    meaning: str = ""
    source: str = ""
    assumption: str = ""
    per: str = ""  # "gear": value[i] belongs to gear i + 1
    positive: bool = False
    origin: str = ""  # file or option that set the value last
    # the prior: relative standard deviation of the value among trucks of this type (0: exact,
    # nan: not stated) and its basis (SD_BASES); ``sd_note`` says where the number comes from
    sd: float = math.nan
    sd_basis: str = ""

    @property
    def note(self) -> str:
        if self.assumption:
            return f"assumed: {self.assumption}"
        return self.source

    def display_value(self) -> float | list[float]:
        """The value in the unit it was written in."""
        scale = to_si(1.0, self.unit, self.si_unit) if self.unit else 1.0
        if isinstance(self.value, np.ndarray):
            return [float(v) / scale for v in self.value]
        return float(self.value) / scale


# Readable names of the coherent SI units engineers recognise, by dimension.
_NAMED_SI = (
    "N*m/rad",
    "N*m*s/rad",
    "N*m",
    "N/m",
    "N*s/m",
    "N",
    "kg*m^2",
    "kg/m^3",
    "Pa*s",
    "Pa",
    "rad/s",
    "rad",
    "1/rad",
    "m^2",
    "m/s",
    "m",
    "kg",
    "s",
    "1/s",
    "W",
)


def _si_unit_of(unit_text: str) -> str:
    """Coherent SI unit text for the dimension of ``unit_text`` (angles in rad)."""
    _, dim = _unit(unit_text)
    for name in _NAMED_SI:
        if _unit(name)[1] == dim:
            return name
    names = {
        "[mass]": "kg",
        "[length]": "m",
        "[time]": "s",
        "[angle]": "rad",
        "[current]": "A",
        "[temperature]": "K",
        "[substance]": "mol",
    }
    num, den = [], []
    for d, power in dim.items():
        name = names.get(d, d)
        text = name if abs(power) == 1 else f"{name}^{abs(power):g}"
        (num if power > 0 else den).append(text)
    out = "*".join(num) if num else ("1" if den else "")
    if den:
        out += "/" + "/".join(den)
    return out


def _is_positive_dimension(si_unit: str) -> bool:
    return any(_unit(si_unit)[1] == _unit(d)[1] for d in _POSITIVE_DIMENSIONS)


def _convert(raw: Any, si_unit: str | None, unit: str | None, where: str) -> tuple[Any, str, str]:
    """Convert a raw TOML value to SI. Returns (value, si_unit, unit as written)."""

    def one(item: Any) -> tuple[float, str]:
        if isinstance(item, bool):
            raise ParameterError(f"{where}: expected a number with a unit, found a boolean")
        if isinstance(item, int | float):
            value = float(item)
            if not math.isfinite(value):
                raise ParameterError(f"{where}: expected a finite number, found {item!r}")
            written = unit or ""
            if si_unit is None:
                return to_si(value, written, _si_unit_of(written)), written
            if not written and _unit(si_unit)[1] != _unit("")[1]:
                raise ParameterError(
                    f"{where}: {item!r} has no unit; expected a value in {si_unit} "
                    f'(write it like "{item} {si_unit}")'
                )
            return to_si(value, written, si_unit), written
        if isinstance(item, str):
            if not item.strip():
                raise ParameterError(f"{where}: missing value (empty string)")
            try:
                if si_unit is None:
                    from .units import parse_quantity

                    q = parse_quantity(item)
                    return to_si(q.value, q.unit, _si_unit_of(q.unit)), q.unit
                return quantity_to_si(item, si_unit)
            except UnitError as exc:
                raise ParameterError(f"{where}: {exc}") from None
        raise ParameterError(
            f'{where}: expected a number with a unit like "379 Nm/deg", found {type(item).__name__}'
        )

    try:
        if isinstance(raw, list):
            if not raw:
                raise ParameterError(f"{where}: missing value (empty list)")
            converted = [one(item) for item in raw]
            written = {w for _, w in converted}
            if len(written) > 1:
                raise ParameterError(f"{where}: mixed units in one list: {sorted(written)}")
            w = written.pop()
            si = si_unit if si_unit is not None else _si_unit_of(w)
            return np.array([v for v, _ in converted], dtype=float), si, w
        value, w = one(raw)
        return value, (si_unit if si_unit is not None else _si_unit_of(w)), w
    except UnitError as exc:
        raise ParameterError(f"{where}: {exc}") from None


def _walk(tree: Mapping[str, Any], prefix: str = "") -> Iterable[tuple[str, Any]]:
    """Yield (dotted key, entry) where entry is a value table or a short-form value."""
    for name, item in tree.items():
        key = f"{prefix}{name}"
        if isinstance(item, Mapping):
            if "value" in item or (item and set(item) <= ENTRY_FIELDS and prefix):
                yield key, dict(item)
            else:
                yield from _walk(item, key + ".")
        else:
            yield key, item


def _read_toml(path: Path) -> dict[str, Any]:
    from torsion.fileio import read_toml

    return read_toml(path, ParameterError, "parameter file")


class ParameterSet:
    """An ordered mapping of :class:`Parameter` by key, plus the set's metadata."""

    def __init__(self, parameters: Mapping[str, Parameter], meta: Mapping[str, Any], origin: str):
        self._parameters = dict(parameters)
        self.meta = dict(meta)
        self.origin = origin

    # ---- construction --------------------------------------------------------------------
    @classmethod
    def from_toml(cls, path: str | Path) -> ParameterSet:
        """Read a base parameter set (every key defined here, with its unit)."""
        path = Path(path)
        data = _read_toml(path)
        return cls._from_tree(data, str(path))

    @classmethod
    def preset(cls, name: str = DEFAULT_PRESET) -> ParameterSet:
        files = resources.files(PRESET_PACKAGE)
        candidate = files / f"{name}.toml"
        if not re.fullmatch(r"[A-Za-z0-9_]+", name) or not candidate.is_file():
            raise ParameterError(
                f"unknown preset {name!r}; available: {', '.join(available_presets())}"
            )
        return _cached_preset(name, candidate)

    @classmethod
    def _from_tree(cls, data: Mapping[str, Any], origin: str) -> ParameterSet:
        meta = dict(data.get("meta", {}))
        parameters: dict[str, Parameter] = {}
        for key, entry in _walk({k: v for k, v in data.items() if k != "meta"}):
            where = f"{origin}: key {key!r}"
            if isinstance(entry, dict):
                unknown = set(entry) - ENTRY_FIELDS
                if unknown:
                    raise ParameterError(
                        f"{where}: unknown field(s) {sorted(unknown)}; "
                        f"allowed: {sorted(ENTRY_FIELDS)}"
                    )
                if "value" not in entry:
                    raise ParameterError(f"{where}: missing 'value'")
                raw, fields = entry["value"], entry
            else:
                raw, fields = entry, {}
            si_unit = fields.get("si_unit")
            if si_unit is not None:
                try:
                    _unit(si_unit)
                except UnitError as exc:
                    raise ParameterError(f"{where}: si_unit: {exc}") from None
            value, si, written = _convert(raw, si_unit, fields.get("unit"), where)
            per = fields.get("per", "")
            if per not in ("", "gear"):
                raise ParameterError(f"{where}: per = {per!r}; expected 'gear' or nothing")
            if per and not isinstance(value, np.ndarray):
                raise ParameterError(f"{where}: per = 'gear' needs a list of values, one per gear")
            positive = bool(fields.get("positive", False)) or _is_positive_dimension(si)
            sd, basis = _prior_fields(fields, value, si, where)
            param = Parameter(
                key=key,
                value=value,
                si_unit=si,
                unit=written,
                meaning=str(fields.get("meaning", "")),
                source=str(fields.get("source", "")),
                assumption=str(fields.get("assumption", "")),
                per=per,
                positive=positive,
                origin=origin,
                sd=sd,
                sd_basis=basis,
            )
            _check_value(param, where)
            parameters[key] = param
        out = cls(parameters, meta, origin)
        _check_consistency(out, origin)
        return out

    # ---- access ----------------------------------------------------------------------------
    def __contains__(self, key: str) -> bool:
        return key in self._parameters

    def __iter__(self):
        return iter(self._parameters.values())

    def __len__(self) -> int:
        return len(self._parameters)

    def keys(self) -> list[str]:
        return list(self._parameters)

    def parameter(self, key: str) -> Parameter:
        try:
            return self._parameters[key]
        except KeyError:
            raise ParameterError(self._unknown_key_message(key, self.origin)) from None

    def value(self, key: str, gear: int | None = None) -> float | np.ndarray:
        """SI value of ``key``; for a per-gear value, the value in ``gear`` (1-based)."""
        p = self.parameter(key)
        if p.per == "gear" and gear is not None:
            return float(p.value[self.gear_index(gear, p)])
        return p.value

    def get(self, key: str, default: Any = None) -> Any:
        return self._parameters[key].value if key in self._parameters else default

    def gear_index(self, gear: int, p: Parameter | None = None) -> int:
        count = self.gear_count
        if not 1 <= int(gear) <= count:
            raise ParameterError(f"gear {gear} is out of range: this vehicle has gears 1–{count}")
        return int(gear) - 1

    @property
    def gear_count(self) -> int:
        lengths = {len(p.value) for p in self if p.per == "gear"}
        if not lengths:
            return 1
        if len(lengths) > 1:
            raise ParameterError(f"{self.origin}: per-gear values have different lengths {lengths}")
        return lengths.pop()

    def _unknown_key_message(self, key: str, where: str) -> str:
        close = difflib.get_close_matches(key, self.keys(), n=3, cutoff=0.6)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        return f"{where}: unknown parameter key {key!r}{hint} (`torsion params` lists them)"

    # ---- overrides -------------------------------------------------------------------------
    def _override(self, key: str, raw: Any, origin: str, index: int | None = None) -> Parameter:
        where = f"{origin}: key {key!r}"
        if key not in self._parameters:
            raise ParameterError(self._unknown_key_message(key, origin))
        base = self._parameters[key]
        if isinstance(raw, dict):
            unknown = set(raw) - ENTRY_FIELDS
            if unknown:
                raise ParameterError(f"{where}: unknown field(s) {sorted(unknown)}")
            if "value" not in raw:
                raise ParameterError(f"{where}: missing 'value'")
            if "si_unit" in raw and _unit(raw["si_unit"])[1] != _unit(base.si_unit)[1]:
                raise ParameterError(
                    f"{where}: si_unit {raw['si_unit']!r} differs from {base.si_unit!r}"
                )
            fields, raw = raw, raw["value"]
        else:
            fields = {}
        # a list of plain numbers is in the unit the base set writes that list in
        unit = fields.get("unit", base.unit if isinstance(raw, list) else None)
        try:
            value, _, written = _convert(raw, base.si_unit, unit, where)
        except ParameterError as exc:
            if "has no unit" in str(exc) and base.unit and base.unit != base.si_unit:
                # the unit the set writes it in, which `torsion params` lists
                shown = f"{raw:g}" if isinstance(raw, float) else str(raw)
                raise ParameterError(
                    f'{where}: {shown} has no unit; write it with one, like "{shown} {base.unit}"'
                    f' (the unit `torsion params` lists) or "{shown} {base.si_unit}"'
                ) from None
            raise
        if index is not None:
            if base.per != "gear":
                raise ParameterError(f"{where}: [{index}] given but {key} is not a per-gear value")
            if isinstance(value, np.ndarray):
                raise ParameterError(f"{where}: [{index}] takes one value, found a list")
            array = np.array(base.value, dtype=float)
            array[self.gear_index(index)] = value
            value, written = array, base.unit if written == "" and base.unit == "" else written
        elif base.per == "gear" and not isinstance(value, np.ndarray):
            raise ParameterError(
                f"{where}: a per-gear value needs a list of {len(base.value)} values "
                f"(or set one gear as {key}[N]=…)"
            )
        elif isinstance(value, np.ndarray) != isinstance(base.value, np.ndarray):
            what = "a list" if isinstance(value, np.ndarray) else "one value"
            need = (
                f"a list of {len(base.value)} values"
                if base.per or isinstance(base.value, np.ndarray)
                else "one value"
            )
            raise ParameterError(f"{where}: expected {need}, found {what}")
        if isinstance(base.value, np.ndarray) and len(value) != len(base.value):
            each = " (one per gear)" if base.per == "gear" else ""
            raise ParameterError(
                f"{where}: expected {len(base.value)} values{each}, found {len(value)}"
            )
        new = replace(
            base,
            value=value,
            unit=written if written or index is None else base.unit,
            origin=origin,
            meaning=str(fields.get("meaning", base.meaning)),
            source=str(fields.get("source", base.source if not fields else "")),
            assumption=str(fields.get("assumption", base.assumption)),
        )
        if "sd" in fields or "sd_basis" in fields:
            sd, basis = _prior_fields(
                {"sd_basis": base.sd_basis, **fields}, value, base.si_unit, where
            )
            new = replace(new, sd=sd, sd_basis=basis)
        if index is None and not fields:
            new = replace(new, source=f"set by {origin}", assumption="")
        _check_value(new, where)
        return new

    def with_values(
        self, values: Mapping[str, Any], origin: str, *, consistent: bool = True
    ) -> ParameterSet:
        """A copy with ``values`` (key -> raw TOML value) applied; the original is unchanged.
        Each value must lie in its physical range (:mod:`torsion.model.ranges`) and, unless
        ``consistent`` is false (more overrides follow), the set must keep its rules between
        keys."""
        params = dict(self._parameters)
        for raw_key, raw in values.items():
            key, index = _split_index(raw_key, origin)
            params[key] = _with_base(self, params)._override(key, raw, origin, index)
        out = ParameterSet(params, self.meta, self.origin)
        if consistent:
            _check_consistency(out, origin)
        return out

    def implausible(self) -> list[str]:
        """A warning per value that is possible but outside its plausible range (a stiffness of
        1e-9 Nm/deg): inside the physical range, so not an error."""
        return [text for p in self if (text := _implausible(p)) is not None]

    def with_overrides(self, assignments: Iterable[str], option: str = "--set") -> ParameterSet:
        """Apply ``KEY=VALUE`` strings from the command line."""
        values: dict[str, Any] = {}
        for text in assignments:
            if "=" not in text:
                raise ParameterError(
                    f"{option} {text!r}: expected KEY=VALUE, "
                    'e.g. damper.main_stiffness="330 Nm/deg"'
                )
            key, raw = (part.strip() for part in text.split("=", 1))
            if not raw:
                raise ParameterError(f"{option} {text!r}: missing value for key {key!r}")
            values[key] = _parse_cli_value(raw)
        out = self
        for key, raw in values.items():
            if isinstance(raw, str) and raw.startswith("*"):
                raw = out._scaled(key, raw, f"{option} {key}")
            out = out.with_values({key: raw}, f"option {option} {key}", consistent=False)
        if values:
            _check_consistency(out, f"option {option} " + ", ".join(values))
        return out

    def _scaled(self, raw_key: str, text: str, where: str) -> Any:
        """``KEY=*FACTOR``: the current value (every element of a list) times ``FACTOR``, as a
        raw SI value the override path converts back."""
        key, index = _split_index(raw_key, where)
        try:
            factor = float(text[1:])
        except ValueError:
            raise ParameterError(
                f"{where}={text!r}: expected *FACTOR with a number, e.g. {key}=*0.95"
            ) from None
        if not math.isfinite(factor):
            raise ParameterError(f"{where}={text!r}: the factor must be finite")
        if key not in self._parameters:
            raise ParameterError(self._unknown_key_message(key, where))
        p = self._parameters[key]
        shown = p.display_value()  # in the unit the set writes it in, so it prints back so

        def scaled(x: float) -> Any:
            return f"{x * factor!r} {p.unit}" if p.unit else x * factor

        if index is not None:
            return scaled(float(shown[self.gear_index(index, p)]))
        if isinstance(shown, list):
            return [x * factor for x in shown] if p.unit else [scaled(x) for x in shown]
        return scaled(float(shown))

    def layered(self, path: str | Path) -> ParameterSet:
        """Apply an override TOML file over this set."""
        path = Path(path)
        data = _read_toml(path)
        values = dict(_walk({k: v for k, v in data.items() if k != "meta"}))
        return self.with_values(values, str(path))

    def with_load(self, load: str | float | None) -> ParameterSet:
        """Set ``vehicle.mass`` from a load case: ``empty``, ``full`` or a mass (kg or "30 t")."""
        if load is None:
            return self
        mass = load_mass_kg(self, load)
        if "vehicle.mass_scale" in self:  # the truck's spread about its nominal load
            mass *= float(self.value("vehicle.mass_scale"))
        return self.with_values({"vehicle.mass": f"{mass!r} kg"}, f"--load {load}")

    # ---- output ----------------------------------------------------------------------------
    def rows(self) -> list[dict[str, Any]]:
        rows = []
        for p in self:
            rows.append(
                {
                    "key": p.key,
                    "value": p.display_value(),
                    "unit": p.unit,
                    "si_value": p.value.tolist() if isinstance(p.value, np.ndarray) else p.value,
                    "si_unit": p.si_unit,
                    "per": p.per,
                    "meaning": p.meaning,
                    "source": p.source,
                    "assumption": p.assumption,
                    "origin": p.origin,
                    "sd": p.sd,
                    "sd_basis": p.sd_basis,
                }
            )
        return rows

    def differences(self, other: ParameterSet) -> list[str]:
        """Keys whose values differ from ``other``'s."""
        out = []
        for p in self:
            q = other._parameters.get(p.key)
            if q is None or not np.allclose(p.value, q.value, rtol=1e-12, atol=0):
                out.append(p.key)
        return out


# ---- the preset cached resolved to SI ---------------------------------------------------------
# Reading a preset converts every value with pint (whose registry alone costs 0.3-0.4 s to
# build). The resolved set is cached: in the process (pickled bytes, a fresh copy per call) and
# on disk (TORSION_CACHE_DIR, else $XDG_CACHE_HOME/torsion or ~/.cache/torsion), keyed by the
# SHA-256 of the preset file, its path and the code that converts it (this module and
# units.py), so an edited preset or converter is read again. The cache holds only what the
# TOML gives (numbers, unit texts, notes); a cache that cannot be read or written is ignored.
_PRESETS: dict[str, bytes] = {}


def _cache_dir() -> Path:
    import os

    env = os.environ.get("TORSION_CACHE_DIR")
    if env:
        return Path(env)
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base) / "torsion"


def _cached_preset(name: str, candidate) -> ParameterSet:
    import hashlib
    import pickle

    text = candidate.read_bytes()
    digest = hashlib.sha256(text)
    digest.update(str(candidate).encode())
    for module in (__file__, str(Path(__file__).with_name("units.py"))):
        digest.update(Path(module).read_bytes())
    key = f"{name}-{digest.hexdigest()[:24]}"
    blob = _PRESETS.get(key)
    if blob is None:
        cache = _cache_dir() / f"preset-{key}.pickle"
        try:
            blob = cache.read_bytes()
            params = pickle.loads(blob)  # our own file, written below
            if not isinstance(params, ParameterSet):
                raise TypeError
        except (OSError, EOFError, pickle.UnpicklingError, TypeError, AttributeError):
            with resources.as_file(candidate) as path:
                params = ParameterSet.from_toml(path)
            blob = pickle.dumps(params, protocol=pickle.HIGHEST_PROTOCOL)
            try:
                from torsion.fileio import write_atomic

                cache.parent.mkdir(parents=True, exist_ok=True)
                write_atomic(cache, blob)
            except OSError:
                pass
        _PRESETS[key] = blob
    return pickle.loads(blob)


def _prior_fields(fields: Mapping[str, Any], value: Any, si_unit: str, where: str):
    """``(relative sd, basis)`` from an entry's ``sd`` and ``sd_basis``: ``sd = "5 %"``
    (relative), a quantity in the value's dimension (``"0.3 deg"``, scalar values only) or 0
    (exact); nan and "" when the entry states none."""
    basis = str(fields.get("sd_basis", "") or "")
    if basis and basis not in SD_BASES:
        raise ParameterError(f"{where}: sd_basis {basis!r}; expected one of {', '.join(SD_BASES)}")
    if "sd" not in fields:
        return math.nan, basis
    raw = fields["sd"]
    text = raw.strip() if isinstance(raw, str) else None
    if isinstance(raw, bool):
        raise ParameterError(f"{where}: sd: expected '5 %', a quantity or 0, found a boolean")
    if isinstance(raw, int | float):
        sd = float(raw)
        if sd != 0:
            raise ParameterError(
                f"{where}: sd = {raw!r}: give a percentage ('5 %'), a quantity with its unit, "
                "or 0 (exact)"
            )
    elif text and text.endswith("%"):
        try:
            sd = float(text[:-1]) / 100.0
        except ValueError:
            raise ParameterError(f"{where}: sd {raw!r}: expected a percentage like '5 %'") from None
    elif text:
        if isinstance(value, np.ndarray):
            raise ParameterError(f"{where}: sd {raw!r}: a list's sd is a percentage ('5 %')")
        absolute, _, _ = _convert(text, si_unit, None, f"{where}: sd")
        sd = abs(float(absolute)) / abs(float(value)) if float(value) != 0 else math.inf
    else:
        raise ParameterError(f"{where}: sd: expected '5 %', a quantity or 0, found {raw!r}")
    if not (math.isfinite(sd) and sd >= 0):
        raise ParameterError(f"{where}: sd {raw!r}: expected a finite, non-negative spread")
    if sd == 0 and basis not in ("", "exact", "measured"):
        raise ParameterError(f"{where}: sd 0 with sd_basis {basis!r}: a zero spread is exact")
    return sd, basis or ("exact" if sd == 0 else "assumed")


def _with_base(base: ParameterSet, params: dict[str, Parameter]) -> ParameterSet:
    return ParameterSet(params, base.meta, base.origin)


def _split_index(raw_key: str, origin: str) -> tuple[str, int | None]:
    match = re.fullmatch(r"\s*([A-Za-z0-9_.]+)\s*(?:\[\s*(\d+)\s*\])?\s*", raw_key)
    if not match:
        raise ParameterError(
            f"{origin}: {raw_key!r} is not a parameter key (like damper.main_stiffness)"
        )
    return match.group(1), (int(match.group(2)) if match.group(2) else None)


def _parse_cli_value(raw: str) -> Any:
    """A command-line value: a quantity string, a plain number, or a TOML list ``[1, 2]``."""
    raw = raw.strip().strip('"').strip("'") if not raw.startswith("[") else raw
    if raw.startswith("["):
        try:
            return tomllib.loads(f"v = {raw}")["v"]
        except tomllib.TOMLDecodeError as exc:
            raise ParameterError(f"malformed list {raw!r}: {exc}") from None
    try:
        return float(raw)
    except ValueError:
        return raw


def available_presets() -> list[str]:
    files = resources.files(PRESET_PACKAGE)
    return sorted(
        f.name[: -len(".toml")]
        for f in files.iterdir()
        if f.name.endswith(".toml") and not f.name.endswith(".network.toml")
    )


def load_mass_kg(params: ParameterSet, load: str | float) -> float:
    """Vehicle mass for a load case name (``empty``/``full``), a number of kg or a quantity."""
    if isinstance(load, int | float):
        mass = float(load)
    else:
        text = str(load).strip()
        if text.lower() in ("empty", "full"):
            return float(params.value(f"vehicle.{text.lower()}_mass"))
        try:
            mass = float(text)
        except ValueError:
            try:
                mass, _ = quantity_to_si(text, "kg")
            except UnitError as exc:
                raise ParameterError(_load_message(text, exc)) from None
    if not math.isfinite(mass) or mass <= 0:
        raise ParameterError(f"--load {load!r}: expected a positive vehicle mass in kg")
    return mass


def _load_message(text: str, exc: Exception) -> str:
    """Why ``text`` is not a load: a word like ``fulll`` gets a suggestion, a number with a unit
    of another kind the unit's reason."""
    import difflib

    base = f"--load {text!r}: expected 'empty', 'full' or a mass such as 30000 (kg) or '30 t'"
    if not any(c.isdigit() for c in text):
        close = difflib.get_close_matches(text.lower(), ["empty", "full"], n=1)
        return base + (f"; did you mean {close[0]!r}?" if close else "")
    return f"{base} ({exc})"


def load_parameters(
    preset: str | None = None,
    params_file: str | Path | None = None,
    overrides: Iterable[str] = (),
    load: str | float | None = None,
) -> ParameterSet:
    """The parameter set a command works with.

    ``params_file`` is either a complete base set (it has ``[meta] base = false`` or defines
    ``meta.name``) or an override layered over ``preset`` (default ``heavy_truck_6x4``): a file
    whose ``[meta]`` has ``base = "<preset>"`` or no meta at all is layered.
    """
    if params_file is not None:
        path = Path(params_file)
        data = _read_toml(path)
        meta = data.get("meta", {})
        base_name = meta.get("base", preset or DEFAULT_PRESET)
        if meta.get("name") and "base" not in meta:
            params = ParameterSet._from_tree(data, str(path))
        else:
            params = ParameterSet.preset(str(base_name)).layered(path)
    else:
        params = ParameterSet.preset(preset or DEFAULT_PRESET)
    params = params.with_overrides(overrides)
    return params.with_load(load)
