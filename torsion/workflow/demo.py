"""``torsion demo``: the whole workbench on the shipped (simulated) sample campaign.

ingest the sample logs (run-ups and tip-in tests) -> track every run-up (3rd order, Vold-Kalman)
-> calibrate with the default corrected surrogate (linear model + like-for-like nonlinear
corrections, iterated) the damper main stiffness and viscous damping, the half-shaft factor and
the tyre relaxation length, to the clutch-mode resonances and gearbox-input peaks of the WOT
run-ups in gears 8-12 full and 10th empty and the shuffle of every tip-in -> simulate every
run-up with the calibrated model and track it -> HTML report and rerun recording: that is
``torsion run`` on the sample manifest, with the demo's own [calibration] (:func:`demo_plan`).
Prints where they are and a summary: per gear the measured, preset and calibrated resonance;
per calibrated case the measured and calibrated clutch frequency, shuffle frequency and
gearbox-input peak with the study's values beside them; the recovered parameters against the
hidden truth.

It is a workflow: it composes every package below it (ingest, model, calib, reports) through
:mod:`torsion.workflow.campaign`.
"""

from __future__ import annotations

import sys
import time
from pathlib import Path


def sample_folder() -> Path:
    """The shipped sample campaign (package data of :mod:`torsion.sample_data`)."""
    from importlib import resources

    return Path(str(resources.files("torsion.sample_data")))


DEFAULT_OUT = "torsion-demo"
DEMO_FREE = "damper.main_stiffness,damper.viscous_damping,halfshafts,tyre.relaxation_length"
CALIBRATED_GEARS = (8, 9, 10, 11, 12)
# the study (paper, sections "Numerical simulation" and "Experimental validation"): 10th gear,
# full load, WOT: simulated 42.5 Hz / 850 rpm, gearbox-input 3rd-order peak 71.9 rpm, shuffle
# 3.3 Hz; measured 40 Hz / 800 rpm, 69.3 rpm, 3.4 Hz
STUDY_10TH = {"clutch_hz": 42.5, "critical_rpm": 850.0, "gbi_rpm": 71.9, "shuffle_hz": 3.3}
TEST_10TH = {"clutch_hz": 40.0, "critical_rpm": 800.0, "gbi_rpm": 69.3, "shuffle_hz": 3.4}


# the demo's calibration cases (the manifest's [calibration] runs): every tip-in, the WOT run-ups
# in gears 8-12 at full load and the 10th gear empty (the others add run time, not information
# on these parameters); run names are ingest's (file stem and run number)
DEMO_RUNS = (
    "t*_tipin_*",
    "g0[89]_full_wot_*",
    "g1[012]_full_wot_*",
    "g10_empty_wot_*",
)


def demo_plan(sample: Path):
    """The plan of ``torsion run`` on the sample manifest, with the demo's [calibration]: the
    damper, the half-shafts and the tyres, on :data:`DEMO_RUNS`, targets read by the tracking
    map (calibrate's default)."""
    from dataclasses import replace

    from torsion.workflow.campaign import CalibrationPlan, load_plan

    plan = load_plan(sample / "manifest.toml")
    calibration = CalibrationPlan(
        free=tuple(DEMO_FREE.split(",")), runs=DEMO_RUNS, tracking="map", fidelity="corrected"
    )
    return replace(plan, calibration=calibration)


def run_demo(
    out: str | Path,
    sample: str | Path | None = None,
    quiet: bool = False,
    recording: bool = True,
    workers: int | None = None,
    resume: bool = False,
):
    """``torsion run`` on the sample manifest into ``out``, then the demo's summary on stdout.
    Returns the :class:`~torsion.workflow.campaign.CampaignResult`."""
    import json

    from torsion.model.errors import ParameterError
    from torsion.model.params import load_parameters
    from torsion.workflow.campaign import run_campaign

    started = time.perf_counter()
    sample = Path(sample) if sample else sample_folder()
    if not (sample / "manifest.toml").is_file():
        raise ParameterError(
            f"{sample / 'manifest.toml'}: the sample campaign is missing (regenerate it with "
            "'python -m torsion.sample_data.generate')"
        )
    out = Path(out)

    def say(text: str) -> None:
        if not quiet:
            print(text, file=sys.stderr, flush=True)

    result = run_campaign(
        demo_plan(sample),
        out,
        resume=resume,
        workers=workers,
        recording=recording,
        quiet=quiet,
        say=say,
    )
    summary = json.loads((out / "ingest" / "summary.json").read_text(encoding="utf-8"))
    targeted = {c.get("case") for c in (result.calibration or {}).get("cases", [])}
    preset = load_parameters()
    calibrated = load_parameters(params_file=out / "calibration" / "parameters.toml")
    print(
        f"\nsample campaign (SIMULATED data, see {sample / 'README.md'}): "
        f"{summary['runs']} runs from {len(summary['files'])} files, "
        f"{len(summary['warnings'])} ingest warnings"
    )
    _print_resonances(out, preset, calibrated, targeted)
    _print_case_table(out / "calibration" / "calibration.json", json)
    _print_recovered(sample, preset, calibrated)
    _print_outputs(out, result.report, result.timings, time.perf_counter() - started)
    return result


