"""The calibration section's view (issue 27): what an engineer reads, not ``calibration.json``.

- the fit's verdict in words (χ²/dof against its limit, parameters at a bound, misfits);
- the parameter table: start, calibrated ± σ with its measurement and model parts, the 95 %
  interval, the change, the unit, and the truth where the campaign has one (``truth.toml`` beside
  the manifest, as the simulated sample campaign has);
- the targets per case: measured ± σ, before and after, the residuals in σ;
- the correlation matrix and the residuals in σ as figures (:mod:`.figures`), the
  identifiability table, the posterior (:func:`.views.honesty_view`).

Every number goes through :mod:`torsion.display` (4 significant digits, the display unit); no
key of the JSON file and no optimiser message is shown. The view tolerates damaged and partial
files: what it cannot read is left out (the report's warnings say why).
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from torsion.display import change, number, with_sd

from .results import CampaignResults
from .results import number as as_float

METHOD_NAMES = {
    "lsq": "least squares",
    "de": "differential evolution",
    "anneal": "simulated annealing",
    "pso": "particle swarm",
    "ga": "a genetic algorithm",
    "sa": "simulated annealing",
}
FIDELITY_NAMES = {
    "modal": "the linear model's modes",
    "response": "the linear forced response",
    "corrected": "the linear model corrected by like-for-like nonlinear runs",
    "nonlinear": "the nonlinear model",
}
QUANTITY_WORDS = {"critical_speed": "critical speed"}


def _dict(value: Any) -> dict:
    return value if isinstance(value, dict) else {}


def verdict(chi2: float, limit: float, at_bound: list[str], misfits: int) -> tuple[bool, str]:
    """(trusted, the verdict in words)."""
    parts = []
    if not math.isfinite(chi2):
        good, text = True, "No χ²/dof (no target with a sigma)"
    elif chi2 <= limit:
        good = True
        text = (
            f"The fit is good: χ²/dof {number(chi2, 3)}, within its limit of {limit:g}; the "
            "residuals are within the targets' uncertainties"
        )
    else:
        good = False
        text = (
            f"The model does not explain the targets: χ²/dof {number(chi2, 3)}, above its limit "
            f"of {limit:g}"
        )
    if at_bound:
        good = False
        parts.append(
            f"{', '.join(at_bound)} ended at a bound (the bound, not the data, decided "
            f"{'it' if len(at_bound) == 1 else 'them'})"
        )
    if misfits:
        good = False
        parts.append(f"{misfits} misfit warning{'s' if misfits != 1 else ''} below")
    return good, text + ("; " + "; ".join(parts) if parts else "") + "."


def _truth_set(results: CampaignResults):
    """The hidden truth of a simulated campaign (``truth.toml`` beside its manifest), if any."""
    manifest = (results.summary or {}).get("manifest")
    if not manifest:
        return None
    path = Path(str(manifest)).parent / "truth.toml"
    if not path.is_file():
        return None
    try:
        from torsion.model.params import load_parameters

        return load_parameters(params_file=path)
    except (OSError, ValueError):
        return None


def _truth(truth, initial, name: str, entry: dict, scale: float) -> float:
    """The true value of a free parameter in its display unit (a factor: the truth over the
    start of the first key it scales)."""
    if truth is None:
        return math.nan
    try:
        keys = entry.get("keys") or [name]
        if entry.get("kind") in ("scale", "factor"):
            return float(truth.value(keys[0])) / float(initial.value(keys[0]))
        return scale * float(truth.value(keys[0]))
    except (KeyError, ValueError, TypeError, ZeroDivisionError):
        return math.nan


def parameter_row(name: str, entry: Any, truth=None, initial=None) -> dict[str, Any]:
    """One free parameter, formatted: start, calibrated ± σ, its parts, interval, change, truth."""
    entry = entry if isinstance(entry, dict) else {"value": entry}
    shown = _dict(entry.get("display")) or entry
    value, start, sd = (as_float(shown.get(k)) for k in ("value", "initial", "stderr"))
    si = as_float(entry.get("value"))
    scale = value / si if math.isfinite(value) and si else 1.0
    unit = str(shown.get("unit") or entry.get("unit") or "")
    bounds = next(
        (b for b in (shown.get("bounds"), entry.get("bounds")) if isinstance(b, list)), []
    )
    at_bound = entry.get("at_bound")
    if not isinstance(at_bound, bool):
        at_bound = any(
            math.isfinite(value) and math.isclose(value, as_float(b), rel_tol=1e-6) for b in bounds
        )
    true = _truth(truth, initial, name, entry, scale)
    measurement, model = (as_float(shown.get(k)) for k in ("stderr_measurement", "stderr_model"))
    return {
        "name": name,
        "meaning": str(entry.get("meaning") or ""),
        "unit": unit,
        "start": number(start),
        "calibrated": with_sd(value, sd),
        "parts": (
            f"{number(measurement, 3)} / {number(model, 3)}"
            if math.isfinite(measurement) and math.isfinite(model)
            else ""
        ),
        "interval": (
            f"{number(value - 1.96 * sd)} – {number(value + 1.96 * sd)}"
            if math.isfinite(sd) and math.isfinite(value)
            else "undetermined"
        ),
        "bounds": " – ".join(number(b) for b in bounds[:2]) if len(bounds) >= 2 else "",
        "change": change(value, start),
        "truth": number(true) if math.isfinite(true) else "",
        "off_sigma": (
            f"{(value - true) / sd:+.1f} σ"
            if math.isfinite(true) and math.isfinite(sd) and sd > 0
            else ""
        ),
        "at_bound": bool(at_bound),
        "value": value,
        "stderr": sd,
        "initial": start,
    }


def _target(c: dict) -> str:
    quantity = str(c.get("quantity") or "")
    mode, location, order = c.get("mode"), c.get("location"), as_float(c.get("order"))
    if quantity == "frequency" or (not quantity and mode):
        return f"{mode or 'clutch'} frequency"
    if quantity == "damping":
        return f"{mode} damping ratio"
    if quantity == "amplitude":
        at = f" at {str(location).replace('_', ' ')}" if location else ""
        return f"order {order:g} peak{at}" if math.isfinite(order) else f"peak{at}"
    words = QUANTITY_WORDS.get(quantity, quantity.replace("_", " "))
    return f"order {order:g} {words}" if math.isfinite(order) else words


def _value(c: dict, what: str) -> tuple[float, str]:
    unit = str(c.get("unit") or "")
    for suffix, suffix_unit in (("_hz", "Hz"), ("_rpm", "rpm"), ("_ratio", "1"), ("", unit)):
        if f"{what}{suffix}" in c:
            unit = unit or suffix_unit
            return as_float(c.get(f"{what}{suffix}")), "" if unit == "1" else unit
    return math.nan, "" if unit == "1" else unit


def case_row(c: dict) -> dict[str, Any]:
    """One target of one case, formatted: measured ± σ, before, after, residuals in σ."""
    target, unit = _value(c, "target")
    sigma, _ = _value(c, "sigma")
    before, _ = _value(c, "before")
    after, _ = _value(c, "after")
    z_before, z_after = as_float(c.get("residual_before")), as_float(c.get("residual_after"))
    if not math.isfinite(z_after) and math.isfinite(sigma) and sigma > 0:
        z_before, z_after = (before - target) / sigma, (after - target) / sigma

    def shown(x: float) -> str:
        return f"{number(x)} {unit}".strip() if math.isfinite(x) else "–"

    case = str(c.get("case") or "")
    if not case:
        gear = c.get("gear")
        case = ", ".join(str(x) for x in (f"gear {gear}" if gear else "", c.get("load")) if x)
    return {
        "case": case,
        "target": _target(c),
        "measured": with_sd(target, sigma, unit) if math.isfinite(target) else "–",
        "before": shown(before),
        "after": shown(after),
        "before_sigma": f"{z_before:+.2f}" if math.isfinite(z_before) else "–",
        "after_sigma": f"{z_after:+.2f}" if math.isfinite(z_after) else "–",
        "z_before": z_before,
        "z_after": z_after,
        "after_pct": 100 * (after / target - 1) if math.isfinite(after) and target else math.nan,
        "before_pct": 100 * (before / target - 1) if math.isfinite(before) and target else math.nan,
        "beyond": math.isfinite(z_after) and abs(z_after) > 3.0,
        "derived": bool(c.get("derived")),
    }


def correlation(calib: dict) -> tuple[list[str], list[list[float]]]:
    """The free parameters' correlation matrix (names, rows), empty when absent or damaged."""
    item = _dict(calib.get("correlation"))
    names = [str(n) for n in item.get("parameters") or []]
    matrix = item.get("matrix") or []
    try:
        rows = [[float(x) for x in row] for row in matrix]
    except (TypeError, ValueError):
        return [], []
    if len(rows) != len(names) or any(len(r) != len(names) for r in rows) or len(names) < 2:
        return [], []
    return names, rows


