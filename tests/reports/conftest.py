"""A synthetic campaign and its report, built once for the report and recording tests."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tests.reports.campaign import HOSTILE, make_campaign

TRACKING_WARNING = "channel 'gearbox_input': 2 edges missing near 14.2 s, interpolated"


@pytest.fixture(scope="session")
def campaign(tmp_path_factory) -> Path:
    """Gears 8 and 10 at full load (WOT), with a hostile channel name; gear 8 not simulated."""
    root = make_campaign(
        tmp_path_factory.mktemp("campaign") / "results",
        gears=(8, 10),
        hostile=True,
        simulate_missing=("run_g08_full_wot",),
    )
    # a warning from tracking, to be carried into the report
    path = root / "tracking" / "run_g10_full_wot.json"
    data = json.loads(path.read_text())
    data["warnings"].append(TRACKING_WARNING)
    data["warnings"].append(f"channel {HOSTILE}: odd name")
    path.write_text(json.dumps(data))
    return root


@pytest.fixture(scope="session")
def report(campaign, tmp_path_factory):
    """The report of ``campaign`` drawn in a process pool of two workers."""
    from torsion.reports.report.html import write_report

    path = tmp_path_factory.mktemp("report") / "report.html"
    stats = write_report(campaign, path, workers=2)
    return stats, path.read_text(encoding="utf-8")
