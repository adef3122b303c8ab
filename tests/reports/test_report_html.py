"""The HTML validation report: structure, self-containment, escaping and the numbers it shows.

The campaign (tests/reports/campaign.py) is analytic: in 10th gear the measured resonance is the
study's experiment and the simulated one its simulation, so the report must state the study's
validation deviations (+6.25 % frequency, +3.75 % amplitude; Figures 9 and 15).
"""

from __future__ import annotations

import base64
import json
import re
import struct
from html.parser import HTMLParser
from pathlib import Path

import pytest
from torsion.reports.report.html import build_report, write_report

from tests.reports.campaign import (
    HOSTILE,
    INGEST_WARNINGS,
    STUDY_AMPLITUDE_DEVIATION_PCT,
    STUDY_FREQUENCY_DEVIATION_PCT,
    make_campaign,
    write_calibration,
)
from tests.reports.conftest import TRACKING_WARNING

SECTIONS = ("summary", "cases", "table1", "modal", "calibration", "warnings")
VOID = {"meta", "img", "br", "hr", "input", "link", "source", "col", "wbr"}


class Page(HTMLParser):
    """Tags, attributes, tables (rows of cell texts by table id) and text per section id."""

    def __init__(self, text: str):
        super().__init__(convert_charrefs=True)
        self.tags: list[tuple[str, dict[str, str]]] = []
        self.tables: dict[str, list[list[str]]] = {}
        self.section_text: dict[str, list[str]] = {}
        self.stack: list[tuple[str, dict[str, str]]] = []
        self.errors: list[str] = []
        self._table: list[str] = []
        self._cell: list[str] | None = None
        self._row: list[str] | None = None
        self.feed(text)
        self.close()

    def handle_starttag(self, tag, attrs):
        attrs = {k: v or "" for k, v in attrs}
        self.tags.append((tag, attrs))
        if tag == "table":
            self._table.append(attrs.get("id", f"table-{len(self.tables)}"))
            self.tables[self._table[-1]] = []
        elif tag == "tr" and self._table:
            self._row = []
            self.tables[self._table[-1]].append(self._row)
        elif tag in ("td", "th"):
            self._cell = []
        if tag not in VOID:
            self.stack.append((tag, attrs))

    def handle_endtag(self, tag):
        if tag in VOID:
            return
        if not self.stack or self.stack[-1][0] != tag:
            self.errors.append(f"unbalanced </{tag}> (open: {[t for t, _ in self.stack[-3:]]})")
            return
        self.stack.pop()
        if tag in ("td", "th") and self._cell is not None and self._row is not None:
            self._row.append(" ".join("".join(self._cell).split()))
            self._cell = None
        elif tag == "table":
            self._table.pop()

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)
        for tag, attrs in self.stack:
            if tag == "section" and attrs.get("id"):
                self.section_text.setdefault(attrs["id"], []).append(data)

    def text(self, section: str) -> str:
        return " ".join("".join(self.section_text.get(section, [])).split())


@pytest.fixture(scope="module")
def page(report) -> Page:
    return Page(report[1])


def test_every_section_and_case_is_there(report, page):
    stats, html = report
    assert html.startswith("<!DOCTYPE html>")
    assert not page.errors and not page.stack
    ids = [a.get("id") for t, a in page.tags if t == "section"]
    for section in SECTIONS:
        assert section in ids
    assert stats.cases == 2
    assert stats.workers == 2  # drawn in the process pool
    for run in ("run_g08_full_wot", "run_g10_full_wot"):
        assert f"case-{run}" in ids
    # per case: measured and simulated colormaps side by side, then the order-3 cuts
    figures = [a["id"] for t, a in page.tags if t == "figure"]
    assert "case-run_g10_full_wot-colormap-measured-gearbox_input" in figures
    assert "case-run_g10_full_wot-colormap-simulated-gearbox_input" in figures
    assert "case-run_g10_full_wot-order-3-cuts" in figures
    assert "case-run_g08_full_wot-colormap-simulated-gearbox_input" not in figures  # not simulated
    for needed in ("table1-plot", "calibration-convergence", "calibration-residuals"):
        assert needed in figures
    for kind in ("shapes", "energy", "campbell"):
        assert f"modal-10-full-{kind}" in figures
    assert stats.figures == len(figures)


