"""The sections of the validation report, each a small function that computes its view from the
results folder and returns a :class:`~.document.Section` for :meth:`Report.add`.

Page order (and HTML ids): ``summary`` (campaign facts, verdict per case, parameter set),
``cases`` (one sub-section per case with its figures), ``table1`` (resonant frequency per gear),
``modal`` (mode table, shapes, strain energy, Campbell diagram), ``calibration`` (fit quality,
free parameters, residuals, convergence), ``warnings`` (ingest, calibration, tracking, report).

What the sections share — the loaded results, the model and the report's own warnings in the
order they arose — is one :class:`ReportInputs`. The case figures are the expensive part: they go
to the process pool first (:func:`submit_case_figures`), the report-wide sections are computed
meanwhile, and the case views are collected last (:func:`collect_cases`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from .document import Section
from .figures import (
    CaseJob,
    CaseOutput,
    FigurePNG,
    convergence_plot,
    correlation_plot,
    plain_text,
    render_cases,
    residual_plot,
    sigma_residual_plot,
    table1_plot,
    via_file,
)
from .model_view import (
    ModelCache,
    ParameterSets,
    crossing_rows,
    focus_gear,
    mode_rows,
    parameter_rows,
)
from .results import CampaignResults, Case, deviation_pct, number, resonance
from .views import (
    calibration_view,
    campaign_rows,
    case_verdict,
    colormap_pairs,
    figure_view,
    resonance_place,
    resonance_rows,
    settings_text,
    slug,
    summary_warnings,
)


@dataclass
class ReportInputs:
    """What every section may read, and the warnings the report itself collects."""

    results: CampaignResults
    sets: ParameterSets
    cache: ModelCache
    colormap_places: list[str]
    frequency_tolerance_pct: float
    amplitude_tolerance_pct: float
    warnings: list[str] = field(default_factory=list)  # the report's own, in order of arising
    tracking_warnings: list[dict[str, str]] = field(default_factory=list)

    @property
    def model_origin(self) -> str:
        return self.sets.calibrated_origin or self.sets.initial_origin


@dataclass
class CaseViews:
    """The collected cases: one view per case (its sub-section), its Table-1 row, its verdict."""

    cases: list[dict[str, Any]]
    table1: list[dict[str, Any]]


def submit_case_figures(inputs: ReportInputs, workers: int | None):
    """Send every case's figures to the process pool; returns the pending handle."""
    jobs = []
    for case in inputs.results.cases:
        place = resonance_place(case)
        rpm = resonance(case.measured, place)["critical_rpm"] if place else math.nan
        natural, problem = inputs.cache.natural_frequencies(
            case.gear, case.load, rpm, case.throttle_fraction
        )
        if problem:
            inputs.warnings.append(f"run {case.run!r}: {problem}")
        jobs.append(
            CaseJob(
                run=case.run,
                label=case.label,
                measured_csv=str(case.measured_csv) if case.measured_csv else None,
                simulated_csv=str(case.simulated_csv) if case.simulated_csv else None,
                measured=case.measured,
                simulated=case.simulated,
                colormap_places=list(inputs.colormap_places),
                natural_frequencies_hz=natural,
                measured_json=str(case.measured_json) if case.measured_json else None,
                simulated_json=str(case.simulated_json) if case.simulated_json else None,
            )
        )
    return render_cases(jobs, workers)


def collect_cases(inputs: ReportInputs, pending, progress: bool = False) -> CaseViews:
    """Wait for the case figures; build each case's view and Table-1 row."""
    from torsion.progress import Progress

    with Progress("report figures", len(inputs.results.cases), quiet=not progress) as bar:
        outputs = pending.results(bar)
    views = CaseViews([], [])
    for case, out in zip(inputs.results.cases, outputs, strict=True):
        case.measured, case.simulated = out.measured, out.simulated
        view = case_view(inputs, case, out)
        views.cases.append(view)
        # a tip-in's order cut is no clutch-mode run-up resonance (it sweeps too fast through
        # the clutch mode: its "peak" is the pedal stab's); its shuffle is in the case tables
        if str(case.row.get("kind", "run_up")) != "tip_in":
            views.table1.append(table1_row(inputs, case, view))
    return views


