"""Figures of the validation report, rendered to PNG bytes (in parallel, one process per case).

Per case (:func:`render_case`, the expensive part: reading the run CSVs, the colormaps): the
measured and simulated frequency–rpm colormaps of the chosen places with order lines and the
model's natural frequencies (:func:`reports.tracking_plots.frequency_colormap`, rasterized PNG),
and the order cut of every place, measured solid and simulated dashed (:func:`cut_comparison`).
Report-wide: the Table-1 plot, calibration convergence and residuals; the modal figures come from
:mod:`reports.modal_plots`.

Strings from logs (channel and run names) are drawn as plain text: mathtext is switched off, so a
name with ``$`` in it cannot break a figure.
"""

from __future__ import annotations

import io
import math
import os
import tempfile
from collections.abc import Callable, Iterable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from torsion.display import number as display_number

from .results import number, order_cut, places_of, resonance

DPI = 100
PLAIN_TEXT = {"text.parse_math": False, "svg.fonttype": "none"}
ORDER_LINES = (3.0, 6.0, 9.0)


@dataclass
class FigurePNG:
    """One rendered figure: an id unique in the report, a title, a caption, PNG bytes."""

    id: str
    title: str
    caption: str
    png: bytes


@dataclass
class CaseJob:
    """What a worker needs to draw one case; plain data, cheap to send to another process."""

    run: str
    label: str
    measured_csv: str | None
    simulated_csv: str | None
    measured: dict[str, Any] | None
    simulated: dict[str, Any] | None
    colormap_places: Sequence[str]
    natural_frequencies_hz: dict[str, float] = field(default_factory=dict)
    order: str = "3"
    measured_json: str | None = None  # a saved TrackingResult (JSON + arrays) to load
    simulated_json: str | None = None


@dataclass
class CaseOutput:
    run: str
    figures: list[FigurePNG]
    measured: dict[str, Any] | None  # the tracking JSON (computed here when none was written)
    simulated: dict[str, Any] | None
    warnings: list[str]


def _figure(width: float, height: float, layout: str | None = "constrained"):
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), dpi=DPI, layout=layout)


def png_bytes(fig) -> bytes:
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=DPI)
    return buffer.getvalue()


def plain_text():
    """A matplotlib rc context in which every label is drawn as given (no mathtext)."""
    import matplotlib

    return matplotlib.rc_context(PLAIN_TEXT)


def via_file(draw: Callable[[Path], Any]) -> bytes:
    """PNG bytes of a plotting function that writes to a path (the existing plot modules)."""
    with tempfile.TemporaryDirectory(prefix="torsion-figure-") as tmp:
        path = Path(tmp) / "figure.png"
        with plain_text():
            draw(path)
        return path.read_bytes()


# ---- per-case figures ------------------------------------------------------------------------


def tracked_for_figures(
    csv_path: str,
    tracking: dict[str, Any] | None,
    channels: Sequence[str] | None,
    saved: str | None = None,
):
    """The tracked run behind a figure: the saved result when its arrays hold the maps (a run is
    tracked once), else the run CSV tracked with the settings of its tracking JSON (defaults
    without one), maps on (:func:`torsion.ingest.tracking.saved.load_or_track`)."""
    from torsion.ingest.tracking.saved import load_or_track, saved_settings

    settings = saved_settings(tracking)
    if ((tracking or {}).get("settings") or {}).get("tracking"):
        settings = settings.with_(keep_waveforms=False)  # the figures draw the maps only
    keep = saved if saved and tracking and tracking.get("arrays") else None
    return load_or_track(
        csv_path,
        settings,
        keep,
        maps_for=channels or (),
        same_settings=False,
        reference=(tracking or {}).get("reference"),
    )


def render_case(job: CaseJob) -> CaseOutput:
    """The colormaps and order-cut comparison of one case; problems become warnings."""
    warnings: list[str] = []
    trackings: dict[str, dict[str, Any] | None] = {
        "measured": job.measured,
        "simulated": job.simulated,
    }
    results = _tracked_runs(job, trackings, warnings)
    figures = _colormaps(job, results, warnings)
    if trackings["measured"] or trackings["simulated"]:
        with plain_text():
            png = cut_comparison(
                trackings["measured"], trackings["simulated"], job.order, job.label
            )
        figures.append(
            FigurePNG(
                id=f"order-{job.order}-cuts",
                title=f"order {job.order} cuts",
                caption=(
                    f"Order {job.order} cut of every instrumented place against engine speed: "
                    "measured solid, simulated dashed, resonance peaks marked."
                ),
                png=png,
            )
        )
    return CaseOutput(job.run, figures, trackings["measured"], trackings["simulated"], warnings)


