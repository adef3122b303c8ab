"""The validation report: one self-contained HTML file from a campaign's results folder.

Composition (after MNE-Python's report): sections built from what the folder holds
(:mod:`.results`), figures rendered to PNG and inlined as base64 (:mod:`.figures`), the page
rendered by a jinja2 template with autoescaping (``reports/templates/report.html.j2``). Every
string from a log, a DBC or a file name goes through the template's escaping; the page also
carries a Content-Security-Policy that forbids scripts and every fetch, so even a string that
escaped escaping could neither run nor load anything. The file is written atomically.

Deviations follow the study's convention: (simulated − measured) / measured, in % (its
validation: +6.25 % frequency, +3.75 % amplitude at the gearbox input, 10th gear full-load WOT).
"""

from __future__ import annotations

import base64
import datetime as _dt
import json
import math
import re
import struct
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .figures import (
    CaseJob,
    FigurePNG,
    convergence_plot,
    plain_text,
    render_cases,
    residual_plot,
    table1_plot,
    via_file,
)
from .model_view import (
    ModelCache,
    crossing_rows,
    focus_gear,
    load_parameter_sets,
    mode_rows,
    parameter_rows,
)
from .results import (
    RESONANCE_PLACE,
    CampaignResults,
    Case,
    ReportError,
    campaign_facts,
    campaign_name,
    deviation_pct,
    load_results,
    no_case_reason,
    number,
    places_of,
    resonance,
)

DEFAULT_FREQUENCY_TOLERANCE_PCT = 8.0  # the study's largest Table-1 error was below 8 %
DEFAULT_AMPLITUDE_TOLERANCE_PCT = 20.0
DEFAULT_COLORMAP_PLACES = ("gearbox_input",)
CSP = (
    "default-src 'none'; img-src data:; style-src 'unsafe-inline'; "
    "base-uri 'none'; form-action 'none'"
)


@dataclass
class ReportStats:
    """What :func:`write_report` did: for the command line and the benchmark."""

    path: Path
    cases: int
    figures: int
    bytes: int
    seconds: float
    warnings: int
    workers: int = 1  # processes that drew the case figures
    sections: list[str] = field(default_factory=list)
    context: dict[str, Any] = field(default_factory=dict, repr=False)  # what was rendered


def _slug(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_-]+", "-", text).strip("-") or "case"


def png_size(png: bytes) -> tuple[int, int]:
    """Width and height of a PNG from its IHDR chunk."""
    if png[:8] != b"\x89PNG\r\n\x1a\n":
        raise ValueError("not a PNG")
    return struct.unpack(">II", png[16:24])


def _figure_view(fig: FigurePNG, prefix: str = "") -> dict[str, Any]:
    width, height = png_size(fig.png)
    return {
        "id": f"{prefix}{fig.id}",
        "title": fig.title,
        "caption": fig.caption,
        "src": "data:image/png;base64," + base64.b64encode(fig.png).decode("ascii"),
        "width": width,
        "height": height,
    }


def _resonance_place(case: Case) -> str | None:
    channels = (case.measured or {}).get("channels") or {}
    if RESONANCE_PLACE in channels:
        return RESONANCE_PLACE
    best, peak = None, -math.inf
    for place in places_of(case.measured):
        amp = resonance(case.measured, place)["peak_amplitude_rpm"]
        if math.isfinite(amp) and amp > peak:
            best, peak = place, amp
    return best


def _resonance_rows(case: Case) -> list[dict[str, Any]]:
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


def _verdict(case: Case, freq_tol: float, amp_tol: float) -> dict[str, Any]:
    place = _resonance_place(case)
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


def _summary_warnings(summary: dict[str, Any] | None) -> list[str]:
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


def _fact(key: str, value: Any) -> tuple[str, str]:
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


def _vehicle(results: CampaignResults, params) -> list[tuple[str, str]]:
    """Campaign and vehicle facts as rows of a table: the manifest's [campaign] table, the
    vehicles and loads the test logs name, what ingest read, and the model's parameter set."""
    summary = results.summary or {}
    rows = [_fact(k, v) for k, v in campaign_facts(summary).items()]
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
        rows.append(
            ("loads [kg]", ", ".join(f"{k} {_num(v, 0)}" for k, v in sorted(loads.items())))
        )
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
        return f"{x:.{d}f}" if d is not None else f"{x:.4g}"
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


CASE_KNOWN = (
    "case",
    "gear",
    "load",
    "load_kg",
    "throttle",
    "quantity",
    "mode",
    "location",
    "order",
    "unit",
)