def case_view(inputs: ReportInputs, case: Case, out: CaseOutput) -> dict[str, Any]:
    """One case's sub-section: its facts, verdict, figures, resonance table and warnings."""
    case_slug = "case-" + slug(case.run)
    figures = [figure_view(f, case_slug + "-") for f in out.figures]
    verdict = case_verdict(case, inputs.frequency_tolerance_pct, inputs.amplitude_tolerance_pct)
    case_warnings = []
    for kind, tracking in (("measured", case.measured), ("simulated", case.simulated)):
        for w in (tracking or {}).get("warnings") or []:
            case_warnings.append(f"{kind} tracking: {w}")
            inputs.tracking_warnings.append(
                {"source": f"{kind} tracking of {case.run}", "text": str(w)}
            )
    inputs.warnings.extend(out.warnings)
    case_warnings += out.warnings
    row = case.row
    return {
        "run": case.run,
        "slug": case_slug,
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
        "colormaps": colormap_pairs(figures, inputs.colormap_places),
        "cuts": [f for f in figures if "-order-" in f["id"]],
        "resonances": resonance_rows(case),
        "warnings": case_warnings,
        "settings": settings_text(case.measured),
    }


def table1_row(inputs: ReportInputs, case: Case, view: dict[str, Any]) -> dict[str, Any]:
    """The case's row of Table 1: measured, linear-model and simulated resonant frequency."""
    place = view["verdict"]["place"]
    m = resonance(case.measured, place) if place else resonance(None, "")
    s = resonance(case.simulated, place) if place else resonance(None, "")
    natural, _ = inputs.cache.natural_frequencies(
        case.gear, case.load, m["critical_rpm"], case.throttle_fraction
    )
    model_hz = natural.get("clutch", math.nan)
    return {
        "gear": case.gear,
        "load": case.load,
        "throttle": case.throttle,
        "run": case.run,
        "slug": view["slug"],
        "place": place or "",
        "measured_hz": m["frequency_hz"],
        "simulated_hz": s["frequency_hz"],
        "simulated_err": deviation_pct(s["frequency_hz"], m["frequency_hz"]),
        "model_hz": model_hz,
        "model_err": deviation_pct(model_hz, m["frequency_hz"]),
    }


def summary_section(inputs: ReportInputs, views: CaseViews) -> Section:
    """Campaign and vehicle facts, the verdict per case, the parameter set before and after."""
    verdicts = [c["verdict"] for c in views.cases]
    counts = {s: sum(1 for v in verdicts if v["status"] == s) for s in ("agrees", "deviates")}
    counts["incomplete"] = len(verdicts) - counts["agrees"] - counts["deviates"]
    sets = inputs.sets
    view = {
        "vehicle": campaign_rows(inputs.results, sets.initial),
        "parameters": {
            "initial_origin": sets.initial_origin,
            "calibrated_origin": sets.calibrated_origin,
            "rows": parameter_rows(sets),
        },
        "cases": views.cases,
        "counts": counts,
        "tolerances": {
            "frequency": inputs.frequency_tolerance_pct,
            "amplitude": inputs.amplitude_tolerance_pct,
        },
    }
    return Section("summary", "Summary", "section_summary.html.j2", view)


def cases_section(inputs: ReportInputs, views: CaseViews) -> Section:
    """One sub-section per case (``section_case.html.j2``) with its colormaps and cuts."""
    figures = sum(
        len(c["cuts"]) + sum(len(p["figures"]) for p in c["colormaps"]) for c in views.cases
    )
    view = {"cases": views.cases, "colormap_places": list(inputs.colormap_places)}
    n = len(views.cases)
    return Section("cases", "Cases", "section_cases.html.j2", view, figures=figures, cases=n)


def table1_section(views: CaseViews) -> Section:
    """The study's Table 1: resonant frequency per gear, measured, model and simulated (the
    run-ups: a tip-in's cut is not a clutch-mode resonance)."""
    rows = views.table1
    figure = None
    if any(math.isfinite(r["measured_hz"]) or math.isfinite(r["model_hz"]) for r in rows):
        with plain_text():
            png = table1_plot(rows)
        figure = figure_view(
            FigurePNG(
                "table1-plot",
                "resonant frequency per gear",
                "Order-3 resonant frequency per gear: measured (circles), linear model at the "
                "measured critical speed (line), nonlinear simulation (crosses).",
                png,
            )
        )
    view = {"table1": rows, "table1_figure": figure}
    return Section(
        "table1", "Resonance per gear", "section_table1.html.j2", view, figures=int(bool(figure))
    )


def modal_section(inputs: ReportInputs) -> Section:
    """Modes, shapes, strain energy and the Campbell diagram of the cases' gear, per load."""
    cases = inputs.results.cases
    gear = focus_gear([c.gear for c in cases])
    loads = list(dict.fromkeys(c.load for c in cases if c.load)) or [None]
    modal = [modal_view(inputs.cache, gear, load, inputs.warnings) for load in loads[:4]]
    view = {"modal": modal, "modal_gear": gear}
    figures = sum(len(m["figures"]) for m in modal)
    return Section("modal", "Modal", "section_modal.html.j2", view, figures=figures)


