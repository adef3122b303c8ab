"""The pure view functions of the report's sections: verdicts, resonance rows, facts, the
calibration tables, number formatting. Each takes what :mod:`.results` loaded and returns plain
data for a jinja partial (``reports/templates/sections/``); nothing here renders or writes.

Deviations follow the study's convention: (simulated − measured) / measured, in % (its
validation: +6.25 % frequency, +3.75 % amplitude at the gearbox input, 10th gear full-load WOT).
"""

from __future__ import annotations

import base64
import json
import math
import re
import struct
from typing import Any

from torsion.display import number as display_number

from .figures import FigurePNG
from .results import (
    RESONANCE_PLACE,
    CampaignResults,
    Case,
    campaign_facts,
    campaign_name,
    deviation_pct,
    number,
    places_of,
    resonance,
)


def slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_-]+", "-", text).strip("-") or "case"


def png_size(png: bytes) -> tuple[int, int]:
    """Width and height of a PNG from its IHDR chunk."""
    if png[:8] != b"\x89PNG\r\n\x1a\n":
        raise ValueError("not a PNG")
    return struct.unpack(">II", png[16:24])


def figure_view(fig: FigurePNG, prefix: str = "") -> dict[str, Any]:
    width, height = png_size(fig.png)
    return {
        "id": f"{prefix}{fig.id}",
        "title": fig.title,
        "caption": fig.caption,
        "src": "data:image/png;base64," + base64.b64encode(fig.png).decode("ascii"),
        "width": width,
        "height": height,
    }


def resonance_place(case: Case) -> str | None:
    channels = (case.measured or {}).get("channels") or {}
    if RESONANCE_PLACE in channels:
        return RESONANCE_PLACE
    best, peak = None, -math.inf
    for place in places_of(case.measured):
        amp = resonance(case.measured, place)["peak_amplitude_rpm"]
        if math.isfinite(amp) and amp > peak:
            best, peak = place, amp
    return best


def resonance_rows(case: Case) -> list[dict[str, Any]]:
    rows = []
    for place in places_of(case.measured, case.simulated):
        m = resonance(case.measured, place)
        s = resonance(case.simulated, place)
        row: dict[str, Any] = {"place": place}
        for key in ("critical_rpm", "frequency_hz", "peak_amplitude_rpm"):
            row[key] = {
                "measured": m[key],
                "simulated": s[key],
                "dev": deviation_pct(s[key], m[key]),
            }
        rows.append(row)
    return rows


def case_verdict(case: Case, freq_tol: float, amp_tol: float) -> dict[str, Any]:
    place = resonance_place(case)
    if (case.row.get("kind") or "") == "tip_in":
        # a tip-in test is not a run-up: it carries the shuffle (calibration reads it)
        return {
            "status": "incomplete",
            "text": "tip-in test: its shuffle is a calibration target; no run-up to compare",
            "place": place,
        }
    if case.measured is None:
        return {"status": "incomplete", "text": "no measured tracking", "place": place}
    if place is None:
        return {"status": "incomplete", "text": "no measured channel", "place": place}
    m = resonance(case.measured, place)
    if not math.isfinite(m["frequency_hz"]):
        return {"status": "incomplete", "text": f"no measured resonance at {place}", "place": place}
    if case.simulated is None:
        return {"status": "incomplete", "text": "measured only (no simulated run)", "place": place}
    s = resonance(case.simulated, place)
    df = deviation_pct(s["frequency_hz"], m["frequency_hz"])
    da = deviation_pct(s["peak_amplitude_rpm"], m["peak_amplitude_rpm"])
    if not (math.isfinite(df) and math.isfinite(da)):
        return {
            "status": "incomplete",
            "text": f"no simulated resonance at {place}",
            "place": place,
        }
    text = f"{place}: frequency {df:+.2f} %, amplitude {da:+.2f} %"
    ok = abs(df) <= freq_tol and abs(da) <= amp_tol
    return {
        "status": "agrees" if ok else "deviates",
        "text": text,
        "place": place,
        "frequency_dev": df,
        "amplitude_dev": da,
    }