def _calibration_case(c: dict[str, Any]) -> dict[str, Any]:
    """One calibration case, in either layout: ``target_hz`` / ``before_hz`` / ``after_hz``
    (or ``_rpm``), or ``target`` / ``before`` / ``after`` with a ``unit``."""
    unit = str(c.get("unit") or "")
    values = {}
    for what in ("target", "before", "after"):
        for suffix, suffix_unit in (("_hz", "Hz"), ("_rpm", "rpm"), ("", unit)):
            if f"{what}{suffix}" in c:
                values[what] = number(c.get(f"{what}{suffix}"))
                unit = unit or suffix_unit
                break
        else:
            values[what] = math.nan
    used = {f"{w}{s}" for w in ("target", "before", "after") for s in ("_hz", "_rpm", "")}
    used |= {"residual_before", "residual_after"}
    quantity = str(c.get("quantity") or "")
    return {
        **{k: _text(c.get(k)) for k in CASE_KNOWN},
        "load_kg": number(c.get("load_kg")),
        "unit": unit,
        "digits": digits_for(unit, quantity) if digits_for(unit, quantity) is not None else 3,
        **values,
        "before_pct": deviation_pct(values["before"], values["target"]),
        "after_pct": deviation_pct(values["after"], values["target"]),
        "residual_before": number(c.get("residual_before")),
        "residual_after": number(c.get("residual_after")),
        "rest": {k: v for k, v in c.items() if k not in CASE_KNOWN and k not in used},
    }


def _calibration_view(results: CampaignResults) -> dict[str, Any] | None:
    if not results.has_calibration:
        return None
    calib = results.calibration or {}
    params = []
    for key, entry in (calib.get("parameters") or {}).items():
        entry = entry if isinstance(entry, dict) else {"value": entry}
        # the engineers' unit when the calibration gives one (Nm/deg rather than N*m/rad)
        shown = entry.get("display") if isinstance(entry.get("display"), dict) else entry
        bounds = shown.get("bounds") if isinstance(shown.get("bounds"), list) else []
        lower = number(bounds[0]) if len(bounds) > 0 else math.nan
        upper = number(bounds[1]) if len(bounds) > 1 else math.nan
        value, initial, stderr = (number(shown.get(k)) for k in ("value", "initial", "stderr"))
        at_bound = entry.get("at_bound")
        if not isinstance(at_bound, bool):
            at_bound = any(
                math.isfinite(b) and math.isfinite(value) and math.isclose(value, b, rel_tol=1e-6)
                for b in (lower, upper)
            )
        params.append(
            {
                "key": str(key),
                "unit": str(shown.get("unit") or entry.get("unit") or ""),
                "meaning": _text(entry.get("meaning")),
                "lower": lower,
                "upper": upper,
                "initial": initial,
                "value": value,
                "stderr": stderr,
                "rel_stderr_pct": 100.0 * stderr / abs(value)
                if math.isfinite(stderr) and value
                else math.nan,
                "change_pct": deviation_pct(value, initial),
                "at_bound": at_bound,
            }
        )
    raw_cases = calib.get("cases")
    if not isinstance(raw_cases, list) or not raw_cases:
        raw_cases = results.calibration_cases
    cases = [_calibration_case(c) for c in raw_cases if isinstance(c, dict)]
    extra: list[str] = []
    for case in cases:
        extra += [k for k in case["rest"] if k not in extra]
    for case in cases:
        case["extra"] = [format_value(case["rest"].get(k), k, case["quantity"]) for k in extra]
    shown_columns = [
        k for k in CASE_KNOWN if any(c[k] for c in cases) and k not in ("unit", "load_kg")
    ]
    other = [
        (str(k), format_value(v, str(k)))
        for k, v in calib.items()
        if k not in ("parameters", "cases", "method", "cost", "warnings", "quality")
    ]
    quality = calib.get("quality") if isinstance(calib.get("quality"), dict) else {}
    chi2 = number(quality.get("chi2_per_dof", calib.get("chi2_per_dof")))
    worst = quality.get("worst") if isinstance(quality.get("worst"), list) else []
    warnings = calib.get("warnings") if isinstance(calib.get("warnings"), list) else []
    return {
        "method": _text(calib.get("method", "")),
        "cost": number(calib.get("cost")),
        "parameters": params,
        "cases": cases,
        "case_columns": shown_columns,
        "has_sigma_residuals": any(math.isfinite(c["residual_after"]) for c in cases),
        "extra_columns": extra,
        "other": other,
        # the badge: a fit is trusted when chi2/dof <= 3 and no parameter ends at a bound
        "chi2_per_dof": chi2,
        "quality_warning": _text(quality.get("warning")),
        "trusted": (not math.isfinite(chi2) or chi2 <= 3.0)
        and not quality.get("warning")
        and not any(p["at_bound"] for p in params),
        "worst": [
            {
                "case": _text(w.get("case")),
                "target": _text(w.get("target")),
                "residual_sigma": number(w.get("residual_sigma")),
            }
            for w in worst
            if isinstance(w, dict)
        ],
        "warnings": [str(w) for w in warnings],
        "figures": [],
    }


