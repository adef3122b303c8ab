"""Free parameters of a calibration: which keys move, within which bounds, with which prior.

A free parameter is named on the command line (``--free``) as

- a parameter key, ``damper.main_stiffness`` — fitted as a value in its SI unit;
- one gear of a per-gear key, ``gearbox.input_inertia[10]``;
- a common scale of several keys, ``KEY+KEY+…`` — one factor multiplies them all (their ratios
  stay as in the parameter set); a list alone is fitted that way too: a per-gear key (one factor
  on every gear's value) or a curve, ``engine.full_load_torque`` (the engine's torque scale);
- the alias ``halfshafts``: the common scale of the four half-shaft stiffnesses (k10, k11, k14,
  k15). The shuffle and the clutch mode see the rear and middle half-shafts alike (reconstruction
  3.2: log-sensitivities 0.111 / 0.120 on the shuffle, 0.025 / 0.022 on the clutch mode), so
  frequencies can tell their sum, not their split.

Bounds (``--bounds NAME=LO:HI [UNIT]``): ``damper.main_stiffness=250:450 Nm/deg``; without a unit
in the unit the parameter set writes the value in (``torsion params`` shows it); a scale as plain
factors (``halfshafts=0.7:1.4``); relative to the initial value with percentages
(``tyre.relaxation_length=-30%:+30%``). Default: half to twice the initial value (a positive
value), the initial value ± its magnitude otherwise.

Priors (``--prior NAME=MEAN±SD [UNIT]``, ``+-`` also accepted, SD may be a percentage of the
mean): a Gaussian prior enters the objective as one more residual (value − mean) / SD, which
regularises a parameter the targets tell little about.
"""

from __future__ import annotations

import math
import re
from dataclasses import dataclass, replace

import numpy as np

from .errors import CalibrationError

HALFSHAFT_KEYS = (
    "rear_axle.left_halfshaft_stiffness",
    "rear_axle.right_halfshaft_stiffness",
    "middle_axle.left_halfshaft_stiffness",
    "middle_axle.right_halfshaft_stiffness",
)
ALIASES = {"halfshafts": HALFSHAFT_KEYS}

# The default free set, after the study's modal-energy analysis
# (section "Modal energy analysis"; reconstruction 3.2): the clutch mode is the clutch damper's
# (> 88 % of its strain energy), the shuffle the half-shafts' and tyres' (log-sensitivities 0.23
# each); amplitudes are set by the damper's damping (the lumped viscous damping is the preset's
# declared calibration parameter).
DEFAULT_FOR = {
    "clutch": ("damper.main_stiffness",),
    "shuffle": ("halfshafts", "tyre.relaxation_length"),
    "amplitude": ("damper.main_stiffness", "damper.viscous_damping"),
}
# the order in which the default set is listed (which of them a case's targets determine is
# decided by calib.objective.identifiable, best-seen first)
DEFAULT_ORDER = (
    "damper.main_stiffness",
    "halfshafts",
    "tyre.relaxation_length",
    "damper.viscous_damping",
)

_NUMBER = r"[-+]?(?:\d+\.?\d*|\.\d+)(?:[eE][-+]?\d+)?"
_BOUNDS = re.compile(
    rf"^\s*(?P<lo>{_NUMBER})\s*(?P<lopct>%)?\s*:\s*(?P<hi>{_NUMBER})\s*(?P<hipct>%)?\s*(?P<unit>.*?)\s*$"
)
_PRIOR = re.compile(
    rf"^\s*(?P<mean>{_NUMBER})\s*(?:±|\+-|\+/-)\s*(?P<sd>{_NUMBER})\s*(?P<pct>%)?\s*(?P<unit>.*?)\s*$"
)


@dataclass(frozen=True)
class FreeParameter:
    """One free parameter. ``kind`` is ``value`` (SI value of ``keys[0]``, or of its gear
    ``index``) or ``scale`` (a factor on the initial values of ``keys``). Bounds and prior in
    the same terms (SI, or a factor)."""

    name: str
    keys: tuple[str, ...]
    kind: str
    initial: float
    si_unit: str
    unit: str  # display unit: the parameter set's written unit, or "" for a scale
    lower: float
    upper: float
    index: int | None = None
    prior: tuple[float, float] | None = None
    meaning: str = ""

    @property
    def reference(self) -> float:
        """Normalisation of the optimiser's coordinate (z = value / reference)."""
        return abs(self.initial) if self.initial != 0 else 1.0

    def to_display(self, value: float) -> float:
        """An SI value (or factor) in the display unit."""
        if self.kind == "scale" or not self.unit:
            return value
        from torsion.model.units import to_si

        return value / to_si(1.0, self.unit, self.si_unit)

    def describe(self) -> str:
        if self.kind == "scale":
            return f"{self.name} (common factor on {', '.join(self.keys)})"
        return self.name


def pretty_unit(si_unit: str) -> str:
    """``N*m/rad`` -> ``Nm/rad`` (the way the issue and the engineers write it)."""
    return si_unit.replace("N*m", "Nm").replace("*", " ")


