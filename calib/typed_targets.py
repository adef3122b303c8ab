"""Targets typed in a TOML file (``torsion calibrate --targets FILE.toml``; the layout is in
:mod:`calib.targets`' docstring and docs/calibration.md): cases with their conditions, one
observation per measured quantity, each sigma the measurement's plus the model floor."""

from __future__ import annotations

import difflib
import math
import re
from dataclasses import replace
from pathlib import Path

from torsion.vocabulary import PLACES

from .errors import TargetError
from .target_types import (
    DEFAULT_LINEARIZATION_RPM,
    DEFAULT_ORDER,
    MODES,
    SHUFFLE_SIGMA_HZ,
    TRACKING_RPM_STEP,
    Case,
    Observation,
    TargetSet,
    amplitude_sigma,
    case_name,
    frequency_resolution_hz,
    parse_throttle,
)

TARGET_FIELDS = {
    "gear",
    "load",
    "load_kg",
    "mode",
    "frequency_hz",
    "sigma_hz",
    "throttle",
    "location",
    "order",
    "peak_amplitude_rpm",
    "sigma_amplitude_rpm",
    "critical_rpm",
    "sigma_rpm",
    "clutch_relative_rms_rpm",
    "sigma_rms_rpm",
    "rpm",
    "start_rpm",
    "end_rpm",
    "ramp_s",
    "name",
}


def _number(entry: dict, key: str, where: str, positive: bool = True) -> float | None:
    if key not in entry:
        return None
    raw = entry[key]
    if isinstance(raw, bool) or not isinstance(raw, int | float):
        raise TargetError(f"{where}: field {key!r}: expected a number, found {raw!r}")
    value = float(raw)
    if not math.isfinite(value) or (positive and value <= 0):
        raise TargetError(f"{where}: field {key!r}: expected a positive number, found {raw!r}")
    return value


def read_targets_toml(path: str | Path, params) -> TargetSet:
    """Read a targets TOML (module doc) against ``params`` (for gears and load masses)."""

    from torsion.fileio import read_toml

    path = Path(path)
    data = read_toml(path, TargetError, "targets file")
    unknown_top = set(data) - {"target"}
    if unknown_top:
        raise TargetError(
            f"{path}: unknown table(s) {sorted(unknown_top)}; expected [[target]] entries"
        )
    entries = data.get("target")
    if not isinstance(entries, list) or not entries:
        raise TargetError(f"{path}: no [[target]] entries")
    cases: dict[str, Case] = {}
    observations: list[Observation] = []
    for n, entry in enumerate(entries, start=1):
        case, common = _entry_case(entry, n, path, params, cases)
        observations += _entry_observations(entry, n, path, case, common)
    return TargetSet(list(cases.values()), [_with_floor(o) for o in observations], str(path))


def _entry_case(entry, n: int, path: Path, params, cases: dict) -> tuple[Case, dict]:
    """The case of target ``#n``, checked (fields, gear, load, throttle, mode, name), merged
    with a case of the same name; and the entry's common fields (``where``, ``mode``, ``order``)."""
    from torsion.model.errors import ParameterError
    from torsion.model.params import load_mass_kg

    where = f"{path}: target #{n}"
    if not isinstance(entry, dict):
        raise TargetError(f"{where}: expected a table of fields")
    unknown = set(entry) - TARGET_FIELDS
    if unknown:
        hints = []
        for u in sorted(unknown):
            close = difflib.get_close_matches(u, TARGET_FIELDS, n=1)
            hints.append(f"{u!r}" + (f" (did you mean {close[0]!r}?)" if close else ""))
        raise TargetError(
            f"{where}: unknown field(s) {', '.join(hints)}; allowed: "
            f"{', '.join(sorted(TARGET_FIELDS))}"
        )
    if "gear" not in entry:
        raise TargetError(f"{where}: field 'gear' is missing")
    gear = entry["gear"]
    if isinstance(gear, bool) or not isinstance(gear, int):
        raise TargetError(f"{where}: field 'gear': expected a whole number, found {gear!r}")
    if not 1 <= gear <= params.gear_count:
        raise TargetError(
            f"{where}: field 'gear': {gear} is out of range (gears 1-{params.gear_count})"
        )
    if ("load" in entry) == ("load_kg" in entry):
        raise TargetError(
            f"{where}: give exactly one of 'load' (\"empty\", \"full\" or a mass) and 'load_kg'"
        )
    if "load_kg" in entry:
        load_kg = _number(entry, "load_kg", where)
        load = f"{load_kg:.0f} kg"
    else:
        load = entry["load"]
        if not isinstance(load, str | int | float) or isinstance(load, bool):
            raise TargetError(f"{where}: field 'load': expected text like \"full\"")
        load = str(load)
        try:
            load_kg = load_mass_kg(params, load)
        except ParameterError as exc:
            raise TargetError(f"{where}: field 'load': {exc}") from None
    throttle = parse_throttle(entry.get("throttle", "wot"), where)
    mode = entry.get("mode")
    if mode is not None and mode not in MODES:
        raise TargetError(f"{where}: field 'mode': expected 'clutch' or 'shuffle', found {mode!r}")
    order = _number(entry, "order", where) or DEFAULT_ORDER
    rpm = _number(entry, "rpm", where) or DEFAULT_LINEARIZATION_RPM
    start_rpm = _number(entry, "start_rpm", where) or 650.0
    end_rpm = _number(entry, "end_rpm", where) or 0.0
    ramp_s = _number(entry, "ramp_s", where) or 0.0  # 0: the default pedal ramp
    name = case_name(gear, load, load_kg, throttle)
    if "name" in entry:
        name = str(entry["name"])
        if not re.fullmatch(r"[A-Za-z0-9_.-]+", name):
            raise TargetError(f"{where}: field 'name' {name!r}: use letters, digits, _ . -")
    case = Case(name, gear, load, load_kg, throttle, rpm, start_rpm, end_rpm, ramp_s=ramp_s)
    if name in cases and cases[name] != case:
        old = cases[name]
        if (old.gear, round(old.load_kg), old.throttle) != (gear, round(load_kg), throttle):
            raise TargetError(f"{where}: case name {name!r} is used for another case")
        case = replace(old, rpm=old.rpm, end_rpm=max(old.end_rpm, end_rpm))
    cases[name] = case
    return case, {"where": where, "mode": mode, "order": order}