def _text(value: Any, limit: int = 400) -> str:
    if value is None:
        return ""
    if isinstance(value, str):
        text = value
    elif isinstance(value, float):
        text = f"{value:.6g}"
    else:
        text = json.dumps(value, default=str)
    return text if len(text) <= limit else text[: limit - 1] + "…"


def build_report(
    results_dir: str | Path,
    *,
    workers: int | None = None,
    colormap_places: tuple[str, ...] | list[str] = DEFAULT_COLORMAP_PLACES,
    frequency_tolerance_pct: float = DEFAULT_FREQUENCY_TOLERANCE_PCT,
    amplitude_tolerance_pct: float = DEFAULT_AMPLITUDE_TOLERANCE_PCT,
    preset: str | None = None,
    title: str | None = None,
    progress: bool = False,
) -> tuple[str, dict[str, Any]]:
    """The report of ``results_dir`` as HTML text, and the context it was rendered from.

    The title is the campaign's name (``ingest/summary.json``: the manifest's ``[campaign]``
    name) unless ``title`` is given."""
    results = load_results(results_dir)
    report_warnings: list[str] = list(results.warnings)
    sets = load_parameter_sets(results, preset)
    report_warnings += sets.warnings
    cache = ModelCache(sets.model)

    # 1. Case figures go to the process pool first: they are the expensive part.
    jobs = []
    for case in results.cases:
        place = _resonance_place(case)
        rpm = resonance(case.measured, place)["critical_rpm"] if place else math.nan
        natural, problem = cache.natural_frequencies(
            case.gear, case.load, rpm, case.throttle_fraction
        )
        if problem:
            report_warnings.append(f"run {case.run!r}: {problem}")
        jobs.append(
            CaseJob(
                run=case.run,
                label=case.label,
                measured_csv=str(case.measured_csv) if case.measured_csv else None,
                simulated_csv=str(case.simulated_csv) if case.simulated_csv else None,
                measured=case.measured,
                simulated=case.simulated,
                colormap_places=list(colormap_places),
                natural_frequencies_hz=natural,
                measured_json=str(case.measured_json) if case.measured_json else None,
                simulated_json=str(case.simulated_json) if case.simulated_json else None,
            )
        )
    pending = render_cases(jobs, workers)

    # 2. Meanwhile, the report-wide parts in this process.
    gear = focus_gear([c.gear for c in results.cases])
    loads = list(dict.fromkeys(c.load for c in results.cases if c.load)) or [None]
    modal_views = []
    for load in loads[:4]:
        modal_views.append(_modal_view(cache, gear, load, report_warnings))
    calibration = _calibration_view(results)
    if calibration is not None:
        if any(series.get("cost") for series in results.convergence.values()):
            # mathtext stays on for the log-scale tick labels; fit names lose their '$'
            png = convergence_plot({k.replace("$", ""): v for k, v in results.convergence.items()})
            calibration["figures"].append(
                _figure_view(
                    FigurePNG(
                        "calibration-convergence",
                        "convergence",
                        "Cost of the calibration against iteration, per fit (convergence.csv).",
                        png,
                    )
                )
            )
        rows = [c for c in calibration["cases"] if math.isfinite(c["after_pct"])]
        if rows:
            labels = [
                ", ".join(
                    x
                    for x in (
                        c["case"] or f"gear {c['gear']}",
                        c["load"] or (_num(c["load_kg"], 0) + " kg"),
                        c["quantity"] or c["mode"],
                        c["location"],
                    )
                    if x
                )
                for c in rows
            ]
            with plain_text():
                png = residual_plot(
                    labels, [c["before_pct"] for c in rows], [c["after_pct"] for c in rows]
                )
            calibration["figures"].append(
                _figure_view(
                    FigurePNG(
                        "calibration-residuals",
                        "residuals",
                        "Frequency residual of every calibration case before and after.",
                        png,
                    )
                )
            )

    # 3. Collect the cases, then everything that needs their tracking.
    from torsion.progress import Progress

    with Progress("report figures", len(jobs), quiet=not progress) as bar:
        outputs = pending.results(bar)
    case_views = []
    table1 = []
    verdicts = []
    tracking_warnings: list[dict[str, str]] = []
    for case, out in zip(results.cases, outputs, strict=True):
        case.measured, case.simulated = out.measured, out.simulated
        slug = "case-" + _slug(case.run)
        figures = [_figure_view(f, slug + "-") for f in out.figures]
        verdict = _verdict(case, frequency_tolerance_pct, amplitude_tolerance_pct)
        verdicts.append(verdict)
        case_warnings = []
        for kind, tracking in (("measured", case.measured), ("simulated", case.simulated)):
            for w in (tracking or {}).get("warnings") or []:
                case_warnings.append(f"{kind} tracking: {w}")
                tracking_warnings.append(
                    {"source": f"{kind} tracking of {case.run}", "text": str(w)}
                )
        report_warnings += out.warnings
        case_warnings += out.warnings
        place = verdict["place"]
        m = resonance(case.measured, place) if place else resonance(None, "")
        s = resonance(case.simulated, place) if place else resonance(None, "")
        natural, _ = cache.natural_frequencies(
            case.gear, case.load, m["critical_rpm"], case.throttle_fraction
        )
        model_hz = natural.get("clutch", math.nan)
        table1.append(
            {
                "gear": case.gear,
                "load": case.load,
                "throttle": case.throttle,
                "run": case.run,
                "slug": slug,
                "place": place or "",
                "measured_hz": m["frequency_hz"],
                "simulated_hz": s["frequency_hz"],
                "simulated_err": deviation_pct(s["frequency_hz"], m["frequency_hz"]),
                "model_hz": model_hz,
                "model_err": deviation_pct(model_hz, m["frequency_hz"]),
            }
        )
        row = case.row
        case_views.append(
            {
                "run": case.run,
                "slug": slug,
                "label": case.label,
                "file": row.get("file", ""),
                "gear": case.gear,
                "load": case.load,
                "throttle": case.throttle,
                "start_s": number(row.get("start_s")),
                "end_s": number(row.get("end_s")),
                "start_rpm": number(row.get("start_rpm")),
                "end_rpm": number(row.get("end_rpm")),
                "pedal_mean_pct": number(row.get("pedal_mean_pct")),
                "has_measured": case.measured is not None,
                "has_simulated": case.simulated is not None,
                "measured_json": str(case.measured_json or ""),
                "simulated_json": str(case.simulated_json or ""),
                "verdict": verdict,
                "colormaps": _pairs(figures, colormap_places),
                "cuts": [f for f in figures if "-order-" in f["id"]],
                "resonances": _resonance_rows(case),
                "warnings": case_warnings,
                "settings": _settings_text(case.measured),
            }
        )
    table1_figure = None
    if any(math.isfinite(r["measured_hz"]) or math.isfinite(r["model_hz"]) for r in table1):
        with plain_text():
            png = table1_plot(table1)
        table1_figure = _figure_view(
            FigurePNG(
                "table1-plot",
                "resonant frequency per gear",
                "Order-3 resonant frequency per gear: measured (circles), linear model at the "
                "measured critical speed (line), nonlinear simulation (crosses).",
                png,
            )
        )

    warnings = {
        "ingest": _summary_warnings(results.summary),
        "calibration": calibration["warnings"] if calibration else [],
        "tracking": tracking_warnings,
        "report": list(dict.fromkeys(report_warnings)),
    }
    n_warnings = sum(len(v) for v in warnings.values())
    counts = {s: sum(1 for v in verdicts if v["status"] == s) for s in ("agrees", "deviates")}
    counts["incomplete"] = len(verdicts) - counts["agrees"] - counts["deviates"]
    figures_count = (
        sum(len(c["cuts"]) + sum(len(p["figures"]) for p in c["colormaps"]) for c in case_views)
        + sum(len(m["figures"]) for m in modal_views)
        + (len(calibration["figures"]) if calibration else 0)
        + (1 if table1_figure else 0)
    )
    sections = ["summary", "cases", "table1", "modal", "calibration", "warnings"]
    context = {
        "title": title or _title(results),
        "csp": CSP,
        "generated": _dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        "results_dir": str(results.root),
        "vehicle": _vehicle(results, sets.initial),
        "parameters": {
            "initial_origin": sets.initial_origin,
            "calibrated_origin": sets.calibrated_origin,
            "rows": parameter_rows(sets),
        },
        "cases": case_views,
        "counts": counts,
        "tolerances": {"frequency": frequency_tolerance_pct, "amplitude": amplitude_tolerance_pct},
        "table1": table1,
        "table1_figure": table1_figure,
        "model_origin": sets.calibrated_origin or sets.initial_origin,
        "modal": modal_views,
        "modal_gear": gear,
        "calibration": calibration,
        "warnings": warnings,
        "n_warnings": n_warnings,
        "n_figures": figures_count,
        "sections": sections,
        "colormap_places": list(colormap_places),
        "figure_workers": pending.workers,
    }
    return _render(context), context