def _value_parameter(params, name: str, key: str, index: int | None) -> FreeParameter:
    p = params.parameter(key)
    if index is not None:
        if p.per != "gear":
            raise CalibrationError(f"--free {name}: {key} is not a per-gear value; drop [{index}]")
        params.gear_index(index)
        initial = float(p.value[index - 1])
    else:
        initial = float(p.value)
    lower, upper = _default_bounds(initial, p.positive)
    return FreeParameter(
        name, (key,), "value", initial, p.si_unit, p.unit, lower, upper, index, meaning=p.meaning
    )


def _scale_parameter(params, name: str, keys: tuple[str, ...]) -> FreeParameter:
    units = set()
    for key in keys:
        p = params.parameter(key)
        units.add(p.si_unit)
    meaning = "common factor on " + ", ".join(keys)
    return FreeParameter(name, keys, "scale", 1.0, "", "", 0.5, 2.0, meaning=meaning)


def _default_bounds(initial: float, positive: bool) -> tuple[float, float]:
    if initial > 0:
        return 0.5 * initial, 2.0 * initial
    if initial < 0 and not positive:
        return 2.0 * initial, 0.5 * initial
    return -1.0, 1.0


def parse_free(texts, params) -> list[FreeParameter]:
    """Free parameters from ``--free`` values (each a comma-separated list)."""
    from torsion.model.errors import ParameterError

    names: list[str] = []
    for text in texts:
        names += [n.strip() for n in str(text).split(",") if n.strip()]
    if not names:
        raise CalibrationError("--free: no parameter named")
    out: list[FreeParameter] = []
    for name in names:
        try:
            if name in ALIASES:
                keys = tuple(k for k in ALIASES[name] if k in params)
                if not keys:
                    raise CalibrationError(
                        f"--free {name}: the parameter set has none of {', '.join(ALIASES[name])}"
                    )
                out.append(_scale_parameter(params, name, keys))
            elif "+" in name:
                keys = tuple(k.strip() for k in name.split("+") if k.strip())
                if len(keys) < 2:
                    raise CalibrationError(f"--free {name!r}: a scale group needs two keys or more")
                out.append(_scale_parameter(params, name, keys))
            else:
                match = re.fullmatch(r"([A-Za-z0-9_.]+)(?:\[(\d+)\])?", name)
                if not match:
                    raise CalibrationError(
                        f"--free {name!r}: expected a parameter key (damper.main_stiffness), "
                        "KEY[GEAR], KEY+KEY or halfshafts"
                    )
                key, index = match.group(1), match.group(2)
                p = params.parameter(key)
                if isinstance(p.value, np.ndarray) and index is None:
                    # a list (per gear, or a curve such as engine.full_load_torque): one factor
                    # on every value, its shape kept
                    out.append(_scale_parameter(params, name, (key,)))
                else:
                    out.append(_value_parameter(params, name, key, int(index) if index else None))
        except ParameterError as exc:
            raise CalibrationError(f"--free {name}: {exc}") from None
    seen: set[tuple[str, int | None]] = set()
    for f in out:
        for key in f.keys:
            marker = (key, f.index)
            if marker in seen or (key, None) in seen:
                raise CalibrationError(f"--free: {key} is named twice (directly or in a group)")
            seen.add(marker)
    return out


def _find(free: list[FreeParameter], name: str, option: str, text: str) -> int:
    for i, f in enumerate(free):
        if f.name == name:
            return i
    raise CalibrationError(
        f"{option} {text!r}: {name!r} is not a free parameter (free: "
        f"{', '.join(f.name for f in free)}; add it with --free)"
    )


def _to_si(f: FreeParameter, value: float, unit: str, option: str, text: str) -> float:
    from torsion.model.units import UnitError, to_si

    if f.kind == "scale":
        if unit:
            raise CalibrationError(
                f"{option} {text!r}: {f.name} is a common factor: give plain factors, no unit"
            )
        return value
    written = unit if unit else f.unit
    try:
        return to_si(value, written, f.si_unit)
    except UnitError as exc:
        raise CalibrationError(f"{option} {text!r}: {exc}") from None


def _option_entries(free: list[FreeParameter], texts, option: str, pattern, example: str):
    """For every ``NAME=SPEC`` text of ``option``: (index of NAME in ``free``, the regex match of
    SPEC, the text); a text without ``=`` or whose SPEC does not match is an error naming the
    option, the text and an example."""
    for text in texts or ():
        if "=" not in text:
            raise CalibrationError(f"{option} {text!r}: expected NAME={example}")
        name, spec = (s.strip() for s in text.split("=", 1))
        i = _find(free, name, option, text)
        match = pattern.match(spec)
        if not match:
            raise CalibrationError(f"{option} {text!r}: expected {example}")
        yield i, match, text