def facts(calib: dict, cases: list[dict]) -> list[tuple[str, str]]:
    """How the fit was made, in words."""
    method = str(calib.get("method") or "")
    fidelity = str(calib.get("fidelity") or "")
    targets = _dict(calib.get("targets"))
    counted = [c for c in cases if not c["derived"]]
    rows = [
        ("fitted by", METHOD_NAMES.get(method, method)),
        ("predictions from", FIDELITY_NAMES.get(fidelity, fidelity)),
        (
            "targets",
            f"{len(counted)} in {len({c['case'] for c in counted})} cases"
            + (f" ({len(targets.get('unused') or [])} left out)" if targets.get("unused") else "")
            if counted
            else "",
        ),
        ("cost (χ², sigma-weighted)", ""),
        ("model evaluations", str(calib.get("evaluations") or "")),
    ]
    elapsed = as_float(calib.get("elapsed_s"))
    if math.isfinite(elapsed):
        rows.append(("time", f"{number(elapsed, 3)} s"))
    before, after = as_float(calib.get("cost_before")), as_float(calib.get("cost"))
    if math.isfinite(after):
        start = f"{number(before)} → " if math.isfinite(before) else ""
        rows[3] = (rows[3][0], start + number(after))
    return [(k, v) for k, v in rows if v]