def _title(results: CampaignResults) -> str:
    name = campaign_name(results)
    return f"Validation report — {name}" if name else "Validation report (campaign not named)"


def _pairs(figures: list[dict[str, Any]], places) -> list[dict[str, Any]]:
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


def _settings_text(tracking: dict[str, Any] | None) -> str:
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


def _modal_view(cache: ModelCache, gear: int, load: str | None, warnings: list[str]):
    from torsion.model.campbell import campbell
    from torsion.reports.modal_plots import plot_campbell, plot_modal_energy, plot_mode_shapes

    label = f"gear {gear}, {load or 'preset'} load"
    view: dict[str, Any] = {"label": label, "modes": [], "crossings": [], "figures": []}
    try:
        modal = cache.modes(gear, load)
        train = cache.train(load)
        result = campbell(train, gear)
    except ValueError as exc:
        warnings.append(f"modal analysis of {label} failed: {exc}")
        return view
    view["mass_kg"] = train.vehicle_mass()
    view["modes"] = mode_rows(modal)
    view["crossings"] = crossing_rows(result)
    slug = f"modal-{gear}-{_slug(str(load))}"
    for fid, title, caption, draw in (
        (
            "shapes",
            "shuffle and clutch mode shapes",
            "Shapes of the shuffle and clutch modes (own-shaft coordinates, largest +1).",
            lambda p: plot_mode_shapes(modal, p),
        ),
        (
            "energy",
            "modal strain energy",
            "Strain-energy share of every spring in every vibrational mode (the study's Fig. 17).",
            lambda p: plot_modal_energy(modal, p),
        ),
        (
            "campbell",
            "Campbell diagram",
            "Natural frequencies against engine speed with engine, cardan and mesh orders; "
            "circles mark the crossings listed below.",
            lambda p: plot_campbell(result, p),
        ),
    ):
        view["figures"].append(
            _figure_view(FigurePNG(f"{slug}-{fid}", title, caption, via_file(draw)))
        )
    return view