def test_self_contained_and_inert(report, page):
    """Figures inline as PNG; nothing fetched, nothing executed; a CSP forbids both."""
    _, html = report
    tags = {t for t, _ in page.tags}
    assert not tags & {"script", "link", "iframe", "object", "embed", "base", "form"}
    images = [a for t, a in page.tags if t == "img"]
    assert len(images) >= 10
    for img in images:
        assert img["src"].startswith("data:image/png;base64,")
        png = base64.b64decode(img["src"].split(",", 1)[1], validate=True)
        assert png[:8] == b"\x89PNG\r\n\x1a\n"
        assert struct.unpack(">II", png[16:24]) == (int(img["width"]), int(img["height"]))
        assert int(img["width"]) > 100 and int(img["height"]) > 100
    for tag, attrs in page.tags:
        for name in ("src", "href", "action", "poster", "srcset"):
            value = attrs.get(name)
            if value is not None:
                assert value.startswith(("data:image/png;base64,", "#")), (tag, name, value[:60])
        assert not any(name.startswith("on") for name in attrs), (tag, attrs)
    assert "url(" not in html and "@import" not in html
    csp = [a["content"] for t, a in page.tags if t == "meta" and "http-equiv" in a]
    assert csp and "default-src 'none'" in csp[0] and "img-src data:" in csp[0]


def test_strings_from_logs_are_escaped(report, page):
    """A channel, a file name, a warning and the vehicle named <script>alert(1)</script>."""
    _, html = report
    assert HOSTILE not in html
    escaped = "&lt;script&gt;alert(1)&lt;/script&gt;"
    assert html.count(escaped) >= 4
    # it reads as text: in the resonance table, the runs table, the warnings, the vehicle
    resonances = [r for rows in page.tables.values() for r in rows if r and r[0] == HOSTILE]
    assert resonances
    assert HOSTILE in page.text("warnings")
    assert f"test truck {HOSTILE}" in page.text("summary")
    assert f"logs/{HOSTILE}.blf" in page.text("summary")


def test_validation_deviations_are_the_studys(context):
    """10th gear: +6.25 % frequency, +3.75 % amplitude at the gearbox input (0.3 / 0.5 points:
    tracking a 5 rpm grid reads each peak to about ±0.2 %)."""
    case = next(c for c in context["cases"] if c["run"] == "run_g10_full_wot")
    verdict = case["verdict"]
    assert verdict["place"] == "gearbox_input"
    assert verdict["frequency_dev"] == pytest.approx(STUDY_FREQUENCY_DEVIATION_PCT, abs=0.3)
    assert verdict["amplitude_dev"] == pytest.approx(STUDY_AMPLITUDE_DEVIATION_PCT, abs=0.5)
    assert verdict["status"] == "agrees"
    row = next(r for r in case["resonances"] if r["place"] == "gearbox_input")
    assert row["frequency_hz"]["measured"] == pytest.approx(40.0, abs=0.15)  # 800 rpm x 3 / 60
    assert row["frequency_hz"]["simulated"] == pytest.approx(42.5, abs=0.15)  # 850 rpm
    assert row["peak_amplitude_rpm"]["measured"] == pytest.approx(69.3, rel=0.01)
    other = next(c for c in context["cases"] if c["run"] == "run_g08_full_wot")
    assert other["verdict"]["status"] == "incomplete"  # measured only


@pytest.fixture(scope="module")
def context(report):
    return report[0].context