def _tracked_runs(job: CaseJob, trackings: dict, warnings: list[str]) -> dict[str, Any]:
    """The measured and simulated runs tracked for the figures (``{kind: result}``); a run
    without a tracking JSON is tracked here with default settings, its JSON put in
    ``trackings``."""
    results: dict[str, Any] = {}
    saved = {"measured": job.measured_json, "simulated": job.simulated_json}
    for kind, csv_path in (("measured", job.measured_csv), ("simulated", job.simulated_csv)):
        if csv_path is None:
            continue
        tracking = trackings[kind]
        try:
            # Without a tracking JSON every channel is tracked (cuts and resonances are needed);
            # with one, only the colormap places.
            places = None if tracking is None else job.colormap_places
            result = tracked_for_figures(csv_path, tracking, places, saved[kind])
        except (ValueError, OSError) as exc:
            warnings.append(f"{csv_path}: no colormap for {kind} run {job.run!r}: {exc}")
            continue
        result.run_name = f"{job.run} ({kind})"
        results[kind] = result
        if tracking is None:
            trackings[kind] = result.to_json_dict()
            warnings.append(
                f"{kind} run {job.run!r} had no tracking JSON: tracked by the report from "
                f"{csv_path} with default settings (order 3, 5 rpm steps, Hanning, peak)"
            )
    return results


def _colormaps(job: CaseJob, results: dict[str, Any], warnings: list[str]) -> list[FigurePNG]:
    """The frequency-rpm colormap of every colormap place and tracked run."""
    from torsion.reports.tracking_plots import frequency_colormap

    rpm_top = max(
        (float(np.max(r.reference_rpm)) for r in results.values() if len(r.reference_rpm)),
        default=2000.0,
    )
    top_hz = 1.15 * max(ORDER_LINES) * rpm_top / 60.0
    natural = [f for f in job.natural_frequencies_hz.values() if math.isfinite(f)]
    lines = ", ".join(f"{o:g}" for o in ORDER_LINES)
    frequencies = ", ".join(
        f"{k} {display_number(v)} Hz"  # as the figure labels them
        for k, v in job.natural_frequencies_hz.items()
    )
    figures: list[FigurePNG] = []
    for place in job.colormap_places:
        for kind, result in results.items():
            if place not in result.channels:
                warnings.append(f"{kind} run {job.run!r} has no channel {place!r} for a colormap")
                continue
            try:
                png = via_file(
                    lambda path, result=result, place=place: frequency_colormap(
                        result,
                        place,
                        path,
                        order_lines=ORDER_LINES,
                        natural_frequencies_hz=natural,
                        max_frequency_hz=top_hz,
                    )
                )
            except ValueError as exc:
                warnings.append(f"{kind} run {job.run!r}, {place}: no colormap: {exc}")
                continue
            figures.append(
                FigurePNG(
                    id=f"colormap-{kind}-{place}",
                    title=f"{place}: {kind}",
                    caption=(
                        f"{kind.capitalize()} frequency–rpm colormap of {place} ({job.label}); "
                        f"white dashed: orders {lines}; dotted: model natural frequencies "
                        f"{frequencies}."
                    ),
                    png=png,
                )
            )
    return figures


def cut_comparison(
    measured: dict[str, Any] | None,
    simulated: dict[str, Any] | None,
    order: str = "3",
    title: str = "",
) -> bytes:
    """Order cuts of every place from two tracking JSONs on one axis (Figures 9 and 15)."""
    # a fixed layout: this figure is drawn once per case, constrained layout would double its cost
    fig = _figure(8.0, 4.6, layout=None)
    fig.subplots_adjust(left=0.09, right=0.98, bottom=0.11, top=0.93)
    ax = fig.add_subplot()
    colours = [f"C{i}" for i in range(10)]
    amplitude = "peak"
    for i, place in enumerate(places_of(measured, simulated)):
        colour = colours[i % len(colours)]
        for tracking, style, kind in ((measured, "-", "measured"), (simulated, "--", "simulated")):
            cut = order_cut(tracking, place, order)
            if cut is None:
                continue
            amplitude = ((tracking or {}).get("settings") or {}).get("amplitude", amplitude)
            ax.plot(cut[0], cut[1], style, color=colour, lw=1.2, label=f"{place} ({kind})")
            r = resonance(tracking, place, order)
            if math.isfinite(r["critical_rpm"]) and math.isfinite(r["peak_amplitude_rpm"]):
                ax.plot(
                    [r["critical_rpm"]],
                    [r["peak_amplitude_rpm"]],
                    "o" if kind == "measured" else "s",
                    mfc="none",
                    color=colour,
                    ms=5,
                )
    ax.set_xlabel("engine speed [rpm]")
    ax.set_ylabel(f"order {order} speed fluctuation, {amplitude} [rpm]")
    ax.set_title(f"order {order} cuts — {title}", fontsize=10)
    ax.grid(True, alpha=0.3)
    if ax.lines:
        ax.legend(fontsize=7, ncol=2)
    return png_bytes(fig)