def modal_view(cache: ModelCache, gear: int, load: str | None, warnings: list[str]):
    """One load's modal analysis: mode and crossing tables and three figures."""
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
    prefix = f"modal-{gear}-{slug(str(load))}"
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
            figure_view(FigurePNG(f"{prefix}-{fid}", title, caption, via_file(draw)))
        )
    return view


def calibration_section(inputs: ReportInputs) -> Section:
    """Fit quality, free parameters, residuals per case, convergence and residual plots."""
    results = inputs.results
    calibration = calibration_view(results, inputs.sets.initial)
    if calibration is not None:
        if any(series.get("cost") for series in results.convergence.values()):
            # mathtext stays on for the log-scale tick labels; fit names lose their '$'
            png = convergence_plot({k.replace("$", ""): v for k, v in results.convergence.items()})
            calibration["figures"].append(
                figure_view(
                    FigurePNG(
                        "calibration-convergence",
                        "convergence",
                        "Cost of the calibration against iteration, per fit (convergence.csv).",
                        png,
                    )
                )
            )
        residuals = residual_figure(calibration["cases"])
        if residuals is not None:
            calibration["figures"].append(residuals)
        if calibration["correlation_names"]:
            with plain_text():
                png = correlation_plot(calibration["correlation_names"], calibration["correlation"])
            calibration["figures"].append(
                figure_view(
                    FigurePNG(
                        "calibration-correlation",
                        "correlation",
                        "Correlation of the fitted parameters (from their covariance): near ±1, "
                        "the targets determine a combination of the two, not each one.",
                        png,
                    )
                )
            )
        from torsion.reports.posterior_plots import corner_png

        corner = corner_png(results.calibration_dir)
        if corner is not None:
            calibration["figures"].append(
                figure_view(
                    FigurePNG(
                        "calibration-posterior",
                        "posterior",
                        "Corner plot of the posterior (torsion calibrate --posterior): each "
                        "free parameter's marginal with its 2.5 / 50 / 97.5 % quantiles, each "
                        "pair's joint density; x marks the least-squares fit.",
                        corner,
                    )
                )
            )
    figures = len(calibration["figures"]) if calibration else 0
    view = {"calibration": calibration}
    return Section(
        "calibration", "Calibration", "section_calibration.html.j2", view, figures=figures
    )


def residual_figure(cases: list[dict[str, Any]]) -> dict[str, Any] | None:
    """The residual of every target before and after the fit, in its σ with the ±3 σ band
    (in % of the target when the file gives no σ; ``None``: none finite)."""
    in_sigma = [c for c in cases if math.isfinite(c["z_after"])]
    rows = in_sigma or [c for c in cases if math.isfinite(c["after_pct"])]
    if not rows:
        return None
    labels = [f"{c['case']}: {c['target']}" for c in rows]
    with plain_text():
        if in_sigma:
            png = sigma_residual_plot(
                labels, [c["z_before"] for c in rows], [c["z_after"] for c in rows]
            )
        else:
            png = residual_plot(
                labels, [c["before_pct"] for c in rows], [c["after_pct"] for c in rows]
            )
    caption = (
        "Residual of every target before and after the fit, in σ of the target (the shaded "
        "band: ±3 σ, beyond which a target is a misfit)."
        if in_sigma
        else "Residual of every target before and after the fit, in % of the target (the "
        "file gives no σ)."
    )
    return figure_view(FigurePNG("calibration-residuals", "residuals", caption, png))


def warning_groups(texts) -> list[dict]:
    """The warnings by kind (result, data, note; :mod:`torsion.warning_kinds`), each with its
    headline ("22 data warnings: tooth spacing 15, …") and its items."""
    from torsion.warning_kinds import group

    return [
        {
            "kind": g.kind,
            "headline": g.headline(),
            "entries": [{"category": i.category, "text": i.text} for i in g.items],
        }
        for g in group(texts)
    ]


def warnings_section(inputs: ReportInputs, calibration: Section) -> Section:
    """Every warning, by where it arose: ingest, calibration, tracking, the report itself."""
    calib = calibration.view.get("calibration")
    warnings = {
        "ingest": summary_warnings(inputs.results.summary),
        "calibration": calib["warnings"] if calib else [],
        "tracking": inputs.tracking_warnings,
        "report": list(dict.fromkeys(inputs.warnings)),
    }
    n = sum(len(v) for v in warnings.values())
    # shown grouped by consequence, as the console and warnings.txt group them
    texts = [f"{source}: {w}" for source in ("ingest", "calibration") for w in warnings[source]]
    texts += [f"{w['source']}: {w['text']}" for w in warnings["tracking"]]
    texts += [f"report: {w}" for w in warnings["report"]]
    view = {"warnings": warnings, "warning_groups": warning_groups(texts)}
    return Section("warnings", f"Warnings ({n})", "section_warnings.html.j2", view, warnings=n)