def summary_warnings(summary: dict[str, Any] | None) -> list[str]:
    if not summary:
        return []
    out: list[str] = []
    for w in summary.get("warnings") or []:
        out.append(str(w))
    for f in summary.get("files") or []:
        for w in (f or {}).get("warnings") or []:
            out.append(str(w))
    for failure in summary.get("failures") or []:
        if isinstance(failure, dict):
            out.append(f"{failure.get('file', '?')}: not ingested: {failure.get('error', '')}")
        else:
            out.append(str(failure))
    return list(dict.fromkeys(out))  # the summary repeats per-file warnings at the top level


# the [campaign] table's keys the report names (the others are shown under their own key)
CAMPAIGN_LABELS = {
    "name": "campaign",
    "vehicle": "vehicle",
    "load": "load (default of the files)",
    "speed_rate_hz": "speed channel rate [Hz]",
}
CAMPAIGN_DIGITS = {"speed_rate_hz": 0}  # a sample rate, not a measured frequency
UNIT_SUFFIXES = {"_hz": "Hz", "_rpm": "rpm", "_kg": "kg", "_s": "s", "_nm": "N m", "_pct": "%"}


def fact_row(key: str, value: Any) -> tuple[str, str]:
    """One row of the facts table: a label with its unit, a value rounded to what it means."""
    label = CAMPAIGN_LABELS.get(key)
    if label is None:
        label = key.replace("_", " ")
        for suffix, unit in UNIT_SUFFIXES.items():
            if key.endswith(suffix):
                label = f"{key[: -len(suffix)].replace('_', ' ')} [{unit}]"
                break
    if key in CAMPAIGN_DIGITS and isinstance(value, int | float) and math.isfinite(value):
        return label, f"{float(value):.{CAMPAIGN_DIGITS[key]}f}"
    return label, format_value(value, key)


def campaign_rows(results: CampaignResults, params) -> list[tuple[str, str]]:
    """Campaign and vehicle facts as rows of a table: the manifest's [campaign] table, the
    vehicles and loads the test logs name, what ingest read, and the model's parameter set."""
    summary = results.summary or {}
    rows = [fact_row(k, v) for k, v in campaign_facts(summary).items()]
    campaign_vehicle = str(campaign_facts(summary).get("vehicle") or "")
    vehicles, loads = [], {}
    for f in summary.get("files") or []:
        meta = (f or {}).get("metadata") or {}
        if not isinstance(meta, dict):
            continue
        if meta.get("vehicle") and str(meta["vehicle"]) != campaign_vehicle:
            vehicles.append(str(meta["vehicle"]))
        if meta.get("load") and number(meta.get("load_kg")) == number(meta.get("load_kg")):
            loads[str(meta["load"])] = number(meta.get("load_kg"))
    for v in dict.fromkeys(vehicles):
        rows.append(("vehicle (test log)", v))
    if loads:
        rows.append(("loads [kg]", ", ".join(f"{k} {num(v, 0)}" for k, v in sorted(loads.items()))))
    if summary:
        files = len(summary.get("files") or [])
        failed = len(summary.get("failures") or [])
        read = f"{files} file(s)" + (f", {failed} not readable" if failed else "")
        rows.append(("test logs read", read))
        if summary.get("runs") is not None:
            rows.append(("runs found", format_value(summary.get("runs"))))
        if summary.get("manifest"):
            rows.append(("manifest", str(summary["manifest"])))
    rows += [
        ("parameter set", str(params.meta.get("name", ""))),
        ("description", str(params.meta.get("description", ""))),
    ]
    return [(k, v) for k, v in rows if v]


def digits_for(unit: str, quantity: str = "", key: str = "") -> int | None:
    """Decimals that are meaningful for a value in ``unit``: 0.01 Hz, 1 rpm for a speed, 0.1 rpm
    for an amplitude (a speed fluctuation), 0.001 for a ratio; ``None``: 4 significant digits."""
    unit = unit.strip()
    if unit == "Hz" or key.endswith("_hz"):
        return 2
    if unit == "rpm" or key.endswith("_rpm"):
        amplitude = "amplitude" in quantity or "amplitude" in key or "peak" in key
        return 1 if amplitude else 0
    if unit == "1" or quantity in ("damping", "ratio"):
        return 3
    if unit == "kg" or key.endswith("_kg"):
        return 0
    if unit == "s" or key.endswith("_s"):
        return 2
    return None