def test_table1_and_modal_use_the_calibrated_model(context, page):
    """The calibrated damper (331.5 Nm/deg) puts the 10th-gear full-load clutch mode at the
    study's 42.1 Hz (README: torsion modes --set damper.main_stiffness=331.5 Nm/deg)."""
    modal = context["modal"][0]
    assert modal["label"] == "gear 10, full load"
    clutch = next(m for m in modal["modes"] if m["kind"] == "clutch")
    assert clutch["frequency_hz"] == pytest.approx(42.1, abs=0.05)
    assert any(c["order"] == "engine order 3" and c["kind"] == "clutch" for c in modal["crossings"])
    rows = {r["gear"]: r for r in context["table1"]}
    assert rows[10]["measured_hz"] == pytest.approx(40.0, abs=0.15)
    assert rows[8]["measured_hz"] == pytest.approx(40.0 * 1.04, abs=0.15)
    assert rows[10]["model_err"] == pytest.approx(
        100 * (rows[10]["model_hz"] - rows[10]["measured_hz"]) / rows[10]["measured_hz"]
    )
    table = page.tables["table1-table"]
    assert table[0][:5] == ["gear", "load", "throttle", "run", "measured [Hz]"]
    assert len(table) == 3


def test_parameters_before_and_after_with_changes_highlighted(page, report):
    changed = page.tables["changed-parameters"]
    assert changed[0] == ["key", "before", "after", "change", "meaning"]
    # every value to 4 significant digits (torsion.display)
    assert changed[1][:4] == ["damper.main_stiffness", "379.0 Nm/deg", "331.5 Nm/deg", "-12.5 %"]
    assert len(changed) == 2  # only the damper changed
    assert '<tr class="changed"><td class="mono">damper.main_stiffness' in report[1]
    all_rows = page.tables["all-parameters"]
    assert len(all_rows) > 100


def test_calibration_section(page, context):
    calib = context["calibration"]
    params = {p["name"]: p for p in calib["parameters"]}
    stiffness = params["damper.main_stiffness"]
    # 18994 ± 310 N m/rad from 21715: 4 significant digits, the error to the value's decimals
    assert (stiffness["start"], stiffness["calibrated"]) == ("21720", "18990 ± 310")
    assert stiffness["change"] == "-12.5 %" and stiffness["bounds"] == "10000 – 40000"
    assert stiffness["interval"] == "18390 – 19600"  # 18994 ± 1.96 × 310
    assert params["tyre.relaxation_length"]["at_bound"]  # estimate on its lower bound
    assert not calib["trusted"] and "tyre.relaxation_length ended at a bound" in calib["verdict"]
    table = page.tables["calibration-parameters"]
    assert table[0] == [
        "parameter",
        "unit",
        "start",
        "calibrated ± σ",
        "95 % interval",
        "change",
        "bounds",
    ]
    cases = page.tables["calibration-cases"]
    header = cases[0]
    assert header == [
        "case",
        "target",
        "measured ± σ",
        "before",
        "after",
        "before [σ]",
        "after [σ]",
    ]
    gear10 = dict(
        zip(header, next(r for r in cases[1:] if r[0].startswith("gear 10")), strict=True)
    )
    assert gear10["target"] == "clutch frequency"
    assert (gear10["measured ± σ"], gear10["before"], gear10["after"]) == (
        "40.00 Hz",
        "44.70 Hz",
        "40.30 Hz",
    )
    facts = dict(calib["facts"])
    assert facts["fitted by"] == "least_squares (trust region reflective)"
    assert "iterations" not in page.text("calibration")  # a key of the file, not shown


def test_every_ingest_and_tracking_warning_is_carried(page, report):
    text = page.text("warnings")
    for warning in INGEST_WARNINGS:
        assert warning in text
    assert "logs/broken.asc: not ingested: IngestError: line 7: bad hex ID 'zz'" in text
    assert TRACKING_WARNING in text
    assert TRACKING_WARNING in page.text("case-run_g10_full_wot")
    assert report[0].warnings >= len(INGEST_WARNINGS) + 3


def test_units_on_every_result_column(page):
    assert "[Hz]" in " ".join(page.tables["table1-table"][0])
    for row in page.tables["calibration-cases"][1:]:
        assert sum(cell.endswith(" Hz") for cell in row) == 3  # target, before, after
    resonance_tables = [
        rows for rows in page.tables.values() if rows and "critical speed" in rows[0][1]
    ]
    assert resonance_tables
    header = resonance_tables[0][0]
    assert header[1:] == ["critical speed [rpm]", "frequency [Hz]", "peak amplitude [rpm]"]


