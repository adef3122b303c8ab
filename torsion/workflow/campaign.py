"""A whole campaign on the user's own manifest: ingest → track → calibrate → simulate → report.

As pvlib's ModelChain composes models, :func:`run_campaign` composes the layers below: it ingests
the manifest's logs, tracks every run once with one :class:`TrackingSettings` (the manifest's
``[tracking]`` table over the defaults), calibrates the free parameters the ``[calibration]``
table names, simulates every measured case under its own conditions (gear, load, throttle, start
and end speed, duration) with the calibrated parameters, tracks the simulations with the same
settings, and writes the report and the recording. The results folder is ``docs/results.md``;
every warning of the run is in its ``warnings.txt``, grouped by consequence
(:mod:`torsion.warning_kinds`).

Each stage records, when it ends, a ``<stage>/stage.json`` with a fingerprint of what it was made
from; ``resume=True`` skips a stage whose record matches (a stage that did not finish has no
record and is run again).

Manifest tables read here (the rest is ingest's)::

    [tracking]                        # TrackingSettings fields (torsion track's options)
    orders = [3]
    method = "vkf"

    [calibration]
    free = ["damper.main_stiffness", "damper.viscous_damping"]
    bounds = ["damper.main_stiffness=250:500 Nm/deg"]   # as torsion calibrate --bounds
    priors = []                                          # as --prior
    fidelity = "corrected"                               # as --fidelity (default)
    method = "lsq"
    params = "my_truck.toml"                             # parameter set (default: the preset)
    runs = ["g1[012]_full_wot_*", "t*_tipin_*"]          # calibrate on these runs only
    tracking = "map"                                     # how targets are read (default: the
                                                         # [tracking] method)
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from torsion.calib.result import CalibrationResult
from torsion.ingest.folder import IngestFolder, RunRow
from torsion.ingest.tracking.settings import TrackingSettings
from torsion.progress import Heartbeat, Progress

STAGES = ("ingest", "track", "calibrate", "simulate", "report")
CALIBRATION_KEYS = {
    "free",
    "bounds",
    "priors",
    "fidelity",
    "method",
    "params",
    "fits",
    "runs",
    "tracking",
    "orders",
}
# [tracking] over the tracking defaults: TrackingSettings' own (the map method), as torsion track
# and torsion calibrate; the sample manifest states method = "vkf" for its fast run-ups
DEFAULT_TRACKING = TrackingSettings()


def _order_hint(orders) -> str:
    """What to check when no run carries the tracked ``orders`` (engine orders)."""
    named = ", ".join(f"{o:g}" for o in orders)
    low = all(o < 1.0 for o in orders)
    what = (
        "The 3rd order's clutch mode (near 40-50 Hz) and the other engine-order resonances need"
        if not low
        else f"Order {named} at these speeds needs"
    )
    return (
        f"{what} pickup or encoder speed channels (declare them in the manifest's [[sensors]]): a "
        "CAN engine speed, sent about every 10-20 ms, carries only low orders. Check the ingest "
        "warnings (which channels carry which orders)"
        + (
            ", or track and calibrate lower orders: torsion run --orders, or [tracking] orders "
            "and [calibration] orders in the manifest."
            if not low
            else "."
        )
    )


class CampaignError(ValueError):
    """A campaign that cannot go on; the message names the file, run or table and the fix."""


@dataclass(frozen=True)
class CalibrationPlan:
    """What ``[calibration]`` asks for (``free`` empty: the defaults of ``torsion calibrate``)."""

    free: tuple[str, ...] = ()
    bounds: tuple[str, ...] = ()
    priors: tuple[str, ...] = ()
    fidelity: str = "corrected"  # torsion calibrate's default for measured runs
    method: str = "lsq"
    fits: str = "both"
    params: Path | None = None
    runs: tuple[str, ...] = ()  # shell patterns of run names: calibrate on those cases only
    tracking: str | None = None  # how calibration reads its targets (None: [tracking] method)
    orders: tuple[float, ...] = (3.0,)  # engine orders whose resonances are the targets

    def selects(self, run: str) -> bool:
        """Whether run ``run`` is one the calibration uses (``runs`` patterns; none: every)."""
        from fnmatch import fnmatchcase

        return not self.runs or any(fnmatchcase(run, p) for p in self.runs)


@dataclass(frozen=True)
class CampaignPlan:
    manifest: Path
    name: str
    tracking: TrackingSettings
    calibration: CalibrationPlan | None


@dataclass
class CampaignResult:
    out: Path
    runs: list[RunRow]
    timings: dict[str, float] = field(default_factory=dict)
    skipped: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    calibration: CalibrationResult | None = None
    report: Any = None
    warnings_file: Path | None = None  # every warning of the run, one a line


def _as_tuple(value: Any, where: str) -> tuple[str, ...]:
    if value is None:
        return ()
    if isinstance(value, str):
        return (value,)
    if isinstance(value, list) and all(isinstance(v, str) for v in value):
        return tuple(value)
    raise CampaignError(f"{where}: expected a text or a list of texts, found {value!r}")


def _orders(value: Any, where: str) -> tuple[float, ...]:
    from torsion.calib.targets import as_orders

    if isinstance(value, bool) or not isinstance(value, int | float | list):
        raise CampaignError(f"{where}: expected a number or a list of numbers, found {value!r}")
    try:
        return as_orders(value)
    except ValueError as exc:
        raise CampaignError(f"{where}: {exc}") from None


def load_plan(manifest_path: str | Path) -> CampaignPlan:
    """The campaign's plan from its manifest (the ``[tracking]`` and ``[calibration]`` tables)."""
    from torsion.fileio import read_toml

    path = Path(manifest_path)
    data = read_toml(path, CampaignError, "manifest")
    table = data.get("tracking") or {}
    if not isinstance(table, dict):
        raise CampaignError(f"{path}: [tracking] must be a table")
    try:
        tracking = TrackingSettings.from_table(table, f"{path}: [tracking]", DEFAULT_TRACKING)
    except ValueError as exc:
        raise CampaignError(str(exc)) from None
    calibration = None
    table = data.get("calibration")
    if table is not None:
        if not isinstance(table, dict):
            raise CampaignError(f"{path}: [calibration] must be a table")
        unknown = sorted(set(table) - CALIBRATION_KEYS)
        if unknown:
            raise CampaignError(
                f"{path}: [calibration]: unknown key(s) {', '.join(unknown)} (known: "
                f"{', '.join(sorted(CALIBRATION_KEYS))})"
            )
        where = f"{path}: [calibration]"
        params = table.get("params")
        calibration = CalibrationPlan(
            free=_as_tuple(table.get("free"), f"{where} free"),
            bounds=_as_tuple(table.get("bounds"), f"{where} bounds"),
            priors=_as_tuple(table.get("priors"), f"{where} priors"),
            fidelity=str(table.get("fidelity", "corrected")),
            method=str(table.get("method", "lsq")),
            fits=str(table.get("fits", "both")),
            params=(path.parent / params) if params else None,
            runs=_as_tuple(table.get("runs"), f"{where} runs"),
            tracking=str(table["tracking"]) if table.get("tracking") else None,
            orders=_orders(table.get("orders", 3.0), f"{where} orders"),
        )
    name = str((data.get("campaign") or {}).get("name") or path.stem)
    plan = CampaignPlan(path, name, tracking, calibration)
    _check_plan(plan)
    return plan