def apply_bounds(free: list[FreeParameter], texts) -> list[FreeParameter]:
    out = list(free)
    example = "LO:HI [UNIT] (e.g. damper.main_stiffness=250:450 Nm/deg) or relative -20%:+20%"
    for i, match, text in _option_entries(out, texts, "--bounds", _BOUNDS, example):
        f = out[i]
        lo, hi = float(match.group("lo")), float(match.group("hi"))
        unit = match.group("unit")
        if match.group("lopct") or match.group("hipct"):
            if not (match.group("lopct") and match.group("hipct")) or unit:
                raise CalibrationError(
                    f"--bounds {text!r}: relative bounds take a percentage on both sides, no unit"
                )
            lo, hi = f.initial * (1 + lo / 100.0), f.initial * (1 + hi / 100.0)
            lo, hi = min(lo, hi), max(lo, hi)
        else:
            lo, hi = _to_si(f, lo, unit, "--bounds", text), _to_si(f, hi, unit, "--bounds", text)
        if not (math.isfinite(lo) and math.isfinite(hi) and lo < hi):
            raise CalibrationError(
                f"--bounds {text!r}: need LO < HI, found {match.group('lo')} and "
                f"{match.group('hi')}{' ' + unit if unit else ''}"
            )
        positive = f.kind == "scale" or _is_positive(f)
        if positive and lo <= 0:
            raise CalibrationError(f"--bounds {text!r}: {f.name} must stay positive (LO > 0)")
        out[i] = replace(f, lower=lo, upper=hi)
    return out


def _is_positive(f: FreeParameter) -> bool:
    from torsion.model.params import _is_positive_dimension

    return _is_positive_dimension(f.si_unit) if f.si_unit else False


def apply_priors(free: list[FreeParameter], texts) -> list[FreeParameter]:
    out = list(free)
    example = "MEAN±SD [UNIT] (or MEAN+-SD), e.g. damper.main_stiffness=379±20 Nm/deg"
    for i, match, text in _option_entries(out, texts, "--prior", _PRIOR, example):
        f = out[i]
        unit = match.group("unit")
        mean = _to_si(f, float(match.group("mean")), unit, "--prior", text)
        sd = float(match.group("sd"))
        sd = abs(mean) * sd / 100.0 if match.group("pct") else _to_si(f, sd, unit, "--prior", text)
        if not sd > 0:
            raise CalibrationError(f"--prior {text!r}: the standard deviation must be positive")
        out[i] = replace(f, prior=(mean, abs(sd)))
    return out


def default_free_names(observations, params) -> list[str]:
    """The default free set for these observations, in order of preference (module doc)."""
    wanted: set[str] = set()
    for o in observations:
        if o.quantity in ("frequency", "critical_speed"):
            wanted.update(DEFAULT_FOR["shuffle" if o.mode == "shuffle" else "clutch"])
        else:
            wanted.update(DEFAULT_FOR["amplitude"])
    names = []
    for name in DEFAULT_ORDER:
        if name not in wanted:
            continue
        keys = ALIASES.get(name, (name,))
        if any(k in params for k in keys):
            names.append(name)
    return names


def check_start(free: list[FreeParameter]) -> tuple[list[FreeParameter], list[str]]:
    """Warnings for initial values outside their bounds (the fit starts at the nearest bound)."""
    warnings = []
    for f in free:
        if not f.lower <= f.initial <= f.upper:
            warnings.append(
                f"{f.name}: initial value {f.to_display(f.initial):g} {f.unit} is outside its "
                f"bounds; the fit starts at the nearest bound"
            )
    return free, warnings


def start_vector(free: list[FreeParameter]) -> np.ndarray:
    return np.array([min(max(f.initial, f.lower), f.upper) for f in free])


def apply(params, free: list[FreeParameter], values, origin: str = "calibration"):
    """A copy of ``params`` with the free parameters at ``values`` (SI values or factors)."""
    raw: dict = {}
    for f, v in zip(free, values, strict=True):
        v = float(v)
        if f.kind == "value":
            key = f"{f.keys[0]}[{f.index}]" if f.index is not None else f.keys[0]
            raw[key] = _raw(v, f.si_unit)
        else:
            for key in f.keys:
                p = params.parameter(key)
                if isinstance(p.value, np.ndarray):
                    raw[key] = [_raw(float(x) * v, p.si_unit) for x in p.value]
                else:
                    raw[key] = _raw(float(p.value) * v, p.si_unit)
    return params.with_values(raw, origin)


def _raw(value: float, si_unit: str):
    return f"{value!r} {si_unit}" if si_unit else value


def key_values(params, free: list[FreeParameter], values) -> dict[str, dict]:
    """Every parameter key a free parameter sets: {key: {"initial", "value", "per"}} (SI)."""
    out = {}
    for f, v in zip(free, values, strict=True):
        if f.kind == "value":
            key = f"{f.keys[0]}[{f.index}]" if f.index is not None else f.keys[0]
            out[key] = {"free": f.name, "initial": f.initial, "value": float(v), "factor": None}
        else:
            for key in f.keys:
                p = params.parameter(key)
                base = p.value.tolist() if isinstance(p.value, np.ndarray) else float(p.value)
                value = [x * float(v) for x in base] if isinstance(base, list) else base * float(v)
                out[key] = {"free": f.name, "initial": base, "value": value, "factor": float(v)}
    return out
