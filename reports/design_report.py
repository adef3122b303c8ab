"""The clutch design's report: one self-contained HTML file (``report.html`` of
``torsion optimize clutch --out DIR``) with the verdict, the design against the original, the
variables, the fleet, the Pareto front and the map, figures inline, no scripts.

Built from the design's result (``optimization.json``, :func:`torsion.calib.design.optimize_clutch`)
and the PNGs of :mod:`reports.design_plots`; every number through :mod:`torsion.display` (4
significant digits, the display unit)."""

from __future__ import annotations

import base64
import math
from pathlib import Path

from torsion.display import change, number

TEMPLATE = "design.html.j2"
ROWS = (  # (key of before/after, label, unit)
    ("peak_rpm", "gearbox-input 3rd-order peak (the objective)", "rpm"),
    ("critical_rpm", "its critical engine speed", "rpm"),
    ("frequency_hz", "its frequency", "Hz"),
    ("clutch_relative_rms_rpm", "clutch relative speed RMS", "rpm"),
    ("damper_twist_deg", "largest damper twist", "deg"),
    ("modal_clutch_hz", "clutch mode of the linear model", "Hz"),
)
MARGINS = {
    "stop": "damper stop contact (largest twist / drive stop angle − 1)",
    "slip": "clutch slip (share of the run slipping, or torque / capacity − 1)",
    "capacity": "end-stop torque between the engine's maximum and the clutch capacity",
}


def _fleet(result: dict) -> list[dict]:
    """Mean, 90th percentile and worst of the fleet's peaks, before and after (empty: no fleet)."""
    import numpy as np

    before = result["before"].get("fleet_peaks_rpm") or []
    after = result["after"].get("fleet_peaks_rpm") or []
    if not before or not after:
        return []
    rows = []
    for label, f in (("mean", np.mean), ("90th percentile", lambda x: np.percentile(x, 90))):
        b, a = float(f(before)), float(f(after))
        rows.append(
            {"label": label, "before": number(b), "after": number(a), "change": change(a, b)}
        )
    b, a = max(before), max(after)
    rows.append({"label": "worst", "before": number(b), "after": number(a), "change": change(a, b)})
    return rows


def design_view(result: dict) -> dict:
    """What the template shows, as text (no raw keys, every number formatted once)."""
    lo, hi = result["run_up_rpm"]
    fleet = result.get("fleet")
    cases = ", ".join(
        f"gear {c['gear']}, {c['load']} load, throttle {number(100 * c['throttle'], 3)} %"
        + (f" (weight {number(c['weight'])})" if len(result["cases"]) > 1 else "")
        for c in result["cases"]
    )
    return {
        "objective": result["objective"],
        "cases": cases,
        "run_up": f"{number(lo)} – {number(hi)} rpm",
        "verified": result["verification"]["verified"],
        "verdict": _verdict(result["verification"]),
        "rows": _rows(result),
        "margins": _margins(result),
        "variables": _variables(result),
        "front": _front(result),
        "fleet": _fleet(result),
        "fleet_text": (
            f"{fleet['trucks']} trucks drawn from the parameters' priors; designed for their "
            f"{'90th-percentile' if fleet['statistic'] == 'p90' else fleet['statistic']} peak"
            if fleet
            else ""
        ),
        "simulations": result["simulations"],
        "warnings": list(result.get("warnings", [])),
    }


def _verdict(v: dict) -> str:
    apart = f"{number(100 * v['disagreement'], 2)} %"
    tolerance = f"tolerance {number(100 * v['tolerance'], 2)} %"
    if v["verified"]:
        return (
            f"verified: the emulator gives {number(v['surrogate_peak_rpm'])} rpm where the "
            f"nonlinear run-up gives {number(v['nonlinear_peak_rpm'])} rpm ({apart} apart, "
            f"{tolerance})"
        )
    return f"UNVERIFIED: the emulator and the nonlinear run-up disagree by {apart} ({tolerance})"


def _rows(result: dict) -> list[dict]:
    rows = []
    for key, label, unit in ROWS:
        b, a = result["before"].get(key), result["after"].get(key)
        finite = all(v is not None and math.isfinite(v) for v in (a, b))
        rows.append(
            {
                "label": label,
                "unit": unit,
                "before": number(b),
                "after": number(a),
                "change": change(a, b) if finite else "",
            }
        )
    return rows


def _margins(result: dict) -> list[dict]:
    return [
        {
            "label": MARGINS.get(name, name),
            "before": number(result["before"]["margins"].get(name)),
            "after": number(result["after"]["margins"].get(name)),
            "met": result["after"]["margins"].get(name, 1.0) <= 0.0,
        }
        for name in result["constraints"]
    ]


def _variables(result: dict) -> list[dict]:
    variables = []
    for name, p in result["parameters"].items():
        shown = p["display"]
        lo, hi = shown["bounds"]
        variables.append(
            {
                "name": name,
                "unit": shown["unit"],
                "bounds": f"{number(lo)} – {number(hi)}",
                "initial": number(shown["initial"]),
                "value": number(shown["value"]),
                "change": change(shown["value"], shown["initial"]),
                "at_bound": p.get("at_bound", False),
            }
        )
    return variables


def _front(result: dict) -> list[dict]:
    return [
        {
            "design": ", ".join(number(v) for v in point["display"]),
            "peak": number(point["peak_rpm"]),
            "rms": number(point["clutch_relative_rms_rpm"]),
            "twist": number(point["damper_twist_deg"]),
        }
        for point in result.get("pareto", [])
    ]


def write_design_report(path: Path, result: dict, figures: dict[str, bytes]) -> Path:
    """``report.html`` of a design: ``figures`` maps a caption to a PNG's bytes."""
    import jinja2

    from torsion.fileio import write_atomic

    env = jinja2.Environment(
        loader=jinja2.PackageLoader("torsion.reports", "templates"),
        autoescape=True,
        undefined=jinja2.StrictUndefined,
    )
    images = [
        {"caption": caption, "src": "data:image/png;base64," + base64.b64encode(png).decode()}
        for caption, png in figures.items()
    ]
    html = env.get_template(TEMPLATE).render(view=design_view(result), figures=images)
    return write_atomic(path, html.encode("utf-8"))
