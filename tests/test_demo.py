"""The main job end to end: `torsion demo` on the shipped sample campaign (simulated data).

Independent truth: the hidden parameter set the sample data were made with (sample_data/
truth.toml, which the demo's calibration never reads).
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from torsion.model.params import load_parameters

from torsion.cli.main import main

SAMPLE = Path(__file__).resolve().parents[1] / "sample_data"


@pytest.mark.slow
def test_demo_recovers_the_hidden_parameters_and_reports(tmp_path, capsys):
    if not (SAMPLE / "manifest.toml").is_file():
        pytest.skip("sample campaign not present")
    out = tmp_path / "demo"
    assert main(["demo", "--out", str(out), "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "SIMULATED" in printed and "recovered parameters" in printed
    truth = load_parameters(params_file=SAMPLE / "truth.toml")
    calibrated = load_parameters(params_file=out / "calibration" / "parameters.toml")
    # the accuracy the calibration issue states for the damper main stiffness
    assert calibrated.value("damper.main_stiffness") == pytest.approx(
        truth.value("damper.main_stiffness"), rel=0.02
    )
    assert calibrated.value("damper.viscous_damping") == pytest.approx(
        truth.value("damper.viscous_damping"), rel=0.10
    )
    # the tip-in tests make the half-shafts and the tyre relaxation length identifiable
    # (truth.toml: half-shafts x 0.9, relaxation length 0.46 m, +15 % from the start): within
    # 3 sigma of the truth, the sigma an honest one (below 20 %)
    result = json.loads((out / "calibration" / "calibration.json").read_text())
    p = result["parameters"]
    for name, true in (("halfshafts", 0.9), ("tyre.relaxation_length", 0.46)):
        # the sigma now carries the unfreed parameters' priors (tyre slip stiffness, inertias):
        # about 12 % for the half-shafts from the demo's tip-ins, honest and still useful
        assert p[name]["stderr"] < 0.2 * true
        assert abs(p[name]["value"] - true) < 3 * p[name]["stderr"], name
        assert not p[name]["at_bound"]
    assert result["quality"]["chi2_per_dof"] <= 3.0
    assert "shuffle [Hz]" in printed and "71.9" in printed  # the per-case table with the study
    # the clutch-mode table holds run-ups only, each uncalibrated one with its reason: a gear the
    # demo's [calibration] leaves out (6th) says so; tip-ins are listed as shuffle tests
    assert "nan%" not in printed
    g06 = next(line for line in printed.splitlines() if line.startswith("g06_full_wot_r01 "))
    assert "not among the demo's calibration runs" in g06
    assert "tip-ins (shuffle tests" in printed
    # every run-up ingested, tracked and simulated; the tip-ins are runs of their own
    lines = (out / "ingest" / "runs.csv").read_text().splitlines()
    kind = lines[0].split(",").index("kind")
    rows = [line.split(",") for line in lines[1:]]
    assert sum(r[kind] == "tip_in" for r in rows) == 6
    runs = [r for r in rows if r[kind] == "run_up"]
    assert len(runs) == 14
    for row in runs:
        name = row[0]
        assert (out / "tracking" / f"{name}.json").is_file()
        simulated = json.loads((out / "simulation" / f"{name}.json").read_text())
        assert simulated["channels"]["gearbox_input"]["orders"]["3"]["frequency_hz"] > 25.0
    html = (out / "report.html").read_text()
    for section in ("Summary", "Resonance per gear", "Modal", "Calibration", "Warnings"):
        assert section in html
    # the per-gear resonance table holds the run-ups; a tip-in's cut is no clutch-mode resonance
    table1 = html[html.index('id="table1-table"') :]
    table1 = table1[: table1.index("</table>")]
    assert "g10_full_wot_r01" in table1 and "tipin" not in table1
    assert html.count("<img") >= 14
    assert (out / "recording.rrd").stat().st_size > 0
    _console_shows_what_changed_a_result(out, capsys)
    _readme_figures_are_this_codes(out)


def _console_shows_what_changed_a_result(out: Path, capsys) -> None:
    """Issue 27: every warning that changed a result is on screen, no line over 200 characters;
    --resume skips the report (and every stage before it)."""
    from torsion.warning_kinds import RESULT, group, relative

    report = (out / "report.html").stat().st_mtime_ns
    assert main(["demo", "--out", str(out), "--resume", "--no-rrd"]) == 0
    printed = capsys.readouterr()
    assert (out / "report.html").stat().st_mtime_ns == report
    lines = (printed.out + printed.err).splitlines()
    assert max(len(line) for line in lines) <= 200
    texts = [w for w in (out / "warnings.txt").read_text(encoding="utf-8").splitlines()]
    texts = [w.split("] ", 1)[1] for w in texts if w.startswith("[")]
    results = [g for g in group(texts) if g.kind == RESULT]
    assert results and results[0].items  # the sample campaign's rejected shuffle estimates
    screen = " ".join(" ".join(printed.err.split()).split("warning: "))
    for item in results[0].items:
        shown = " ".join(relative(item.text, [out.resolve(), SAMPLE.resolve()]).split())
        assert shown in screen, shown


def _readme_figures_are_this_codes(out: Path) -> None:
    """docs/figures.json's demo figures are what this code's demo gives (the README quotes
    them; tests/test_readme_figures.py checks the README against the file)."""
    import importlib.util

    here = Path(__file__).resolve().parent
    spec = importlib.util.spec_from_file_location("readme_figures", here / "readme_figures.py")
    figures_module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(figures_module)
    figures = json.loads(figures_module.FIGURES.read_text(encoding="utf-8"))
    for key, entry in figures_module.demo_figures(out).items():
        if key != "demo.results_size":  # the folder's size varies with the recording's
            assert figures[key]["text"] == entry["text"], key


def test_the_demo_is_torsion_run_on_the_sample_manifest():
    """demo_plan: the sample manifest's plan (its name, its tracking) with the demo's
    calibration, whose run patterns pick the cases the demo always calibrated: every tip-in, the
    full-load WOT run-ups in gears 8-12 and the empty 10th-gear WOT one (run names are ingest's:
    the file's stem and the run's number)."""
    import tomllib
    from fnmatch import fnmatchcase

    from torsion.workflow.campaign import DEFAULT_TRACKING, load_plan
    from torsion.workflow.demo import demo_plan

    if not (SAMPLE / "manifest.toml").is_file():
        pytest.skip("sample campaign not present")
    plan = demo_plan(SAMPLE)
    assert plan.name == load_plan(SAMPLE / "manifest.toml").name
    # the sample manifest's [tracking]: the Vold-Kalman filter over the one default set
    assert plan.tracking == DEFAULT_TRACKING.with_(method="vkf")
    assert plan.calibration.free == (
        "damper.main_stiffness",
        "damper.viscous_damping",
        "halfshafts",
        "tyre.relaxation_length",
    )
    manifest = tomllib.loads((SAMPLE / "manifest.toml").read_text())
    stems = [Path(f["path"]).stem for f in manifest["files"]]
    runs = [s + ("_t01" if "tipin" in s else "_r01") for s in stems]
    chosen = {r for r in runs if any(fnmatchcase(r, p) for p in plan.calibration.runs)}
    expected = {r for r in runs if "tipin" in r}
    expected |= {f"g{g:02d}_full_wot_r01" for g in range(8, 13)} | {"g10_empty_wot_r01"}
    assert chosen == expected