# ---- report-wide figures ---------------------------------------------------------------------


def table1_plot(rows: Iterable[dict[str, Any]]) -> bytes:
    """Resonant frequency against gear: measured, linear model, simulated (the study's Table 1)."""
    fig = _figure(8.0, 4.2)
    ax = fig.add_subplot()
    groups: dict[str, list[dict[str, Any]]] = {}
    for row in rows:
        groups.setdefault(f"{row['load'] or '?'} load, {row['throttle'] or '?'}", []).append(row)
    for i, (name, group) in enumerate(sorted(groups.items())):
        colour = f"C{i % 10}"
        group = sorted(group, key=lambda r: r["gear"] if r["gear"] is not None else 99)
        gears = [r["gear"] if r["gear"] is not None else math.nan for r in group]
        for key, style, what in (
            ("measured_hz", "o", "measured"),
            ("model_hz", "-", "model (linear)"),
            ("simulated_hz", "x", "simulated"),
        ):
            values = [number(r.get(key)) for r in group]
            if any(math.isfinite(v) for v in values):
                ax.plot(
                    gears,
                    values,
                    style,
                    color=colour,
                    ms=6,
                    mfc="none" if style == "o" else None,
                    label=f"{what}, {name}",
                )
    ax.set_xlabel("gear")
    ax.set_ylabel("resonant frequency (order 3) [Hz]")
    ax.set_title("Resonant frequency per gear: measurement and model")
    ax.grid(True, alpha=0.3)
    if ax.lines:
        ax.legend(fontsize=7)
    return png_bytes(fig)


def convergence_plot(convergence: dict[str, dict[str, list[float]]]) -> bytes:
    """Cost against iteration, one line per fit (log scale when every cost is positive)."""
    fig = _figure(7.0, 3.8)
    ax = fig.add_subplot()
    positive = True
    for fit, series in convergence.items():
        it = np.asarray(series.get("iteration", []), dtype=float)
        cost = np.asarray(series.get("cost", []), dtype=float)
        n = min(len(it), len(cost))
        if not n:
            continue
        ax.plot(it[:n], cost[:n], "o-", ms=3, label=fit or None, lw=1.8 if fit == "joint" else 1)
        finite = cost[np.isfinite(cost)]
        positive = positive and bool(len(finite)) and bool(np.all(finite > 0))
    if positive and ax.lines:
        ax.set_yscale("log")
    ax.set_xlabel("iteration")
    ax.set_ylabel("cost [-]")
    ax.set_title("Calibration convergence")
    ax.grid(True, alpha=0.3, which="both")
    if any(fit for fit in convergence) and ax.lines:
        ax.legend(fontsize=7, title="fit", title_fontsize=7)
    return png_bytes(fig)


def residual_plot(labels: Sequence[str], before_pct: Sequence[float], after_pct: Sequence[float]):
    """Frequency residual per case before and after calibration, in % of the target."""
    fig = _figure(8.0, 0.9 + 0.28 * max(len(labels), 3))
    ax = fig.add_subplot()
    y = np.arange(len(labels))
    ax.barh(y + 0.2, before_pct, height=0.4, label="before", color="0.65")
    ax.barh(y - 0.2, after_pct, height=0.4, label="after", color="C0")
    ax.set_yticks(y, labels, fontsize=7)
    ax.invert_yaxis()
    ax.axvline(0, color="k", lw=0.6)
    ax.set_xlabel("residual (model − target) / target [%]")
    ax.set_title("Calibration residuals per case")
    ax.grid(True, axis="x", alpha=0.3)
    ax.legend(fontsize=8)
    return png_bytes(fig)


