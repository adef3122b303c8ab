"""rerun recordings: every signal of a campaign, a simulation or a calibration, to explore.

Written with rerun-sdk 0.41 to an ``.rrd`` file, no viewer spawned, no socket opened
(``RecordingStream.save``); the file is written beside its target and renamed into place when
complete, so a reader never sees half a recording. Open one with ``rerun FILE.rrd``.

Recordings are for display: a campaign's speeds and fluctuations are low-passed and decimated to
a display rate that keeps the tracked orders over the run's speed range
(:func:`display_rate_hz`), and every series is stored at float32 precision (the colormaps as
float32 tensors; rerun's ``Scalar`` component is a float64, so the scalars are rounded to float32
values, which the RRD's LZ4 chunks compress). The file gets the mode of the HTML report (0666
less the umask), written through :func:`torsion.fileio.atomic_path`.

Timelines: ``time`` (seconds since the start of the run, a duration), ``engine_rpm`` (the
reference speed's slow trend, rounded to 1 rpm, a sequence: a run-up is monotonic in it) and
``iteration`` (calibration). Series are logged column-wise (``rr.send_columns``). Entity paths are
listed in ``docs/recording.md``. Speeds and fluctuations are in rpm, each place in its own shaft;
fluctuation = speed − its slow trend (the 2 Hz zero-phase low-pass of the tracking).

Entry points: :func:`record_results` (``torsion report --rrd``), :func:`record_simulation`
(``torsion simulate --rrd``), :func:`record_calibration` (``torsion calibrate --rrd``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import numpy as np

APPLICATION_ID = "torsion_workbench"
DEFAULT_MAX_RATE_HZ = None  # campaign recordings: the display rate of each run's tracked orders
# the display band: the highest tracked order at the run's highest speed, with a margin for the
# low-pass's transition band; never below the 50 Hz that shows the clutch mode of any truck
DISPLAY_ORDER_MARGIN = 1.25
DISPLAY_MIN_BAND_HZ = 50.0
SPEED_DISPLAY_BAND_HZ = 20.0  # speeds show the run-up: 10 × the tracking's 2 Hz trend cutoff
DISPLAY_FALLBACK_ORDER = 9.0  # a run with no tracking: the engine orders a 6-cylinder excites
TREND_CUTOFF_HZ = 2.0  # as ingest.tracking (DEFAULT_TREND_CUTOFF_HZ)
PLACE_COLOURS = {
    "flywheel": (31, 119, 180),
    "gearbox_input": (255, 127, 14),
    "gearbox_output": (44, 160, 44),
    "middle_axle": (214, 39, 40),
    "rear_axle": (148, 103, 189),
}
KIND_WIDTH = {"measured": 1.5, "simulated": 1.0}


def part(name: Any) -> str:
    """One entity-path part from any name (a channel from a log may hold ``/`` or spaces)."""
    import rerun as rr

    return rr.escape_entity_path_part(str(name))


def display_rate_hz(orders, max_rpm: float) -> float:
    """The sample rate a recording needs to show ``orders`` up to ``max_rpm``: 2.5 × the display
    band (the highest order's frequency × :data:`DISPLAY_ORDER_MARGIN`, at least
    :data:`DISPLAY_MIN_BAND_HZ`), so the anti-alias low-pass at 0.8 × the new Nyquist frequency
    passes the band (``_decimate``)."""
    orders = [float(o) for o in orders or () if math.isfinite(float(o)) and float(o) > 0]
    top = max(orders) if orders else DISPLAY_FALLBACK_ORDER
    rpm = max_rpm if math.isfinite(max_rpm) and max_rpm > 0 else 2500.0
    band = max(DISPLAY_MIN_BAND_HZ, DISPLAY_ORDER_MARGIN * top * rpm / 60.0)
    return band / 0.4


def _display(values: np.ndarray) -> np.ndarray:
    """Values at float32 precision (what a plot can show); see the module doc."""
    return np.asarray(values, dtype=np.float32)


@contextmanager
def _recording(path: str | Path, name: str) -> Iterator[Any]:
    """A recording stream saving to a temporary file that replaces ``path`` once complete
    (:func:`torsion.fileio.atomic_path`: the umask's mode, journaled in a results stage)."""
    import rerun as rr

    from torsion.fileio import atomic_path

    with atomic_path(path) as tmp:
        rec = rr.RecordingStream(APPLICATION_ID, send_properties=True)
        try:
            rec.save(str(tmp))
            rec.send_recording_name(name)
            yield rec
            rec.flush()
        finally:
            rec.disconnect()  # writes the footer and closes the file


def _text(rec, entity: str, payload: Any, markdown: bool = False) -> None:
    import rerun as rr

    if markdown:
        rec.log(
            entity, rr.TextDocument(str(payload), media_type=rr.MediaType.MARKDOWN), static=True
        )
    else:
        text = payload if isinstance(payload, str) else json.dumps(payload, indent=1, default=str)
        rec.log(entity, rr.TextDocument(text, media_type=rr.MediaType.TEXT), static=True)


def _style(rec, entity: str, name: str, colour=None, width: float = 1.0) -> None:
    import rerun as rr

    kwargs: dict[str, Any] = {"names": name, "widths": width}
    if colour is not None:
        kwargs["colors"] = [colour]
    rec.log(entity, rr.SeriesLines(**kwargs), static=True)


def _decimate(time_s: np.ndarray, values: dict[str, np.ndarray], max_rate_hz: float | None):
    """Low-pass (zero-phase, 0.8 × the new Nyquist) and keep every k-th sample when the rate
    exceeds ``max_rate_hz``; recordings of long 51.2 kHz runs stay small."""
    if len(time_s) < 2 or not max_rate_hz:
        return time_s, values
    rate = (len(time_s) - 1) / (time_s[-1] - time_s[0])
    k = math.ceil(rate / max_rate_hz - 1e-9)
    if k <= 1:
        return time_s, values
    from scipy.signal import butter, sosfiltfilt

    sos = butter(8, 0.8 / k, output="sos")
    padlen = min(3 * 2 * len(sos), len(time_s) - 1)
    out = {n: sosfiltfilt(sos, v, padlen=padlen)[::k] for n, v in values.items()}
    return time_s[::k], out


def _trend(speed: np.ndarray, rate_hz: float) -> np.ndarray:
    from torsion.ingest.tracking.fluctuation import speed_trend

    return speed_trend(np.asarray(speed, dtype=float), rate_hz, TREND_CUTOFF_HZ)


def log_speeds(
    rec,
    root: str,
    kind: str,
    time_s: np.ndarray,
    speeds_rpm: Mapping[str, np.ndarray],
    reference: str | None = None,
    max_rate_hz: float | None = None,
    orders=None,
) -> list[str]:
    """Speed and fluctuation of every place: ``{root}/speed/{place}/{kind}`` and
    ``{root}/fluctuation/{place}/{kind}``, on ``time`` and ``engine_rpm``. Returns the paths.

    At most ``max_rate_hz``; with ``orders`` (and no ``max_rate_hz``) the fluctuations at the
    display rate of those orders over the run's speed range (:func:`display_rate_hz`) and the
    speeds, which show the run-up, at 2.5 × :data:`SPEED_DISPLAY_BAND_HZ`."""
    import rerun as rr

    time_s = np.asarray(time_s, dtype=float)
    if len(time_s) < 16 or not speeds_rpm:
        return []
    rate = (len(time_s) - 1) / (time_s[-1] - time_s[0])
    speeds = {p: np.asarray(v, dtype=float) for p, v in speeds_rpm.items()}
    trends = {p: _trend(v, rate) for p, v in speeds.items()}
    reference = reference if reference in speeds else next(iter(speeds))
    speed_rate = fluctuation_rate = max_rate_hz
    if max_rate_hz is None and orders is not None:
        # the run-up view needs the speed's slow part only; the orders are in the fluctuation
        fluctuation_rate = display_rate_hz(orders, float(np.nanmax(trends[reference])))
        speed_rate = SPEED_DISPLAY_BAND_HZ / 0.4
    paths = []
    for what, rate_hz, series in (
        ("speed", speed_rate, speeds),
        ("fluctuation", fluctuation_rate, {p: speeds[p] - trends[p] for p in speeds}),
    ):
        t, series = _decimate(time_s - time_s[0], {**series, "": trends[reference]}, rate_hz)
        engine_rpm = np.round(series.pop("")).astype(np.int64)
        indexes = [
            rr.TimeColumn("time", duration=t),
            rr.TimeColumn("engine_rpm", sequence=engine_rpm),
        ]
        for place, values in series.items():
            entity = f"{root}/{what}/{part(place)}/{kind}"
            _style(
                rec,
                entity,
                f"{place} {what} ({kind}) [rpm]",
                PLACE_COLOURS.get(place),
                KIND_WIDTH.get(kind, 1.0),
            )
            rec.send_columns(
                entity, indexes=indexes, columns=rr.Scalars.columns(scalars=_display(values))
            )
            paths.append(entity)
    return paths


def log_tracking(rec, root: str, kind: str, tracking: Mapping[str, Any]) -> list[str]:
    """Order cuts from a tracking JSON: ``{root}/order_{o}/{place}/{kind}`` on ``engine_rpm``."""
    import rerun as rr

    paths = []
    for place, channel in (tracking.get("channels") or {}).items():
        for order, entry in ((channel or {}).get("orders") or {}).items():
            cut = (entry or {}).get("cut") or {}
            rpm = np.asarray([math.nan if v is None else v for v in cut.get("rpm") or []], float)
            amp = [math.nan if v is None else v for v in cut.get("amplitude_rpm") or []]
            amp = np.asarray(amp, dtype=float)
            keep = np.isfinite(rpm) & np.isfinite(amp)
            if len(rpm) != len(amp) or not np.any(keep):
                continue
            entity = f"{root}/order_{part(order)}/{part(place)}/{kind}"
            unit = entry.get("amplitude", "peak")
            _style(
                rec,
                entity,
                f"{place} order {order} ({kind}) [rpm, {unit}]",
                PLACE_COLOURS.get(place),
                KIND_WIDTH.get(kind, 1.0),
            )
            rec.send_columns(
                entity,
                indexes=[
                    rr.TimeColumn("engine_rpm", sequence=np.round(rpm[keep]).astype(np.int64))
                ],
                columns=rr.Scalars.columns(scalars=_display(amp[keep])),
            )
            paths.append(entity)
    return paths


def log_colormaps(rec, root: str, kind: str, result, places=None) -> list[str]:
    """Frequency–rpm maps of a :class:`~ingest.tracking.TrackingResult` as tensors
    ``{root}/colormap/{place}/{kind}`` (rows frequency in Hz, columns the rpm increments, values
    in the tracking's amplitude format, rpm), with their axes as a text document beside."""
    import rerun as rr

    paths = []
    amplitude = result.settings.get("amplitude", "peak")
    correction = result.settings.get("correction", "amplitude")
    for place, channel in result.channels.items():
        fmap = channel.frequency_map
        if fmap is None or (places is not None and place not in places) or not len(fmap.rpm):
            continue
        values = fmap.values(amplitude, correction, False)  # (rpm, frequency)
        top = min(len(fmap.axis), int(np.searchsorted(fmap.axis, 400.0)) + 1)
        entity = f"{root}/colormap/{part(place)}/{kind}"
        rec.log(
            entity,
            rr.Tensor(
                np.ascontiguousarray(values[:, :top].T[::-1], dtype=np.float32),
                dim_names=("frequency_hz (descending)", "engine_rpm"),
            ),
            static=True,
        )
        _text(
            rec,
            f"{entity}/axes",
            {
                "rows": "frequency [Hz], highest first",
                "frequency_hz": [float(fmap.axis[top - 1]), float(fmap.axis[0])],
                "frequency_step_hz": float(fmap.resolution),
                "columns": f"{result.reference} speed [rpm]",
                "rpm": [float(fmap.rpm[0]), float(fmap.rpm[-1])],
                "values": f"speed fluctuation, {amplitude} [rpm], {fmap.window} window, "
                f"{correction} correction",
            },
        )
        paths.append(entity)
    return paths


def tracked_orders(tracking: Mapping[str, Any] | None) -> list[float]:
    """The orders of a tracking JSON (its settings, else its channels' order keys)."""
    if not tracking:
        return []
    orders = (tracking.get("settings") or {}).get("orders")
    if not orders:
        orders = {
            o
            for channel in (tracking.get("channels") or {}).values()
            for o in ((channel or {}).get("orders") or {})
        }
    out = []
    for o in orders or ():
        try:
            out.append(float(o))
        except (TypeError, ValueError):
            continue
    return out


def _tracking_dict(tracking) -> dict[str, Any] | None:
    if tracking is None:
        return None
    if isinstance(tracking, Mapping):
        return dict(tracking)
    return tracking.to_json_dict()


def record_simulation(result, path: str | Path, tracking=None) -> Path:
    """Record one :class:`~model.nonlinear.SimulationResult` (and its tracking, a
    ``TrackingResult`` or a tracking JSON dict) to ``path``; entities under ``/simulation``."""
    import rerun as rr

    root = "simulation"
    name = f"simulation gear {result.gear}, {result.load_kg:.0f} kg, {result.scenario.kind}"
    with _recording(path, name) as rec:
        speeds = result.place_speeds() or dict(result.speeds_rpm)
        log_speeds(rec, root, "simulated", result.time_s, speeds, "flywheel")
        t = np.asarray(result.time_s, dtype=float) - float(result.time_s[0])
        rate = result.rate_hz
        engine = np.round(_trend(result.place("flywheel"), rate)).astype(np.int64)
        indexes = [rr.TimeColumn("time", duration=t), rr.TimeColumn("engine_rpm", sequence=engine)]
        for key, label, values in (
            ("throttle", "throttle [-]", result.throttle),
            ("engine_torque", "engine torque [N m]", result.engine_torque_nm),
            ("clutch_torque", "clutch torque [N m]", result.clutch_torque_nm),
            ("damper_twist", "damper twist [deg]", result.damper_twist_deg),
            ("clutch_stuck", "clutch stuck [0/1]", np.asarray(result.clutch_stuck, dtype=float)),
        ):
            values = np.asarray(values, dtype=float)
            if values.shape != t.shape:
                continue
            entity = f"{root}/signals/{key}"
            _style(rec, entity, label)
            rec.send_columns(
                entity, indexes=indexes, columns=rr.Scalars.columns(scalars=_display(values))
            )
        s = result.scenario
        _text(
            rec,
            f"{root}/metadata",
            {
                "gear": result.gear,
                "load_kg": result.load_kg,
                "scenario": {k: getattr(s, k) for k in s.__dataclass_fields__},
                "status": result.status,
                "step_s": result.step_s,
                "output_rate_hz": rate,
                "places": result.places,
                "energy_j": result.energy_j,
                "energy_balance": result.energy_balance,
                "wall_time_s": result.wall_time_s,
                "metadata": result.metadata,
            },
        )
        data = _tracking_dict(tracking)
        if data is not None:
            log_tracking(rec, root, "simulated", data)
            _text(rec, f"{root}/tracking", {k: data.get(k) for k in ("settings", "warnings")})
            if not isinstance(tracking, Mapping):
                log_colormaps(rec, root, "simulated", tracking)
    return Path(path)


def log_calibration(rec, calibration_dir: str | Path, root: str = "calibration") -> list[str]:
    """Convergence (``{root}/cost``, ``{root}/parameters/{key}`` on ``iteration``), the estimates
    and the per-case residuals of a calibration folder. Returns the paths logged."""
    import rerun as rr

    from .report.results import number, read_convergence, read_csv_rows, read_json

    folder = Path(calibration_dir)
    warnings: list[str] = []
    paths = []
    for fit, series in read_convergence(folder / "convergence.csv", warnings).items():
        iteration = np.asarray(series["iteration"], dtype=float)
        ok = np.isfinite(iteration)
        index = [rr.TimeColumn("iteration", sequence=iteration[ok].astype(np.int64))]
        leaf = f"/{part(fit)}" if fit else ""
        for column, values in series.items():
            if column == "iteration":
                continue
            values = np.asarray(values, dtype=float)[ok]
            if column in ("cost", "evaluations"):
                entity = f"{root}/{column}{leaf}"
            else:
                entity = f"{root}/parameters/{part(column)}{leaf}"
            _style(rec, entity, f"{column} ({fit})" if fit else column)
            rec.send_columns(entity, indexes=index, columns=rr.Scalars.columns(scalars=values))
            paths.append(entity)
    calib = read_json(folder / "calibration.json", warnings) or {}
    lines = [f"# Calibration\n\nmethod: {calib.get('method', '–')}, cost: {calib.get('cost', '–')}"]
    params = calib.get("parameters") or {}
    if params:
        lines += [
            "",
            "| parameter | unit | bounds | initial | estimate | standard error |",
            "|---|---|---|---|---|---|",
        ]
        for key, e in params.items():
            e = e if isinstance(e, dict) else {"value": e}
            lines.append(
                f"| {key} | {e.get('unit', '')} | {e.get('bounds', '')} | {e.get('initial', '')} "
                f"| {e.get('value', '')} | {e.get('stderr', '')} |"
            )
    if warnings:
        lines += ["", "## Warnings", *[f"- {w}" for w in warnings]]
    _text(rec, f"{root}/summary", "\n".join(lines), markdown=True)
    paths.append(f"{root}/summary")
    cases = calib.get("cases")
    if not isinstance(cases, list) or not cases:
        cases = read_csv_rows(folder / "cases.csv", warnings)
    rows = [c for c in cases if isinstance(c, dict)]
    if rows:
        for when in ("before", "after"):
            residual = []
            for c in rows:
                target, value = number(c.get("target_hz")), number(c.get(f"{when}_hz"))
                residual.append(100.0 * (value - target) / target if target else math.nan)
            entity = f"{root}/residual_pct/{when}"
            rec.log(entity, rr.BarChart(np.asarray(residual, dtype=float)), static=True)
            paths.append(entity)
        _text(rec, f"{root}/cases", rows)
        paths.append(f"{root}/cases")
    paths += log_posterior(rec, folder, calib, root)
    return paths


def log_posterior(rec, folder: Path, calib: dict, root: str) -> list[str]:
    """The posterior of ``torsion calibrate --posterior``: the corner plot (``{root}/posterior/
    corner``), the samples of each free parameter (``{root}/posterior/{name}`` on ``sample``)
    and the misfit warnings (``{root}/misfit``)."""
    import rerun as rr

    from .posterior_plots import corner_png, load_posterior

    paths = []
    misfit = calib.get("misfit") or []
    if misfit:
        _text(rec, f"{root}/misfit", "\n".join(f"- {m}" for m in misfit), markdown=True)
        paths.append(f"{root}/misfit")
    post = load_posterior(folder)
    if post is None:
        return paths
    png = corner_png(folder)
    if png is not None:
        rec.log(
            f"{root}/posterior/corner",
            rr.EncodedImage(contents=png, media_type="image/png"),
            static=True,
        )
        paths.append(f"{root}/posterior/corner")
    samples = post["samples"]
    index = [rr.TimeColumn("sample", sequence=np.arange(len(samples), dtype=np.int64))]
    for j, name in enumerate(post["names"]):
        entity = f"{root}/posterior/{part(name)}"
        rec.send_columns(entity, indexes=index, columns=rr.Scalars.columns(scalars=samples[:, j]))
        paths.append(entity)
    return paths


def record_calibration(calibration_dir: str | Path, path: str | Path) -> Path:
    """Record a calibration folder (``calibration.json``, ``cases.csv``, ``convergence.csv``)."""
    folder = Path(calibration_dir)
    if not folder.is_dir():
        raise FileNotFoundError(f"{folder}: no such calibration folder")
    with _recording(path, f"calibration {folder}") as rec:
        log_calibration(rec, folder)
    return Path(path)


def log_modal(rec, modal, root: str) -> list[str]:
    """Mode shapes as bar charts over the inertias (``{root}/mode_{n}_{kind}/shape``), the
    strain-energy matrix as a tensor (springs × modes) and the frequencies as a table."""
    import rerun as rr

    paths = []
    lines = [
        f"inertias: {', '.join(modal.inertia_names)}",
        "",
        "| mode | frequency [Hz] | kind | damping ratio [%] |",
        "|---|---|---|---|",
    ]
    for r in range(len(modal.frequencies_hz)):
        lines.append(
            f"| {r + 1} | {modal.frequencies_hz[r]:.3f} | {modal.kinds[r]} "
            f"| {100 * modal.damping_ratios[r]:.2f} |"
        )
        if modal.rigid[r]:
            continue
        entity = f"{root}/mode_{r + 1:02d}_{part(modal.kinds[r])}/shape"
        rec.log(entity, rr.BarChart(np.asarray(modal.shapes[:, r], dtype=float)), static=True)
        paths.append(entity)
    _text(rec, f"{root}/frequencies", "\n".join(lines), markdown=True)
    flexible = [r for r in range(len(modal.frequencies_hz)) if not modal.rigid[r]]
    rec.log(
        f"{root}/strain_energy",
        rr.Tensor(
            np.asarray(modal.energy[:, flexible] * 100.0, dtype=np.float32),
            dim_names=("spring", "mode"),
        ),
        static=True,
    )
    _text(
        rec,
        f"{root}/strain_energy/axes",
        {
            "springs": modal.spring_names,
            "modes": [r + 1 for r in flexible],
            "values": "strain energy [%]",
        },
    )
    paths += [f"{root}/frequencies", f"{root}/strain_energy"]
    return paths


def _record_case(rec, case, colormap_places, max_rate_hz) -> list[str]:
    """One case's measured and simulated speeds, tracking, colormaps and metadata under
    ``/cases/{run}``; returns its warnings."""
    from torsion.ingest.tracking.io import read_speed_csv

    from .report.figures import tracked_for_figures

    warnings = []
    root = f"cases/{part(case.run)}"
    for kind, csv_path, tracking in (
        ("measured", case.measured_csv, case.measured),
        ("simulated", case.simulated_csv, case.simulated),
    ):
        if tracking is not None:
            log_tracking(rec, root, kind, tracking)
            warnings += [
                f"{kind} tracking of {case.run}: {w}" for w in tracking.get("warnings") or []
            ]
        if csv_path is None:
            continue
        try:
            run = read_speed_csv(csv_path, reference=(tracking or {}).get("reference"))
            log_speeds(
                rec,
                root,
                kind,
                run.time_s,
                run.speeds_rpm,
                run.reference,
                max_rate_hz,
                orders=tracked_orders(tracking),
            )
            mapped = tracked_for_figures(str(csv_path), tracking, list(colormap_places))
            log_colormaps(rec, root, kind, mapped, colormap_places)
        except (ValueError, OSError) as exc:
            warnings.append(f"{csv_path}: not recorded: {exc}")
    _text(rec, f"{root}/metadata", _case_metadata(case))
    return warnings


def _case_metadata(case) -> dict:
    """What a case's ``metadata`` text holds: its run, gear, load, files and tracking set-up."""
    return {
        "run": case.run,
        "gear": case.gear,
        "load": case.load,
        "throttle": case.throttle,
        "runs.csv": case.row,
        "measured_csv": str(case.measured_csv or ""),
        "simulated_csv": str(case.simulated_csv or ""),
        "measured_tracking": {k: (case.measured or {}).get(k) for k in ("reference", "settings")},
        "simulated_tracking": {k: (case.simulated or {}).get(k) for k in ("reference", "settings")},
    }


def record_results(
    results_dir: str | Path,
    path: str | Path,
    colormap_places=("gearbox_input",),
    max_rate_hz: float | None = DEFAULT_MAX_RATE_HZ,
    preset: str | None = None,
) -> Path:
    """Record a campaign's results folder: per run (``/cases/{run}/…``) measured and simulated
    speeds, fluctuations, order cuts, colormaps and metadata; the modal results of the model
    (``/modal/…``); the calibration (``/calibration/…``); every warning (``/warnings``)."""
    import rerun as rr

    from .report.model_view import ModelCache, focus_gear, load_parameter_sets
    from .report.results import campaign_name, load_results
    from .report.views import summary_warnings as _summary_warnings

    results = load_results(results_dir)
    warnings = list(results.warnings) + _summary_warnings(results.summary)
    name = campaign_name(results) or Path(results_dir).resolve().name
    with _recording(path, f"campaign {name}") as rec:
        for case in results.cases:
            warnings += _record_case(rec, case, colormap_places, max_rate_hz)
        sets = load_parameter_sets(results, preset)
        warnings += sets.warnings
        cache = ModelCache(sets.model)
        gear = focus_gear([c.gear for c in results.cases])
        for load in list(dict.fromkeys(c.load for c in results.cases if c.load)) or [None]:
            try:
                log_modal(
                    rec, cache.modes(gear, load), f"modal/gear_{gear}/{part(load or 'preset')}"
                )
            except ValueError as exc:
                warnings.append(f"modal analysis of gear {gear}, load {load}: {exc}")
        if results.has_calibration:
            log_calibration(rec, results.calibration_dir)
        _text(
            rec,
            "metadata",
            {
                "results_dir": str(results.root),
                "cases": [c.run for c in results.cases],
                "model_parameters": sets.calibrated_origin or sets.initial_origin,
                "summary": {k: v for k, v in (results.summary or {}).items() if k != "files"},
            },
        )
        for w in dict.fromkeys(warnings):
            rec.log("warnings", rr.TextLog(w, level=rr.TextLogLevel.WARN))
    return Path(path)