def _print_resonances(out: Path, preset, calibrated, targeted: set) -> None:
    """Per tracked run-up: the measured clutch-mode resonance against the preset's, the
    calibrated model's and the simulated run's."""
    import json

    from torsion.calib.targets import case_name, parse_throttle
    from torsion.model.params import load_mass_kg
    from torsion.model.powertrain import Powertrain

    _wrapped(
        "\nclutch-mode resonance [Hz]: measured = 3rd order at the gearbox input of the tracked "
        "run; preset and calibrated = the linear model's clutch mode; simulated = the tracked "
        "nonlinear run-up of the calibrated model"
    )
    print(
        f"{'run':<20} {'gear':>4} {'measured':>9} {'preset':>8} {'calibrated':>11} "
        f"{'simulated':>10}  {'error preset / calibrated / simulated'}"
    )
    from torsion.ingest.folder import IngestFolder
    from torsion.workflow.campaign import CalibrationPlan

    demo_runs = CalibrationPlan(runs=DEMO_RUNS)
    ingested = IngestFolder(out / "ingest")
    tip_ins = []
    for path in sorted((out / "tracking").glob("*.json")):
        data = json.loads(path.read_text())
        run = path.stem
        row = ingested.row(run)
        channels = data.get("channels") if isinstance(data, dict) else None
        if not isinstance(channels, dict):
            continue  # not a tracking result (the stage record)
        if row and row.is_tip_in:
            tip_ins.append(run)  # a shuffle test: its clutch-mode 'peak' is no resonance
            continue
        gearbox_input_order3 = channels.get("gearbox_input", {}).get("orders", {}).get("3")
        if not row or not gearbox_input_order3 or gearbox_input_order3.get("frequency_hz") is None:
            continue
        gear, load = row.gear, row.load
        f_meas = gearbox_input_order3["frequency_hz"]
        f_pre, f_cal = (
            Powertrain(p.with_load(load)).modes(gear, None).frequency_of("clutch")
            for p in (preset, calibrated)
        )
        simulated = out / "simulation" / f"{run}.json"
        f_sim = float("nan")
        if simulated.is_file():
            sim = (json.loads(simulated.read_text()).get("channels") or {}).get("gearbox_input", {})
            f_sim = (sim.get("orders", {}).get("3", {}).get("frequency_hz")) or float("nan")
        name = case_name(gear, load, load_mass_kg(preset, load), parse_throttle(row.throttle, run))
        if not demo_runs.selects(run):
            note = "  (not among the demo's calibration runs)"
        else:
            note = "" if name in targeted else "  (no resonance inside the run: not a target)"
        errors = " / ".join(f"{100 * (f / f_meas - 1):+.1f}%" for f in (f_pre, f_cal, f_sim))
        print(
            f"{run:<20} {gear:>4} {f_meas:>9.2f} {f_pre:>8.2f} {f_cal:>11.2f} {f_sim:>10.2f}"
            f"  {errors}{note}"
        )
    if tip_ins:
        _wrapped(
            "tip-ins (shuffle tests: their shuffle is in the case table below): "
            + ", ".join(tip_ins)
        )


def _print_recovered(sample: Path, preset, calibrated) -> None:
    """The calibrated parameters against the sample campaign's hidden truth."""
    truth_file = sample / "truth.toml"
    if truth_file.is_file():
        truth = load_parameters_file(truth_file)
        keys = calibrated.differences(preset) or ["damper.main_stiffness"]
        width = max(26, *(len(k) for k in keys))
        print("\nrecovered parameters against the hidden truth (sample_data/truth.toml)")
        print(
            f"{'parameter':<{width}} {'preset':>16} {'calibrated':>16} {'truth':>16} {'error':>8}"
        )
        for key in keys:
            unit = preset.parameter(key).unit
            shown = [_display(x, key, unit) for x in (preset, calibrated, truth)]
            error = 100 * (calibrated.value(key) / truth.value(key) - 1)
            print(f"{key:<{width}} {shown[0]:>16} {shown[1]:>16} {shown[2]:>16} {error:>+7.1f}%")


OUTPUT_LINE = 120  # a longer "label path (note)" line puts its note on the next line


def _print_output(label: str, path: str, note: str) -> None:
    """``label: path (note)``, the note on a line of its own when a long path (an absolute
    ``--out``) would make the line longer than :data:`OUTPUT_LINE` characters."""
    line = f"{label + ':':<11}{path} ({note})"
    if len(line) <= OUTPUT_LINE:
        print(line)
    else:
        print(f"{label + ':':<11}{path}\n{'':<11}({note})")