def _check_plan(plan: CampaignPlan) -> None:
    """What the manifest's [tracking] and [calibration] ask for, checked before any work: the
    tracking settings as tracking checks them, the free parameters, bounds and priors against
    the calibration's parameter set (a typo found after ingest and tracking costs minutes)."""
    from torsion.calib.errors import CalibrationError
    from torsion.ingest.tracking.errors import TrackingError
    from torsion.ingest.tracking.track import resolve_settings
    from torsion.model.errors import ParameterError

    where = f"{plan.manifest}: [tracking]"
    try:
        resolve_settings(plan.tracking)
    except TrackingError as exc:
        raise CampaignError(f"{where}: {exc}") from None
    cal = plan.calibration
    if cal is None:
        return
    where = f"{plan.manifest}: [calibration]"
    try:
        resolve_settings(plan.tracking.with_(method=cal.tracking or plan.tracking.method))
    except TrackingError as exc:
        raise CampaignError(f"{where} tracking: {exc}") from None
    from torsion.calib.free import apply_bounds, apply_priors, parse_free
    from torsion.model.params import load_parameters

    try:
        base = load_parameters(params_file=cal.params) if cal.params else load_parameters()
    except ParameterError as exc:
        raise CampaignError(f"{where} params: {exc}") from None
    if not cal.free:  # the defaults of torsion calibrate: bounds and priors are checked then
        return
    key = "free"
    try:
        free = parse_free(cal.free, base)
        key = "bounds"
        apply_bounds(free, cal.bounds)
        key = "priors"
        apply_priors(free, cal.priors)
    except (CalibrationError, ParameterError) as exc:
        text = str(exc)
        for option in ("--free", "--bounds", "--priors"):
            text = text.removeprefix(f"{option}: ").removeprefix(f"{option} ")
        raise CampaignError(f"{where} {key}: {text}") from None