def test_a_folder_with_only_ingest_is_tracked_by_the_report(tmp_path):
    """No tracking JSON, no simulation, no calibration: missing sections, never an error."""
    root = make_campaign(
        tmp_path / "results",
        calibration=False,
        simulate_missing=("run_g10_full_wot",),
        track_missing=("run_g10_full_wot",),
    )
    html, context = build_report(root, workers=1)
    case = context["cases"][0]
    assert case["verdict"]["status"] == "incomplete"
    assert case["resonances"][1]["frequency_hz"]["measured"] == pytest.approx(40.0, abs=0.15)
    assert any("had no tracking JSON" in w for w in context["warnings"]["report"])
    assert context["calibration"] is None
    assert "No calibration in this folder" in html
    assert "No calibrated parameter set" in html


def test_empty_and_missing_folders(tmp_path):
    """A report with no case is an error that says why (issue 14: it was an empty report)."""
    from torsion.reports.report.results import ReportError

    (tmp_path / "empty").mkdir()
    with pytest.raises(ReportError, match=r"no case to report: none of ingest/runs\.csv"):
        write_report(tmp_path / "empty", tmp_path / "empty.html", workers=1)
    assert not (tmp_path / "empty.html").exists()
    html, context = build_report(tmp_path / "empty", workers=1)  # the renderer still copes
    assert not context["cases"] and "No runs found" in html
    page = Page(html)
    assert not page.errors
    assert {a.get("id") for t, a in page.tags if t == "section"} >= set(SECTIONS)
    with pytest.raises(FileNotFoundError, match="no such results folder"):
        build_report(tmp_path / "nowhere")