def _print_outputs(out: Path, stats, timings: dict, total: float) -> None:
    print()
    _print_output(
        "report",
        str(stats.path),
        f"{stats.cases} cases, {stats.figures} figures, {stats.bytes / 1e6:.1f} MB",
    )
    if (out / "recording.rrd").is_file():
        recording = out / "recording.rrd"
        _print_output("recording", str(recording), f"open it with 'rerun {recording}'")
    size = sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
    _print_output(
        "results",
        f"{out}/",
        f"{size / 1e6:.0f} MB: ingest, tracking, calibration, simulation, report, recording; "
        "delete it when done",
    )
    print(
        "time:      "
        + ", ".join(f"{k} {v:.1f} s" for k, v in timings.items())
        + f"; total {total:.1f} s"
    )


def case_table(result: dict) -> list[dict]:
    """Per calibrated run-up case: measured and calibrated clutch frequency, critical speed,
    gearbox-input 3rd-order peak, and the shuffle of the tip-in of the same gear and load."""
    by: dict[str, dict] = {}
    for c in result.get("cases", []):
        by.setdefault(c["case"], {})
        key = None
        if c["quantity"] == "frequency":
            key = "shuffle_hz" if c["mode"] == "shuffle" else "clutch_hz"
        elif c["quantity"] == "critical_speed":
            key = "critical_rpm"
        elif c["quantity"] == "amplitude" and c.get("location") == "gearbox_input":
            key = "gbi_rpm"
        if key is None:
            continue
        suffix = "hz" if key.endswith("_hz") else "rpm"
        by[c["case"]][key] = (c[f"target_{suffix}"], c[f"after_{suffix}"])
        by[c["case"]]["gear"], by[c["case"]]["load_kg"] = c["gear"], c["load_kg"]
    rows = []
    for name, values in by.items():
        if name.endswith("_tipin"):
            continue
        row = {"case": name, **values}
        tip = by.get(f"{name}_tipin", {})
        if "shuffle_hz" in tip:
            row["shuffle_hz"] = tip["shuffle_hz"]
        rows.append(row)
    return rows


def _print_case_table(path, json) -> None:
    if not path.is_file():
        return
    result = json.loads(path.read_text())
    rows = case_table(result)
    quality = result.get("quality") or {}
    _wrapped(
        "\ncalibrated cases: measured / calibrated (the like-for-like nonlinear prediction of "
        "the fitted truck); study = its simulation / its test, 10th gear full load WOT"
    )
    print(
        f"{'case':<18} {'clutch [Hz]':>15} {'critical [rpm]':>15} {'GB-input peak [rpm]':>20} "
        f"{'shuffle [Hz]':>13}  study"
    )

    def pair(row, key, digits):
        if key not in row:
            return "-"
        m, c = row[key]
        return f"{m:.{digits}f} / {c:.{digits}f}"

    for row in rows:
        study = ""
        if row.get("gear") == 10 and row.get("load_kg", 0) > 20000 and row["case"].endswith("_wot"):
            s, e = STUDY_10TH, TEST_10TH
            study = (
                f"{s['clutch_hz']:g} / {e['clutch_hz']:g} Hz, {s['critical_rpm']:g} / "
                f"{e['critical_rpm']:g} rpm, {s['gbi_rpm']:g} / {e['gbi_rpm']:g} rpm, "
                f"{s['shuffle_hz']:g} / {e['shuffle_hz']:g} Hz"
            )
        print(
            f"{row['case']:<18} {pair(row, 'clutch_hz', 2):>15} {pair(row, 'critical_rpm', 0):>15} "
            f"{pair(row, 'gbi_rpm', 1):>20} {pair(row, 'shuffle_hz', 2):>13}  {study}"
        )
    if quality.get("chi2_per_dof") is not None:
        print(
            f"fit quality: chi2/dof {quality['chi2_per_dof']:.3g}"
            + (f"  WARNING: {quality['warning']}" if quality.get("warning") else "")
        )


def _wrapped(text: str, width: int = 120) -> None:
    """Prose lines of the summary, wrapped (a terminal's width; the tables stay one a line)."""
    import textwrap

    lead = "\n" if text.startswith("\n") else ""
    print(lead + textwrap.fill(text.strip("\n"), width, subsequent_indent="  "))


def load_parameters_file(path):
    from torsion.model.params import load_parameters

    return load_parameters(params_file=path)


def _display(params, key, unit):
    from torsion.display import number
    from torsion.model.units import from_si

    p = params.parameter(key)
    value = from_si(float(params.value(key)), p.si_unit, unit) if unit else float(p.value)
    return f"{number(value)} {unit}".strip()


if __name__ == "__main__":  # pragma: no cover
    sys.exit("use: torsion demo")