def format_value(value: Any, key: str = "", quantity: str = "", limit: int = 400) -> str:
    """A value for a table cell: numbers rounded to what they mean (:func:`digits_for`, else 4
    significant digits), flat lists and tables joined, anything deeper named, not dumped."""
    if value is None:
        return ""
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int | float):
        x = float(value)
        if not math.isfinite(x):
            return "–"
        if isinstance(value, int):
            return str(value)
        d = digits_for("", quantity, key)
        return f"{x:.{d}f}" if d is not None else display_number(x)
    if isinstance(value, str):
        text = value
    elif isinstance(value, list | tuple):
        if all(not isinstance(v, dict | list | tuple) for v in value):
            text = ", ".join(format_value(v, key, quantity) for v in value) or "–"
        else:
            text = f"{len(value)} entries (in the JSON file)"
    elif isinstance(value, dict):
        flat = [
            not isinstance(v, dict)
            and (not isinstance(v, list | tuple) or all(not isinstance(x, dict | list) for x in v))
            for v in value.values()
        ]
        if all(flat):
            text = (
                "; ".join(f"{k}: {format_value(v, str(k)) or '–'}" for k, v in value.items()) or "–"
            )
        else:
            text = f"a table of {len(value)} entries (in the JSON file)"
    else:
        text = str(value)
    return text if len(text) <= limit else text[: limit - 1] + "…"


def calibration_view(results: CampaignResults, initial=None) -> dict[str, Any] | None:
    """The calibration section's data (``None``: the folder has no calibration): the designed
    parameter and target tables and the verdict (:mod:`.calibration_view`), the misfit,
    identifiability and posterior (:func:`honesty_view`)."""
    from .calibration_view import calibration_design

    if not results.has_calibration:
        return None
    calib = results.calibration or {}
    quality = calib.get("quality") if isinstance(calib.get("quality"), dict) else {}
    worst = quality.get("worst") if isinstance(quality.get("worst"), list) else []
    warnings = calib.get("warnings") if isinstance(calib.get("warnings"), list) else []
    return {
        **calibration_design(results, initial),
        "quality_warning": str(quality.get("warning") or ""),
        "worst": [
            {
                "case": str(w.get("case") or ""),
                "target": str(w.get("target") or ""),
                "residual_sigma": number(w.get("residual_sigma")),
            }
            for w in worst
            if isinstance(w, dict)
        ],
        "warnings": [str(w) for w in warnings],
        "figures": [],
        **honesty_view(calib),
    }


# calibration.json keys the section shows as tables of their own (issue 22)
HONESTY_KEYS = (
    "misfit",
    "explanations",
    "identifiability",
    "nuisance",
    "conditions",
    "posterior",
    "chi2_per_dof_measurement",
)