def sigma_residual_plot(
    labels: Sequence[str], before: Sequence[float], after: Sequence[float], band: float = 3.0
):
    """Residual of every target before and after the fit, in the target's σ, with the ±``band``
    σ band the calibration's misfit rule uses (calib.diagnostics)."""
    fig = _figure(8.0, 0.9 + 0.26 * max(len(labels), 3))
    ax = fig.add_subplot()
    y = np.arange(len(labels))
    ax.axvspan(-band, band, color="C2", alpha=0.12, label=f"±{band:g} σ")
    ax.plot(before, y, "o", mfc="none", color="0.5", ms=5, label="before")
    ax.plot(after, y, "o", color="C0", ms=5, label="after")
    ax.set_yticks(y, labels, fontsize=7)
    ax.invert_yaxis()
    ax.axvline(0, color="k", lw=0.6)
    finite = [abs(v) for v in (*before, *after) if math.isfinite(v)]
    if finite and max(finite) > 20 * band:
        ax.set_xscale("symlog", linthresh=band)
    ax.set_xlabel("residual (model − measured) [σ of the target]")
    ax.set_title("Residual of every target, in σ")
    ax.grid(True, axis="x", alpha=0.3)
    ax.legend(fontsize=8, loc="lower right")
    return png_bytes(fig)


def correlation_plot(names: Sequence[str], matrix) -> bytes:
    """The free parameters' correlation matrix as a heatmap, each cell labelled."""
    m = np.asarray(matrix, dtype=float)
    n = len(names)
    size = 1.6 + 0.9 * n
    fig = _figure(size + 1.6, size)
    ax = fig.add_subplot()
    image = ax.imshow(m, cmap="RdBu_r", vmin=-1.0, vmax=1.0)
    for i in range(n):
        for j in range(n):
            ax.text(
                j,
                i,
                display_number(m[i, j], 2),
                ha="center",
                va="center",
                fontsize=8,
                color="w" if abs(m[i, j]) > 0.6 else "k",
            )
    ax.set_xticks(range(n), names, rotation=30, ha="right", fontsize=7)
    ax.set_yticks(range(n), names, fontsize=7)
    fig.colorbar(image, ax=ax, fraction=0.046, pad=0.04, label="correlation")
    ax.set_title("Correlation of the fitted parameters")
    return png_bytes(fig)


def render_cases(jobs: Sequence[CaseJob], workers: int | None = None):
    """Case figures, in a process pool when ``workers`` > 1. Returns a handle whose
    ``results()`` gives the outputs in job order; the caller draws report-wide figures while
    the pool works."""
    import multiprocessing
    import threading

    workers = workers or os.cpu_count() or 1
    workers = min(workers, len(jobs)) if jobs else 1
    if workers <= 1:
        return _Serial(jobs)
    # Workers are forked when this process runs no other thread (they start at once, the
    # imports already paid); forking a process with other threads (a rerun recording stream, a
    # dask client, a GUI) can deadlock the child, so then they are spawned (a fresh interpreter
    # each: slower to start, always safe).
    method = (
        "fork"
        if ("fork" in multiprocessing.get_all_start_methods() and threading.active_count() == 1)
        else "spawn"
    )
    from torsion.deploy import close_pool, pool_worker_start

    # workers ignore Ctrl-C (the command decides) and end with it, even when it is killed
    pool = ProcessPoolExecutor(
        max_workers=workers,
        mp_context=multiprocessing.get_context(method),
        initializer=pool_worker_start,
        initargs=(os.getpid(),),
    )
    try:
        futures = [pool.submit(render_case, job) for job in jobs]
    except BaseException:
        close_pool(pool, interrupted=True)
        raise
    return _Pooled(pool, futures, workers)


class _Serial:
    workers = 1

    def __init__(self, jobs):
        self.jobs = jobs

    def results(self, progress=None) -> list[CaseOutput]:
        out = []
        for job in self.jobs:
            out.append(render_case(job))
            if progress is not None:
                progress.step(job.run)
        return out

    def close(self, interrupted: bool = False) -> None:
        pass


class _Pooled:
    def __init__(self, pool, futures, workers: int):
        self.pool = pool
        self.futures = futures
        self.workers = workers

    def results(self, progress=None) -> list[CaseOutput]:
        """The outputs in job order; ``progress`` (a torsion.progress.Progress) steps as each
        case is drawn, in the order they finish."""
        from concurrent.futures import as_completed

        from torsion.deploy import close_pool

        try:
            if progress is not None:
                for future in as_completed(self.futures):
                    future.result()
                    progress.step()
            return [f.result() for f in self.futures]
        except KeyboardInterrupt:
            close_pool(self.pool, interrupted=True)  # cancel, a short grace, then end them
            raise
        finally:
            close_pool(self.pool, interrupted=False)  # a closed pool: returns at once

    def close(self, interrupted: bool = False) -> None:
        """End the pool without its results (the caller failed or was interrupted before
        asking for them)."""
        from torsion.deploy import close_pool

        close_pool(self.pool, interrupted)
