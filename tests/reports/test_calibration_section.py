"""The report's calibration section shows what an engineer reads, not calibration.json (issue 27).

Input: a real calibration.json (``data/demo_calibration.json``, written by ``torsion demo``: four
free parameters, the sigma parts, the identifiability, 27 targets in 10 cases). Independent truths:
the file's own numbers (the calibrated damper stiffness 413.316 ± 7.172 Nm/deg, shown as
"413.3 ± 7.2"), its keys (none may appear in the section's text), and its optimiser message (not
shown either).
"""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

from torsion.reports.report.document import Report, Section
from torsion.reports.report.results import load_results
from torsion.reports.report.views import calibration_view

DATA = Path(__file__).parent / "data" / "demo_calibration.json"
SNAKE = re.compile(r"^[a-z][a-z0-9]*(_[a-z0-9]+)+$")


def _keys(value) -> set[str]:
    """Every key of the JSON document, at every depth."""
    out: set[str] = set()
    if isinstance(value, dict):
        for k, v in value.items():
            out.add(k)
            out |= _keys(v)
    elif isinstance(value, list):
        for v in value:
            out |= _keys(v)
    return out


def _section_text(root: Path) -> tuple[str, dict]:
    calibration = calibration_view(load_results(root))
    report = Report(title="t", results_dir=str(root), generated="g")
    view = {"calibration": calibration}
    report.add(Section("calibration", "Calibration", "section_calibration.html.j2", view))
    html = report.render()
    start = html.index('<section id="calibration"')
    section = html[start : html.index("</section>", start)]
    text = re.sub(r"<[^>]+>", " ", section)
    return " ".join(text.replace("&#39;", "'").split()), calibration


def _results(tmp_path: Path) -> Path:
    root = tmp_path / "results"
    (root / "calibration").mkdir(parents=True)
    shutil.copy(DATA, root / "calibration" / "calibration.json")
    return root


def test_no_key_and_no_optimiser_message_of_calibration_json_is_shown(tmp_path):
    data = json.loads(DATA.read_text(encoding="utf-8"))
    text, _view = _section_text(_results(tmp_path))
    names = set(data["parameters"]) | {c["case"] for c in data["cases"]}
    names |= {part for n in names for part in n.split(".")}  # names, not keys
    keys = {k for k in _keys(data) if SNAKE.match(k) and k not in names}
    assert {"chi2_per_dof", "stderr_measurement", "case_fits", "residual_after"} <= keys
    shown = sorted(k for k in keys if re.search(rf"(?<![\w.]){re.escape(k)}(?![\w.])", text))
    assert not shown, f"raw keys of calibration.json in the section: {shown}"
    assert "fingerprint" in data and "fingerprint" not in text
    assert data["message"] not in text  # "`xtol` termination condition is satisfied."
    assert "…" not in text  # nothing cut


def test_the_section_carries_the_files_numbers_to_four_digits(tmp_path):
    data = json.loads(DATA.read_text(encoding="utf-8"))
    text, view = _section_text(_results(tmp_path))
    stiffness = data["parameters"]["damper.main_stiffness"]["display"]
    assert round(stiffness["value"], 1) == 413.3 and round(stiffness["stderr"], 1) == 7.2
    rows = {p["name"]: p for p in view["parameters"]}
    assert rows["damper.main_stiffness"]["calibrated"] == "413.3 ± 7.2"
    assert rows["damper.main_stiffness"]["parts"] == "3.75 / 6.12"  # measurement / model
    assert rows["damper.main_stiffness"]["change"] == "+9.1 %"  # 413.3 / 379 - 1
    assert "413.3 ± 7.2" in text and "The fit is good: χ²/dof 0.0422" in text
    # every counted target in a row of its own, its residual in sigma
    counted = [c for c in data["cases"] if not c.get("derived")]
    assert len(view["cases"]) == len(data["cases"])
    first = view["cases"][0]
    assert first["after_sigma"] == f"{counted[0]['residual_after']:+.2f}"
    # the correlation matrix (a figure of its own), not "a table of 2 entries"
    assert view["correlation_names"] == data["correlation"]["parameters"]
    assert "a table of" not in text and "entries (in the JSON file)" not in text