def calibration_design(results: CampaignResults, initial=None) -> dict[str, Any]:
    """The designed parts of the calibration section (parameters, cases, verdict, facts,
    correlation); ``initial``: the start parameter set (for a factor's truth)."""
    calib = results.calibration or {}
    truth = _truth_set(results)
    if initial is None and truth is not None:
        from torsion.model.params import load_parameters

        initial = load_parameters()
    parameters = [
        parameter_row(str(k), e, truth, initial)
        for k, e in _dict(calib.get("parameters")).items()
        if not (isinstance(e, dict) and e.get("derived_from"))
    ]
    raw = calib.get("cases")
    if not isinstance(raw, list) or not raw:
        raw = results.calibration_cases
    cases = [case_row(c) for c in raw if isinstance(c, dict)]
    quality = _dict(calib.get("quality"))
    chi2 = as_float(quality.get("chi2_per_dof", calib.get("chi2_per_dof")))
    limit = as_float(quality.get("limit", 3.0))
    limit = limit if math.isfinite(limit) else 3.0
    at_bound = [p["name"] for p in parameters if p["at_bound"]]
    misfit = calib.get("misfit") if isinstance(calib.get("misfit"), list) else []
    trusted, words = verdict(chi2, limit, at_bound, len(misfit))
    if quality.get("warning") and trusted:
        trusted, words = False, words + f" {quality['warning']}"
    names, matrix = correlation(calib)
    return {
        "parameters": parameters,
        "cases": cases,
        "verdict": words,
        "trusted": trusted,
        "chi2_per_dof": chi2,
        "facts": facts(calib, cases),
        "has_truth": any(p["truth"] for p in parameters),
        "has_parts": any(p["parts"] for p in parameters),
        "correlation_names": names,
        "correlation": matrix,
    }
