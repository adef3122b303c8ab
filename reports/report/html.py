"""The validation report: one self-contained HTML file from a campaign's results folder.

Composition (after MNE-Python's report): a :class:`~.document.Report` of sections, each computed
by a small function of :mod:`.sections` from what the folder holds (:mod:`.results`) and drawn
by its own jinja partial (``reports/templates/section_*.html.j2``); figures rendered to PNG and
inlined as base64 (:mod:`.figures`). Templates render with autoescaping, so every string from a
log, a DBC or a file name is escaped; the page also carries a Content-Security-Policy that
forbids scripts and every fetch, so even a string that escaped escaping could neither run nor
load anything. The file is written atomically.
"""

from __future__ import annotations

import datetime as _dt
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .document import CSP, Report
from .model_view import ModelCache, load_parameter_sets
from .results import ReportError, load_results, no_case_reason
from .sections import (
    ReportInputs,
    calibration_section,
    cases_section,
    collect_cases,
    modal_section,
    submit_case_figures,
    summary_section,
    table1_section,
    warnings_section,
)
from .views import digits_for, format_value, png_size, report_title

__all__ = [
    "CSP",
    "ReportStats",
    "build_report",
    "digits_for",
    "format_value",
    "png_size",
    "warning_texts",
    "write_report",
]

DEFAULT_FREQUENCY_TOLERANCE_PCT = 8.0  # the study's largest Table-1 error was below 8 %
DEFAULT_AMPLITUDE_TOLERANCE_PCT = 20.0
DEFAULT_COLORMAP_PLACES = ("gearbox_input",)
SECTION_IDS = ("summary", "cases", "table1", "modal", "calibration", "warnings")  # page order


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
    """The report of ``results_dir`` as HTML text, and the context it was rendered from (every
    section's view merged with the page facts; ``context["sections"]``: the ids in page order).

    The title is the campaign's name (``ingest/summary.json``: the manifest's ``[campaign]``
    name) unless ``title`` is given."""
    results = load_results(results_dir)
    sets = load_parameter_sets(results, preset)
    inputs = ReportInputs(
        results,
        sets,
        ModelCache(sets.model),
        list(colormap_places),
        frequency_tolerance_pct,
        amplitude_tolerance_pct,
        warnings=[*results.warnings, *sets.warnings],
    )
    # the case figures go to the process pool first: they are the expensive part;
    # meanwhile the report-wide sections are computed in this process
    pending = submit_case_figures(inputs, workers)
    try:
        modal = modal_section(inputs)
        calibration = calibration_section(inputs)
    except BaseException as exc:  # the pool ends with the failure (Ctrl-C: without waiting)
        pending.close(interrupted=isinstance(exc, KeyboardInterrupt))
        raise
    cases = collect_cases(inputs, pending, progress)

    report = Report(
        title=title or report_title(results),
        results_dir=str(results.root),
        generated=_dt.datetime.now(_dt.UTC).strftime("%Y-%m-%d %H:%M UTC"),
        extra={
            "model_origin": inputs.model_origin,
            "figure_workers": pending.workers,
        },
    )
    report.add(summary_section(inputs, cases))
    report.add(cases_section(inputs, cases))
    report.add(table1_section(cases))
    report.add(modal)
    report.add(calibration)
    report.add(warnings_section(inputs, calibration))
    return report.render(), report.context()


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
    from torsion.fileio import write_atomic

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