def _entry_observations(entry, n: int, path: Path, case: Case, common: dict) -> list:
    """The observations of target ``#n``: one per measured quantity (a clutch critical speed
    given with its frequency is the same measurement: derived)."""
    where, mode, order = common["where"], common["mode"], common["order"]
    name = case.name
    observations: list[Observation] = []
    found = 0
    source = f"{path.name} target #{n}"
    frequency = _number(entry, "frequency_hz", where)
    if frequency is not None:
        if mode is None:
            raise TargetError(
                f"{where}: field 'mode' is missing: say which mode frequency_hz is "
                "('clutch' or 'shuffle')"
            )
        default = SHUFFLE_SIGMA_HZ if mode == "shuffle" else frequency_resolution_hz(order)
        sigma = _number(entry, "sigma_hz", where) or default
        observations.append(
            Observation(name, "frequency", frequency, sigma, mode, order=order, source=source)
        )
        found += 1
    elif "sigma_hz" in entry:
        raise TargetError(f"{where}: 'sigma_hz' given without 'frequency_hz'")
    critical = _number(entry, "critical_rpm", where)
    if critical is not None:
        sigma = _number(entry, "sigma_rpm", where) or TRACKING_RPM_STEP
        # with the clutch frequency of the same resonance it is the same measurement
        # (60 f / order): shown after the fit, not counted a second time
        derived = frequency is not None and mode == "clutch"
        observations.append(
            Observation(
                name,
                "critical_speed",
                critical,
                sigma,
                "clutch",
                order=order,
                source=source,
                derived=derived,
            )
        )
        found += 1
    amplitude = _number(entry, "peak_amplitude_rpm", where)
    if amplitude is not None:
        location = entry.get("location")
        if location is None:
            raise TargetError(
                f"{where}: 'peak_amplitude_rpm' needs 'location' (one of {', '.join(PLACES)})"
            )
        if location not in PLACES:
            raise TargetError(
                f"{where}: field 'location' {location!r}: expected one of {', '.join(PLACES)}"
            )
        sigma = _number(entry, "sigma_amplitude_rpm", where) or amplitude_sigma(amplitude)
        observations.append(
            Observation(name, "amplitude", amplitude, sigma, "clutch", location, order, source)
        )
        found += 1
    elif "location" in entry:
        raise TargetError(f"{where}: 'location' given without 'peak_amplitude_rpm'")
    rms = _number(entry, "clutch_relative_rms_rpm", where)
    if rms is not None:
        sigma = _number(entry, "sigma_rms_rpm", where) or amplitude_sigma(rms)
        observations.append(Observation(name, "clutch_rms", rms, sigma, "", source=source))
        found += 1
    if not found:
        raise TargetError(
            f"{where}: no target value; give frequency_hz (with mode), critical_rpm, "
            "peak_amplitude_rpm (with location) or clutch_relative_rms_rpm"
        )
    return observations


def _with_floor(o: Observation) -> Observation:
    """A typed target's sigma (the measurement's, as given or by default) with the model floor
    added in quadrature (calib.measurement)."""
    from .measurement import combine, model_floor

    sigma, parts = combine(
        {"measurement": o.sigma, "model floor": model_floor(o.quantity, o.mode, o.value)}
    )
    return replace(o, sigma=sigma, sigma_parts=parts)


# ---- targets from tracked runs ----------------------------------------------------------------