def _fingerprint(*parts: Any) -> str:
    text = json.dumps(parts, sort_keys=True, default=str)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()[:20]


def _stage_done(folder: Path, fingerprint: str) -> bool:
    try:
        record = json.loads((folder / "stage.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return False
    return record.get("fingerprint") == fingerprint and record.get("status") == "done"


def _mark_done(folder: Path, fingerprint: str, elapsed_s: float) -> None:
    from torsion.fileio import write_text_atomic

    record = {"status": "done", "fingerprint": fingerprint, "elapsed_s": round(elapsed_s, 3)}
    write_text_atomic(folder / "stage.json", json.dumps(record) + "\n")


def _files_fingerprint(paths) -> list[tuple[str, int, int]]:
    out = []
    for p in paths:
        try:
            st = os.stat(p)
            out.append((str(p), st.st_size, st.st_mtime_ns))
        except OSError:
            out.append((str(p), -1, -1))
    return out


def track_job(job) -> str | None:
    """Track one speeds CSV with the given settings and save the result (pool job): ``None`` on
    success, else why the run cannot be tracked (the batch goes on)."""
    from torsion.ingest.tracking.batch import track_one

    csv_path, out, settings_dict = job
    return track_one(csv_path, out, TrackingSettings.from_dict(settings_dict)).error


def simulate_job(job) -> str | None:
    """Simulate one measured case under its own conditions and write the speeds CSV.

    Returns ``None`` on success, else why the case could not be simulated (the batch goes on).
    """
    from torsion.calib.targets import run_throttle
    from torsion.model.nonlinear import Scenario, Simulator
    from torsion.model.params import load_parameters
    from torsion.workflow.virtual_test import write_simulation_csv

    params_file, row, rate_hz, out = job
    params = load_parameters(params_file=params_file, load=row.load)
    start_rpm, end_rpm = row.start_rpm, row.end_rpm
    duration = row.duration_s
    throttle = run_throttle(row.text, f"run {row.run}")
    onset = row.onset()
    if onset is not None and onset.onset_rpm + 50.0 < end_rpm:
        # what the driver did (ingest.runs): steady at the speed before the pedal rise, the
        # measured ramp, then the run (as calibration's like-for-like predictions do)
        scenario = Scenario(
            kind="run_up",
            throttle=throttle,
            start_rpm=onset.onset_rpm,
            end_rpm=max(end_rpm, start_rpm + 200.0),
            end_time_s=onset.lead_s + duration + 4.0,
            ramp_s=onset.ramp_s,
        )
    else:
        scenario = Scenario(
            kind="run_up",
            throttle=throttle,
            start_rpm=min(650.0, start_rpm),
            end_rpm=max(end_rpm, start_rpm + 200.0),
            end_time_s=duration + 4.0,  # the tip-in before the run, then the run itself
        )
    try:
        result = Simulator(params, row.gear).run(scenario, rate_hz=rate_hz)
    except ValueError as exc:  # SimulationError and refused parameters: one case, not the batch
        return str(exc)
    write_simulation_csv(out, result)
    return None


def check_runs(runs: list[RunRow], runs_csv: Path) -> list[str]:
    """Which runs can be simulated and calibrated; raises when none can, naming each gap."""
    problems = []
    for r in runs:
        missing = r.missing_conditions()
        if missing:
            problems.append(
                f"run {r.run}: no {', no '.join(missing)}: set "
                + " and ".join(f"`{k}`" for k in missing)
                + " in the manifest's [[files]] (or [[runs]] by run name)"
            )
    if not runs:
        raise CampaignError(
            f"{runs_csv}: ingest found no acceleration run in these logs (a run is a held "
            "pedal with a rising engine speed; see the ingest warnings)"
        )
    if len(problems) == len(runs):
        raise CampaignError(f"{runs_csv}: no run can be simulated:\n  " + "\n  ".join(problems))
    return problems


def run_campaign(
    plan: CampaignPlan,
    out: str | Path,
    *,
    resume: bool = False,
    workers: int | None = None,
    recording: bool = True,
    quiet: bool = False,
    say: Callable[[str], None] = print,
) -> CampaignResult:
    """Run every stage of ``plan`` into ``out``; see the module doc."""
    from concurrent.futures import ProcessPoolExecutor

    chain = _Chain(plan, Path(out), resume, workers or os.cpu_count() or 1, quiet, say)
    # the compiled kernels of tracking and simulation, loaded (or, on the first run after an
    # install, compiled: ~9 s of CPU) in the background while ingest reads the logs
    from torsion.workflow.warm import start_warm_kernels

    warming = start_warm_kernels(("tracking", "simulate"))
    chain.ingest()
    from torsion.deploy import close_pool, pool_worker_start

    # workers ignore Ctrl-C (this process decides: cancel, a short grace, then end them)
    pool = ProcessPoolExecutor(
        max_workers=chain.workers, initializer=pool_worker_start, initargs=(os.getpid(),)
    )
    try:
        chain.track(pool)
        chain.calibrate(pool, warming)
        chain.simulate(pool)
    except BaseException as exc:
        close_pool(pool, interrupted=isinstance(exc, KeyboardInterrupt))
        raise
    close_pool(pool, interrupted=False)
    chain.report()
    if recording:
        chain.record()
    return chain.result


class _Chain:
    """One :func:`run_campaign` under way: its stages in order, each recording its fingerprint
    (what it was made from) so that ``resume`` skips a stage made from the same inputs."""

    def __init__(self, plan, out: Path, resume: bool, workers: int, quiet: bool, say):
        from torsion.ingest.manifest import load_manifest

        self.plan, self.out, self.resume, self.workers = plan, out, resume, workers
        self.quiet, self.say = quiet, say
        self.result = CampaignResult(out=out, runs=[])
        self.manifest = load_manifest(plan.manifest)
        self.tracking = plan.tracking.to_dict()
        self.ingest_dir = out / "ingest"
        self.tracking_dir = out / "tracking"
        self.calibration_dir = out / "calibration"
        self.simulation_dir = out / "simulation"
        self.params_file = plan.calibration.params if plan.calibration else None
        for stage_dir in (
            self.ingest_dir,
            self.tracking_dir,
            self.calibration_dir,
            self.simulation_dir,
            out / "report.html",
            out / "recording.rrd",
        ):
            if stage_dir.is_symlink():
                from torsion.errors import OutputError

                raise OutputError(
                    f"{stage_dir}: a symlink inside the results folder {out}; refusing to write "
                    "through it (it leads outside the folder): remove the link"
                )

    def stage(self, name: str, fingerprint: str, folder: Path) -> bool:
        """Whether stage ``name`` runs (not when ``resume`` finds it made from the same)."""
        if self.resume and _stage_done(folder, fingerprint):
            self.result.skipped.append(name)
            self.say(f"== {name}: finished before with the same inputs; skipped (--resume)")
            return False
        self.say(f"== {name}")
        return True

    def ingest(self) -> None:
        """1. ingest; the runs, and the run-ups that can be simulated (their conditions known)."""
        from torsion.ingest.pipeline import ingest_batch

        plan, result = self.plan, self.result
        files = [plan.manifest, *[f.path for f in self.manifest.files]]
        self.fp_ingest = _fingerprint(_files_fingerprint(files))
        t = time.perf_counter()
        if self.stage("ingest", self.fp_ingest, self.ingest_dir):
            summary = ingest_batch(self.manifest, self.ingest_dir, progress=not self.quiet)
            _mark_done(self.ingest_dir, self.fp_ingest, time.perf_counter() - t)
        else:
            summary = json.loads((self.ingest_dir / "summary.json").read_text(encoding="utf-8"))
        result.warnings += list(summary.get("warnings", []))  # each names its file already
        self.folder = folder = IngestFolder(self.ingest_dir)
        result.runs = runs = folder.runs
        result.timings["ingest"] = time.perf_counter() - t
        result.warnings += check_runs(runs, folder.runs_csv)
        # every run is tracked once (the report draws each from its saved result); run-ups are
        # simulated; tip-in tests carry the shuffle, which calibration reads from them itself
        # (ingest/shuffle.py)
        self.run_ups = [r for r in runs if not r.is_tip_in]
        if not self.run_ups:
            raise CampaignError(
                f"{folder.runs_csv}: only tip-in tests were found; the chain needs "
                "acceleration run-ups (a held pedal with a rising engine speed)"
            )
        self.usable = [r for r in self.run_ups if not r.missing_conditions()]

    def track(self, pool) -> None:
        """2. track every run once."""
        result, tracking_dir = self.result, self.tracking_dir
        self.fp_track = _fingerprint(self.fp_ingest, self.tracking)
        t = time.perf_counter()
        if self.stage("track", self.fp_track, tracking_dir):
            tracking_dir.mkdir(parents=True, exist_ok=True)
            jobs = [
                (self.folder.run_csv(r.run), tracking_dir / f"{r.run}.json", self.tracking)
                for r in result.runs
            ]
            failed, untracked = [], set()
            with Progress("track", len(jobs), self.quiet) as bar:
                for job, error in zip(jobs, pool.map(track_job, jobs), strict=True):
                    name = job[1].stem
                    bar.step(name + (" (not tracked)" if error else ""))
                    if error:
                        failed.append(f"run {name}: not tracked: {error}")
                        untracked.add(name)
            result.warnings += failed
            if all(r.run in untracked for r in self.run_ups):
                raise CampaignError(
                    f"{self.ingest_dir}: no run could be tracked with orders "
                    f"{', '.join(f'{o:g}' for o in self.plan.tracking.orders)}:\n  "
                    + "\n  ".join(failed[:10])
                    + "\n"
                    + _order_hint(self.plan.tracking.orders)
                )
            _mark_done(tracking_dir, self.fp_track, time.perf_counter() - t)
        result.timings["track"] = time.perf_counter() - t

    def calibrate(self, pool, warming) -> None:
        """3. calibrate (when the plan has a [calibration] table); the parameter file after."""
        from torsion.model.params import load_parameters

        plan, result = self.plan, self.result
        base_file = self.params_file
        if plan.calibration is not None:
            self.params_file = self.calibration_dir / "parameters.toml"
            fp_cal = _fingerprint(
                self.fp_track, plan.calibration, _files_fingerprint([base_file or ""])
            )
            t = time.perf_counter()
            if self.stage("calibrate", fp_cal, self.calibration_dir):
                _await_kernels(warming, self.say)
                result.calibration = _calibrate(
                    plan,
                    self.ingest_dir,
                    self.calibration_dir,
                    pool,
                    self.say,
                    self.quiet,
                    self.workers,
                    self.tracking_dir,
                )
                _mark_done(self.calibration_dir, fp_cal, time.perf_counter() - t)
            else:
                result.calibration = CalibrationResult.load(self.calibration_dir)
            result.warnings += [f"calibration: {w}" for w in result.calibration.warnings]
            result.timings["calibrate"] = time.perf_counter() - t
        load_parameters(params_file=self.params_file)  # a bad parameter file fails here, named

    def simulate(self, pool) -> None:
        """4. simulate every usable case like its run, and track it with the same settings."""
        result, folder = self.result, self.simulation_dir
        self.fp_sim = _fingerprint(
            self.fp_track, _files_fingerprint([self.params_file or "preset"])
        )
        t = time.perf_counter()
        if self.stage("simulate", self.fp_sim, folder):
            folder.mkdir(parents=True, exist_ok=True)
            rate = float(self.manifest.speed_rate_hz)
            params = self.params_file and str(self.params_file)
            jobs = [(params, r, rate, folder / f"{r.run}.csv") for r in self.usable]
            simulated = []
            with Progress("simulate", len(jobs), self.quiet) as bar:
                for job, error in zip(jobs, pool.map(simulate_job, jobs), strict=True):
                    name = job[-1].stem
                    bar.step(name + (" (failed)" if error else ""))
                    if error:
                        result.warnings.append(f"run {name}: not simulated: {error}")
                    else:
                        simulated.append(job)
            jobs = [(j[-1], j[-1].with_suffix(".json"), self.tracking) for j in simulated]
            with Progress("track simulated", len(jobs), self.quiet) as bar:
                for job, error in zip(jobs, pool.map(track_job, jobs), strict=True):
                    bar.step(job[0].stem + (" (not tracked)" if error else ""))
                    if error:
                        result.warnings.append(f"simulated run {job[0].stem}: not tracked: {error}")
            _mark_done(folder, self.fp_sim, time.perf_counter() - t)
        result.timings["simulate"] = time.perf_counter() - t

    def report(self) -> None:
        """5. the report (skipped under --resume when made from the same stages); then every
        warning of the run in one file beside it."""
        from torsion import __version__
        from torsion.reports.report.html import warning_texts

        result = self.result
        self.fp_report = _fingerprint(
            "report",
            self.fp_sim,
            __version__,
            _files_fingerprint([self.calibration_dir / "calibration.json"]),
        )
        t = time.perf_counter()
        result.report = _report(
            self.out, self.fp_report, self.resume, self.workers, self.quiet, self.say
        )
        if result.report.seconds:
            result.timings["report"] = time.perf_counter() - t
        else:
            result.skipped.append("report")
        texts = warning_texts(result.report.context)
        result.warnings = list(dict.fromkeys(result.warnings + texts))
        result.warnings_file = _write_warnings(self.out, result.warnings)

    def record(self) -> None:
        """The recording (skipped under --resume when made from the same report)."""
        out, result = self.out, self.result
        t = time.perf_counter()
        record = out / "recording.stage.json"
        fp_recording = _fingerprint("recording", self.fp_report)
        if (
            self.resume
            and (out / "recording.rrd").is_file()
            and _record_matches(record, fp_recording)
        ):
            result.skipped.append("recording")
            self.say("== recording: made before from the same results; skipped (--resume)")
            return
        self.say("== recording")
        from torsion.reports.recording import record_results

        record_results(out, out / "recording.rrd")
        _write_record(record, {"fingerprint": fp_recording, "status": "done"})
        result.timings["recording"] = time.perf_counter() - t


def _record_matches(path: Path, fingerprint: str) -> dict | None:
    """The stage record at ``path`` when it is done with ``fingerprint``, else ``None``."""
    try:
        record = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    ok = record.get("fingerprint") == fingerprint and record.get("status") == "done"
    return record if ok else None


def _write_record(path: Path, record: dict) -> None:
    from torsion.fileio import write_text_atomic

    write_text_atomic(path, json.dumps(record) + "\n")


def _report(out: Path, fingerprint: str, resume: bool, workers: int, quiet: bool, say):
    """Write the report, or under ``resume`` keep the one made from the same stages (its
    counts and warnings are in ``report.stage.json``)."""
    from torsion.reports.report.html import ReportStats, write_report

    path, record_path = out / "report.html", out / "report.stage.json"
    record = _record_matches(record_path, fingerprint) if resume and path.is_file() else None
    if record is not None:
        say("== report: made before from the same results; skipped (--resume)")
        return ReportStats(
            path=path,
            cases=int(record["cases"]),
            figures=int(record["figures"]),
            bytes=path.stat().st_size,
            seconds=0.0,
            warnings=int(record["n_warnings"]),
            context={"warnings": record["warnings"]},
        )
    say("== report")
    # titled by the campaign's name (ingest's summary of the manifest)
    stats = write_report(out, path, workers=workers, progress=not quiet)
    _write_record(
        record_path,
        {
            "status": "done",
            "fingerprint": fingerprint,
            "cases": stats.cases,
            "figures": stats.figures,
            "n_warnings": stats.warnings,
            "warnings": stats.context.get("warnings") or {},
        },
    )
    return stats


def _await_kernels(warming, say) -> None:
    """Wait for the background kernel warm-up (:func:`torsion.workflow.warm.start_warm_kernels`)
    before the calibration's workers start: else each would compile the integrator itself."""
    if warming is None or warming.poll() is not None:
        return
    started = time.perf_counter()
    say("   loading the compiled kernels (the first run after an install compiles them once)")
    warming.wait()
    say(f"   kernels ready ({time.perf_counter() - started:.1f} s)")


def _write_warnings(out: Path, warnings: list[str]) -> Path:
    """Every warning of the run, grouped as the console groups them (torsion.warning_kinds):
    the result warnings, then the data warnings, then the notes, each group under a ``#`` line
    with its counts per category, one warning a line, ``[category]`` first."""
    from torsion.fileio import write_text_atomic
    from torsion.warning_kinds import RESULT, group

    lines = []
    for kinds in group(warnings):
        why = " (each changed a result)" if kinds.kind == RESULT else ""
        lines.append(f"# {kinds.headline()}{why}")
        lines += [f"[{item.category}] {item.text}" for item in kinds.items]
    path = out / "warnings.txt"
    write_text_atomic(path, "".join(f"{line}\n" for line in lines))
    return path


def _calibrate(
    plan: CampaignPlan,
    ingest_dir: Path,
    out: Path,
    pool,
    say,
    quiet: bool,
    workers: int,
    tracked: Path | None = None,
) -> CalibrationResult:
    """Calibrate from the ingest folder; ``tracked``: the track stage's saved results, reused
    where the calibration tracks with the same settings (track once)."""
    from torsion.calib.campaign import Reporter, Settings, calibrate
    from torsion.calib.targets import as_orders, targets_from_campaign
    from torsion.model.params import load_parameters

    cal = plan.calibration
    assert cal is not None
    base = load_parameters(params_file=cal.params) if cal.params else load_parameters()
    method = cal.tracking or plan.tracking.method

    wanted = cal.selects  # the [calibration] runs only: the others are not tracked

    # the campaign's one [tracking], with the calibration's orders and method: every other
    # field as the track stage had it, so its saved results are reused (track once)
    tracking = plan.tracking.with_(orders=as_orders(cal.orders), method=method)
    targets = targets_from_campaign(
        ingest_dir, base, tracking, mapper=pool.map, tracked=tracked, only=wanted
    )
    if cal.runs:
        every = targets

        def chosen(observation) -> bool:
            runs = every.case(observation.case).runs
            return any(cal.selects(r) for r in runs)

        targets = every.select(chosen)
        if not targets.observations:
            names = sorted({r for c in every.cases for r in c.runs})
            raise CampaignError(
                f"{plan.manifest}: [calibration] runs {list(cal.runs)} match no run with targets "
                f"(runs with targets: {', '.join(names) or 'none'})"
            )
    if not targets.observations:
        raise CampaignError(
            f"{ingest_dir}: no calibration target in these runs. " + _order_hint(cal.orders)
        )
    settings = Settings(
        method=cal.method,
        fidelity=cal.fidelity,
        fits=cal.fits,
        tracking=method,
        quiet=quiet,
        workers=workers,
    )
    report = Reporter(quiet, prefix="   calibrate")
    # the calibration reports per outer iteration (tens of seconds apart): a line every 10 s
    with Heartbeat("   calibrate", 10.0, quiet):
        result = calibrate(
            base, targets, out, list(cal.free), list(cal.bounds), list(cal.priors), settings, report
        )
    if math.isfinite(result.chi2_per_dof):
        say(f"   calibration: χ²/dof {result.chi2_per_dof:.3g}")
    return result