def honesty_view(calib: dict[str, Any]) -> dict[str, Any]:
    """Misfit warnings, identifiability, the unfreed parameters propagated, what the after-fit
    values refer to, and the posterior summary of a calibration.json."""
    ident = calib.get("identifiability") if isinstance(calib.get("identifiability"), dict) else {}
    rows = []
    for name, item in ident.items():
        if not isinstance(item, dict):
            continue
        cases = item.get("cases") if isinstance(item.get("cases"), dict) else {}
        corr = item.get("correlations") if isinstance(item.get("correlations"), dict) else {}
        rows.append(
            {
                "name": str(name),
                "determined": bool(item.get("determined")),
                "relative_pct": 100.0 * number(item.get("relative_stderr")),
                "cases": ", ".join(
                    f"{c} {100 * number(v):.0f} %" for c, v in cases.items() if number(v) >= 0.05
                ),
                "correlations": ", ".join(
                    f"{o} {number(c):+.2f}" for o, c in corr.items() if abs(number(c)) >= 0.3
                ),
            }
        )
    nuisance = calib.get("nuisance") if isinstance(calib.get("nuisance"), dict) else {}
    propagated = [p for p in nuisance.get("parameters", []) if isinstance(p, dict)]
    conditions = calib.get("conditions") if isinstance(calib.get("conditions"), dict) else {}
    posterior = calib.get("posterior") if isinstance(calib.get("posterior"), dict) else {}
    parameters = calib.get("parameters") if isinstance(calib.get("parameters"), dict) else {}
    post_rows = []
    for name, item in (posterior.get("parameters") or {}).items():
        if not isinstance(item, dict):
            continue
        entry = parameters.get(name) if isinstance(parameters.get(name), dict) else {}
        shown = entry.get("display") if isinstance(entry.get("display"), dict) else {}
        value, display = number(entry.get("value")), number(shown.get("value"))
        scale = display / value if math.isfinite(display) and value else 1.0  # display unit
        interval = item.get("interval_95") or [math.nan, math.nan]
        post_rows.append(
            {
                "name": str(name),
                "unit": str(shown.get("unit") or entry.get("unit") or ""),
                "mean": scale * number(item.get("mean")),
                "sd": scale * number(item.get("sd")),
                "lo": scale * number(interval[0]),
                "hi": scale * number(interval[-1]),
                "tau": number(item.get("autocorrelation_steps")),
            }
        )
    return {
        "misfit": [full_text(m) for m in calib.get("misfit") or []],
        "identifiability": rows,
        "chi2_measurement": number(calib.get("chi2_per_dof_measurement")),
        "nuisance_count": len(propagated),
        "nuisance_text": ", ".join(
            f"{p.get('key')} ({display_number(100 * number(p.get('sd')), 3)} %)" for p in propagated
        ),
        "conditions": [
            (str(k), full_text(v.get("text")), full_text(v.get("repeat")))
            for k, v in conditions.items()
            if isinstance(v, dict)
        ],
        "posterior": post_rows,
        "posterior_effective": number(posterior.get("effective_samples")),
        "posterior_warnings": [full_text(w) for w in posterior.get("warnings") or []],
    }


def full_text(value: Any) -> str:
    """A text shown whole (the calibration section cuts nothing)."""
    return short_text(value, limit=1_000_000)


def short_text(value: Any, limit: int = 400) -> str:
    if value is None:
        return ""
    if isinstance(value, str):
        text = value
    elif isinstance(value, float):
        text = display_number(value)
    else:
        text = json.dumps(value, default=str)
    return text if len(text) <= limit else text[: limit - 1] + "…"


def report_title(results: CampaignResults) -> str:
    name = campaign_name(results)
    return f"Validation report — {name}" if name else "Validation report (campaign not named)"


def colormap_pairs(figures: list[dict[str, Any]], places) -> list[dict[str, Any]]:
    """Measured and simulated colormaps of each place, side by side."""
    pairs = []
    for place in places:
        pair = [
            f
            for kind in ("measured", "simulated")
            for f in figures
            if f["id"].endswith(f"colormap-{kind}-{place}")
        ]
        if pair:
            pairs.append({"place": place, "figures": pair})
    return pairs


def settings_text(tracking: dict[str, Any] | None) -> str:
    s = (tracking or {}).get("settings") or {}
    parts = []
    if s.get("rpm_step") is not None:
        parts.append(f"{number(s['rpm_step']):g} rpm steps")
    if s.get("frame_s") is not None:
        parts.append(
            f"frame {number(s['frame_s']):.3f} s (Δf {number(s.get('resolution_hz')):.2f} Hz)"
        )
    for key in ("window", "amplitude", "method", "direction"):
        if s.get(key):
            parts.append(f"{key} {s[key]}")
    return ", ".join(parts)


def num(value: Any, digits: int = 1) -> str:
    """A number with ``digits`` decimals, "–" when missing (the templates' ``num`` filter)."""
    value = number(value)
    return f"{value:.{digits}f}" if math.isfinite(value) else "–"


def sig(value: Any, digits: int = 4) -> str:
    """A number with ``digits`` significant digits (the ``sig`` filter; :mod:`torsion.display`,
    the formatter of the console and the figure labels)."""
    return display_number(number(value), digits)


def pct(value: Any, digits: int = 2) -> str:
    """A signed percentage (the ``pct`` filter)."""
    value = number(value)
    return f"{value:+.{digits}f} %" if math.isfinite(value) else "–"
