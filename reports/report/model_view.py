"""The model side of the report: parameter sets before and after calibration, modes, Campbell.

The parameter set the campaign started from is ``parameters/preset.toml`` when present, else the
shipped preset; the calibrated one is ``calibration/parameters.toml`` (else the estimates of
``calibration.json`` applied to the initial set). Modal results use the calibrated set when there
is one.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from torsion.display import number as display_number

from .results import CampaignResults, number


@dataclass
class ParameterSets:
    initial: Any  # model.params.ParameterSet
    calibrated: Any | None
    initial_origin: str
    calibrated_origin: str | None
    warnings: list[str] = field(default_factory=list)

    @property
    def model(self):
        """The set the model figures use: the calibrated one when there is one."""
        return self.calibrated if self.calibrated is not None else self.initial


def load_parameter_sets(results: CampaignResults, preset: str | None = None) -> ParameterSets:
    from torsion.model.params import load_parameters

    warnings: list[str] = []
    initial = None
    origin = f"shipped preset {preset or 'heavy_truck_6x4'}"
    if results.initial_parameters is not None:
        try:
            initial = load_parameters(preset, results.initial_parameters)
            origin = str(results.initial_parameters)
        except ValueError as exc:
            warnings.append(f"initial parameter set not read, the shipped preset is used: {exc}")
    if initial is None:
        initial = load_parameters(preset)
    calibrated = None
    calibrated_origin = None
    if results.calibrated_parameters is not None:
        try:
            # loaded as '--params' loads it, so the report's model is the one commands use
            calibrated = load_parameters(preset, results.calibrated_parameters)
            calibrated_origin = str(results.calibrated_parameters)
        except ValueError as exc:
            warnings.append(f"calibrated parameter set not read: {exc}")
    if calibrated is None and results.calibration:
        values = {}
        for key, entry in (results.calibration.get("parameters") or {}).items():
            if isinstance(entry, dict) and math.isfinite(number(entry.get("value"))):
                unit = entry.get("unit") or ""
                values[str(key)] = f"{number(entry['value'])!r} {unit}".strip()
        if values:
            try:
                calibrated = initial.with_values(values, "calibration.json estimates")
                calibrated_origin = f"{results.calibration_dir / 'calibration.json'} (estimates)"
            except ValueError as exc:
                warnings.append(f"calibration.json estimates not applied: {exc}")
    return ParameterSets(initial, calibrated, origin, calibrated_origin, warnings)


def _display(value: Any, unit: str = "") -> str:
    """A parameter value to 4 significant digits (:mod:`torsion.display`), frequencies to
    0.01 Hz and speeds to 1 rpm (what they mean)."""
    if isinstance(value, list):
        return ", ".join(_display(v, unit) for v in value)
    if isinstance(value, float):
        if unit == "Hz":
            return f"{value:.2f}"
        if unit == "rpm":
            return f"{value:.0f}"
        if not unit and value.is_integer() and abs(value) < 1e6:
            return str(int(value))  # a count (cylinders, a firing order), not 6.000
        return display_number(value)
    return str(value)


def parameter_rows(sets: ParameterSets) -> list[dict[str, Any]]:
    """Every parameter: value before and after calibration (in its unit), changed or not."""
    before = {r["key"]: r for r in sets.initial.rows()}
    after = {r["key"]: r for r in (sets.calibrated or sets.initial).rows()}
    changed = set(sets.calibrated.differences(sets.initial)) if sets.calibrated else set()
    rows = []
    for key in list(before) + [k for k in after if k not in before]:
        b, a = before.get(key), after.get(key)
        ref = a or b
        change = math.nan
        if b and a and isinstance(b["si_value"], float) and isinstance(a["si_value"], float):
            if b["si_value"] != 0:
                change = 100.0 * (a["si_value"] - b["si_value"]) / abs(b["si_value"])
        after_value, after_unit = (a["value"], a["unit"]) if a else ("", "")
        if a and b and a["unit"] != b["unit"] and a["si_unit"] == b["si_unit"]:
            # after in the unit of before, so that the two read side by side
            p = replace(sets.calibrated.parameter(key), unit=b["unit"])
            after_value, after_unit = p.display_value(), b["unit"]
        rows.append(
            {
                "key": key,
                "before": _display(b["value"], b["unit"]) if b else "",
                "before_unit": b["unit"] if b else "",
                "after": _display(after_value, after_unit) if a else "",
                "after_unit": after_unit,
                "changed": key in changed,
                "change_pct": change,
                "meaning": ref["meaning"],
                "note": (ref["assumption"] and f"assumed: {ref['assumption']}") or ref["source"],
            }
        )
    return rows


class ModelCache:
    """Modal results of the model set per gear, load and operating point (computed once)."""

    def __init__(self, params):
        self.params = params
        self._trains: dict[str | None, Any] = {}
        self._modes: dict[tuple, Any] = {}

    def train(self, load: str | None):
        from torsion.model.powertrain import Powertrain

        if load not in self._trains:
            self._trains[load] = Powertrain(self.params.with_load(load))
        return self._trains[load]

    def modes(self, gear: int, load: str | None, rpm: float = 1000.0, throttle: float = 1.0):
        from torsion.vocabulary import RAD_S_PER_RPM

        key = (gear, load, round(rpm, 1), throttle)
        if key not in self._modes:
            train = self.train(load)
            self._modes[key] = train.modes(
                gear, train.operating_point(rpm * RAD_S_PER_RPM, throttle)
            )
        return self._modes[key]

    def natural_frequencies(
        self, gear: int | None, load: str | None, rpm: float, throttle: float
    ) -> tuple[dict[str, float], str | None]:
        """Shuffle and clutch-mode frequency [Hz] of a case; a warning text when impossible."""
        if gear is None:
            return {}, "gear unknown: no model frequencies"
        try:
            modal = self.modes(gear, load, rpm if math.isfinite(rpm) else 1000.0, throttle)
        except ValueError as exc:
            return {}, f"gear {gear}, load {load}: no model frequencies: {exc}"
        return {
            "shuffle": modal.frequency_of("shuffle"),
            "clutch": modal.frequency_of("clutch"),
        }, None


def mode_rows(modal) -> list[dict[str, Any]]:
    """The modal table's rows, from the modes as :meth:`ModalResult.to_dict` gives them (damping
    and the dominant spring's share in %)."""
    return [
        {
            "index": m["index"],
            "frequency_hz": m["frequency_hz"],
            "kind": m["kind"],
            "damping_pct": 100.0 * m["damping_ratio"],
            "dominant": m["dominant_spring"],
            "share_pct": 100.0 * m["dominant_share"],
        }
        for m in modal.to_dict()["modes"]
    ]


def crossing_rows(result, max_frequency_hz: float = 400.0) -> list[dict[str, Any]]:
    return [
        {
            "order": c["order_label"],
            "mode": c["mode"],
            "kind": c["kind"],
            "rpm": float(c["rpm"]),
            "frequency_hz": float(c["frequency_hz"]),
        }
        for c in result.crossings
        if c["frequency_hz"] <= max_frequency_hz and c["kind"] != "rigid"
    ]


def focus_gear(gears: list[int | None]) -> int:
    """The gear of the modal section: 10 (the study's) when analysed, else the most common."""
    known = [g for g in gears if g is not None]
    if not known or 10 in known:
        return 10
    values, counts = np.unique(known, return_counts=True)
    return int(values[int(np.argmax(counts))])