def _environment():
    import jinja2

    env = jinja2.Environment(
        loader=jinja2.PackageLoader("torsion.reports", "templates"),
        autoescape=True,
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
    )
    env.filters["num"] = _num
    env.filters["pct"] = _pct
    env.filters["sig"] = _sig
    return env


def _num(value: Any, digits: int = 1) -> str:
    value = number(value)
    return f"{value:.{digits}f}" if math.isfinite(value) else "–"


def _sig(value: Any, digits: int = 5) -> str:
    value = number(value)
    return f"{value:.{digits}g}" if math.isfinite(value) else "–"


def _pct(value: Any, digits: int = 2) -> str:
    value = number(value)
    return f"{value:+.{digits}f} %" if math.isfinite(value) else "–"


def _render(context: dict[str, Any]) -> str:
    return _environment().get_template("report.html.j2").render(**context)


def warning_texts(context: dict[str, Any]) -> list[str]:
    """Every warning a report shows (ingest, calibration, tracking, its own), as texts."""
    groups = context.get("warnings") or {}
    texts = [str(w) for w in groups.get("ingest", [])]
    texts += [f"calibration: {w}" for w in groups.get("calibration", [])]
    texts += [f"{w['source']}: {w['text']}" for w in groups.get("tracking", [])]
    texts += [str(w) for w in groups.get("report", [])]
    return texts


def write_report(results_dir: str | Path, html_path: str | Path, **options: Any) -> ReportStats:
    """Write the report of ``results_dir`` to ``html_path`` atomically (see ``build_report``)."""
    from torsion.model.io import write_atomic

    started = time.perf_counter()
    results = load_results(results_dir)
    if not results.cases:
        raise ReportError(no_case_reason(results))
    html, context = build_report(results_dir, **options)
    data = html.encode("utf-8")
    path = write_atomic(html_path, data)
    return ReportStats(
        path=path,
        cases=len(context["cases"]),
        figures=context["n_figures"],
        bytes=len(data),
        seconds=time.perf_counter() - started,
        warnings=context["n_warnings"],
        workers=context["figure_workers"],
        sections=context["sections"],
        context=context,
    )