def test_a_folder_whose_ingest_found_no_run_is_an_error_naming_the_summary(tmp_path, capsys):
    from torsion.reports.report.results import ReportError

    from torsion.cli.main import main

    root = make_campaign(tmp_path / "results", calibration=False)
    for folder in ("tracking", "simulation", "ingest/runs"):
        for path in (root / folder).iterdir():
            path.unlink()
    (root / "ingest" / "runs.csv").write_text("run,file,gear,load,throttle\n")
    with pytest.raises(ReportError, match=r"ingest found no run in its 1 file\(s\) \(1 could"):
        write_report(root, tmp_path / "r.html", workers=1)
    assert main(["report", str(root), "--workers", "1"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "no case to report" in err and "summary.json" in err
    assert not (root / "report.html").exists()


def test_stage_records_are_not_cases(tmp_path):
    """torsion run leaves tracking/stage.json and simulation/stage.json: not a run 'stage'."""
    root = make_campaign(tmp_path / "results", calibration=False)
    for folder in ("tracking", "simulation"):
        (root / folder / "stage.json").write_text('{"status": "done", "fingerprint": "x"}')
    _, context = build_report(root, workers=1)
    assert [c["run"] for c in context["cases"]] == ["run_g10_full_wot"]


def test_title_and_campaign_facts(tmp_path):
    """The title is the campaign's name, not the folder's; the facts are a table of rows."""
    root = make_campaign(tmp_path / "reports", calibration=False)
    _, context = build_report(root, workers=1)
    assert context["title"] == "Validation report — synthetic validation campaign"
    summary = json.loads((root / "ingest" / "summary.json").read_text())
    # the manifest's [campaign] table, as ingest records it
    summary["campaign"] = {
        "name": "6x4 truck, gears 8-12",
        "vehicle": "6x4 test truck",
        "load": "full",
        "speed_rate_hz": 2048,
        "test_mass_kg": 48412.37,
    }
    summary["manifest"] = "/data/campaign_07.toml"
    (root / "ingest" / "summary.json").write_text(json.dumps(summary))
    html, context = build_report(root, workers=1)
    assert context["title"] == "Validation report — 6x4 truck, gears 8-12"
    page = Page(html)
    assert "<title>Validation report — 6x4 truck, gears 8-12</title>" in html
    facts = dict(row for row in page.tables["table-0"] if len(row) == 2)
    assert facts["campaign"] == "6x4 truck, gears 8-12"
    assert facts["vehicle"] == "6x4 test truck"  # once: the test logs name the same vehicle
    assert facts["speed channel rate [Hz]"] == "2048"
    assert facts["test mass [kg]"] == "48412"
    assert facts["manifest"] == "/data/campaign_07.toml"
    assert not [v for v in facts.values() if "{" in v]  # no raw dict anywhere
    del summary["campaign"]
    (root / "ingest" / "summary.json").write_text(json.dumps(summary))
    _, context = build_report(root, workers=1)
    assert context["title"] == "Validation report — campaign_07"  # the manifest's name


def test_numbers_are_rounded_to_what_they_mean(tmp_path):
    """0.01 Hz, 1 rpm for speeds, 0.1 rpm for amplitudes, in every result table."""
    root = make_campaign(tmp_path / "results")
    path = root / "calibration" / "calibration.json"
    data = json.loads(path.read_text())
    data["cases"] += [
        {
            "gear": 10,
            "load_kg": 48400.0,
            "quantity": "critical_speed",
            "unit": "rpm",
            "target_rpm": 812.3456,
            "before_rpm": 790.123,
            "after_rpm": 809.87654,
        },
        {
            "gear": 10,
            "load_kg": 48400.0,
            "quantity": "amplitude",
            "location": "gearbox_input",
            "unit": "rpm",
            "target_rpm": 69.34567,
            "before_rpm": 60.1234,
            "after_rpm": 68.98765,
            "sigma_rpm": 3.4567,
        },
        {
            "gear": 10,
            "load_kg": 48400.0,
            "mode": "shuffle",
            "target_hz": 3.41234,
            "before_hz": 3.2,
            "after_hz": 3.3987,
            "chi2_per_dof": 0.397051681,
        },
    ]
    data["chi2_per_dof"] = 0.397051681
    path.write_text(json.dumps(data))
    (root / "calibration" / "cases.csv").unlink()
    html, _ = build_report(root, workers=1)
    page = Page(html)
    rows = page.tables["calibration-cases"]
    header = rows[0]
    by_target = {
        dict(zip(header, r, strict=True))["target"]: dict(zip(header, r, strict=True))
        for r in rows[1:]
    }
    # the calibration section: 4 significant digits, a sigma to the decimals of its value
    assert by_target["critical speed"]["measured ± σ"] == "812.3 rpm"
    assert by_target["critical speed"]["after"] == "809.9 rpm"
    assert by_target["peak at gearbox input"]["measured ± σ"] == "69.35 ± 3.46 rpm"
    assert by_target["peak at gearbox input"]["after"] == "68.99 rpm"
    assert by_target["shuffle frequency"]["after"] == "3.399 Hz"
    assert "0.397051681" not in html and "0.397" in page.text("calibration")
    # the resonance and Table-1 tables: speeds to 1 rpm, frequencies to 0.01 Hz, peaks 0.1 rpm
    resonances = next(t for k, t in page.tables.items() if t and t[0][:1] == ["place"])
    for row in resonances[2:]:
        critical, frequency, peak = row[1], row[4], row[7]
        assert re.fullmatch(r"\d+|–", critical) and re.fullmatch(r"\d+\.\d\d|–", frequency)
        assert re.fullmatch(r"\d+\.\d|–", peak)
    for row in page.tables["table1-table"][1:]:
        assert all(re.fullmatch(r"\d+\.\d\d|–", row[i]) for i in (4, 5, 7))


def test_damaged_and_extended_calibration_files_are_tolerated(tmp_path):
    root = tmp_path / "results"  # a calibration and nothing else
    folder = write_calibration(root / "calibration")
    data = json.loads((folder / "calibration.json").read_text())
    data["parameters"]["damper.main_stiffness"].pop("stderr")
    data["parameters"]["clutch.static_capacity"] = 2500.0  # a bare number, no fields
    data["cases"][0]["weight"] = 2.0
    data["history"] = {"x": [1, 2, 3]}
    del data["method"]
    (folder / "calibration.json").write_text(json.dumps(data))
    _html, context = build_report(root, workers=1)
    calib = context["calibration"]
    text = Page(_html).text("calibration")
    # keys the section does not know are not shown
    assert not re.search(r"\bweight\b", text) and not re.search(r"\bhistory\b", text)
    capacity = next(p for p in calib["parameters"] if p["name"] == "clutch.static_capacity")
    assert capacity["calibrated"] == "2500"  # a bare number: its value, no error
    stiffness = next(p for p in calib["parameters"] if p["name"] == "damper.main_stiffness")
    assert stiffness["calibrated"] == "18990" and stiffness["interval"] == "undetermined"
    (folder / "calibration.json").write_text("{not json")
    (folder / "convergence.csv").write_text("iteration,objective\n0,1.0\n")
    _html, context = build_report(root, workers=1)
    assert any("malformed JSON at line 1" in w for w in context["warnings"]["report"])
    assert any("no 'cost' column" in w for w in context["warnings"]["report"])
    assert context["calibration"]["cases"]  # from cases.csv


def test_command_line(campaign, tmp_path, monkeypatch):
    from torsion.cli.main import main

    monkeypatch.setenv("HOME", str(tmp_path))  # the rerun CLI/SDK may keep state there
    html, rrd = tmp_path / "out" / "report.html", tmp_path / "out" / "recording.rrd"
    argv = ["report", str(campaign), "--html", str(html), "--rrd", str(rrd), "--workers", "1"]
    assert main(argv) == 0
    assert html.stat().st_size > 100_000 and rrd.stat().st_size > 100_000
    assert sorted(p.name for p in html.parent.iterdir()) == ["recording.rrd", "report.html"]
    assert main(["report", str(tmp_path / "nowhere")]) == 2
    assert main(["report", str(campaign), "--places", ","]) == 2


def test_default_output_is_inside_the_results_folder(tmp_path):
    from torsion.cli.main import main

    root = make_campaign(tmp_path / "results", calibration=False)
    assert main(["report", str(root), "--workers", "1"]) == 0
    assert (root / "report.html").is_file()
    assert not [p for p in root.iterdir() if re.match(r"\..*\.tmp$", p.name)]


def test_names_with_dollars_do_not_break_figures(tmp_path):
    """matplotlib would read '$…$' as mathtext; a channel name is drawn as given."""
    root = make_campaign(tmp_path / "results", calibration=False)
    path = root / "tracking" / "run_g10_full_wot.json"
    data = json.loads(path.read_text())
    data["channels"]["odd $x^$ name"] = data["channels"]["rear_axle"]
    path.write_text(json.dumps(data))
    html, context = build_report(root, workers=1)
    assert "odd $x^$ name" in html
    assert context["cases"][0]["cuts"]
    assert Path(root).is_dir()


def write_calib_layout(folder: Path) -> Path:
    """A calibration folder in the layout calib/campaign.py writes (display units, targets per
    quantity, residuals in sigmas, one convergence history per fit, warnings)."""
    folder.mkdir(parents=True, exist_ok=True)
    calibration = {
        "status": "finished",
        "method": "lsq",
        "parameters": {
            "damper.main_stiffness": {
                "initial": 21715.0,
                "value": 18994.0,
                "stderr": 310.0,
                "unit": "N*m/rad",
                "bounds": [10000.0, 40000.0],
                "at_bound": False,
                "meaning": "s: main-stage stiffness of the clutch damper",
                "display": {
                    "unit": "Nm/deg",
                    "initial": 379.0,
                    "value": 331.5,
                    "stderr": 5.41,
                    "bounds": [174.5, 698.1],
                },
            }
        },
        "cases": [
            {
                "case": "g10_full_wot",
                "gear": 10,
                "load": "full",
                "load_kg": 48400.0,
                "throttle": "wot",
                "quantity": "frequency",
                "mode": "clutch",
                "order": 3,
                "location": "gearbox_input",
                "target_hz": 40.0,
                "sigma_hz": 0.5,
                "before_hz": 44.7,
                "after_hz": 40.3,
                "case_fit_hz": 40.1,
                "residual_before": 9.4,
                "residual_after": 0.6,
                "residual_case_fit": 0.2,
                "unit": "Hz",
                "source": "tracking/run_g10_full_wot.json",
            }
        ],
        "cost": 0.36,
        "warnings": ["case g10_full_wot: shuffle target not found in the tracking; unused"],
        "correlation": {"parameters": ["damper.main_stiffness"], "matrix": [[1.0]]},
    }
    (folder / "calibration.json").write_text(json.dumps(calibration), encoding="utf-8")
    lines = ["fit,method,iteration,evaluations,cost,damper.main_stiffness [Nm/deg]"]
    for fit in ("g10_full_wot", "joint"):
        for i, cost in enumerate((88.4, 3.1, 0.36)):
            lines.append(f"{fit},lsq,{i},{2 * i + 1},{cost},{379.0 - 23.8 * i}")
    (folder / "convergence.csv").write_text("\n".join(lines) + "\n", encoding="utf-8")
    return folder


def test_the_calibration_layout_of_calib(tmp_path):
    root = tmp_path / "results"
    folder = write_calib_layout(root / "calibration")
    (folder / "parameters.toml").write_text(
        '[meta]\nbase = "heavy_truck_6x4"\n\n[damper]\nmain_stiffness = "18994 N*m/rad"\n',
        encoding="utf-8",
    )
    html, _context = build_report(root, workers=1)
    page = Page(html)
    params = page.tables["calibration-parameters"]
    row = dict(zip(params[0], params[1], strict=True))
    assert (row["unit"], row["start"], row["calibrated ± σ"], row["change"]) == (
        "Nm/deg",
        "379.0",
        "331.5 ± 5.4",  # the standard error to the value's decimals
        "-12.5 %",
    )
    assert row["bounds"] == "174.5 – 698.1" and row["95 % interval"] == "320.9 – 342.1"
    assert row["parameter"].startswith("damper.main_stiffness")
    assert "main-stage stiffness" in row["parameter"]  # its meaning beside it
    cases = page.tables["calibration-cases"]
    case = dict(zip(cases[0], cases[1], strict=True))
    assert case["measured ± σ"] == "40.00 ± 0.50 Hz" and case["after"] == "40.30 Hz"
    assert (case["before [σ]"], case["after [σ]"]) == ("+9.40", "+0.60")
    assert case["case"] == "g10_full_wot" and case["target"] == "clutch frequency"
    assert "shuffle target not found" in page.text("warnings")
    figures = [a["id"] for t, a in page.tags if t == "figure"]
    assert "calibration-convergence" in figures
    changed = page.tables["changed-parameters"]
    # 18994 N m/rad, shown in the unit of the initial set: 18994 π / 180 = 331.508 Nm/deg, to 4
    # significant digits (torsion.display)
    assert changed[1][:3] == ["damper.main_stiffness", "379.0 Nm/deg", "331.5 Nm/deg"]


@pytest.mark.parametrize(
    ("chi2", "warning", "trusted"),
    [(0.8, None, True), (96.0, "chi2/dof 96 > 3: the model does not explain the targets", False)],
)
def test_the_calibration_badge_tells_a_bad_fit(tmp_path, chi2, warning, trusted):
    # issue 11: above chi2/dof 3 the report's calibration section carries a warning badge
    root = tmp_path / "results"
    folder = write_calibration(root / "calibration")
    data = json.loads((folder / "calibration.json").read_text())
    data["chi2_per_dof"] = chi2
    for entry in data["parameters"].values():  # the fixture has one parameter at its bound
        if isinstance(entry, dict) and entry.get("bounds"):
            entry["bounds"] = [0.5 * entry["value"], 2.0 * entry["value"]]
    data["quality"] = {
        "chi2_per_dof": chi2,
        "warning": warning,
        "worst": [{"case": "g10_full_wot", "target": "clutch frequency", "residual_sigma": -9.8}],
    }
    (folder / "calibration.json").write_text(json.dumps(data))
    html, context = build_report(root, workers=1)
    assert context["calibration"]["trusted"] is trusted
    badge = re.search(r'<span class="badge (ok|bad)" id="calibration-badge"[^>]*>([^<]*)<', html)
    assert badge is not None
    assert badge.group(1) == ("ok" if trusted else "bad")
    assert f"{chi2:g}" in badge.group(2)
    assert "g10_full_wot clutch frequency (-9.8 σ)" in html
