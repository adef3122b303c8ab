"""The report in a real browser: headless Chromium loads it offline with no console errors, every
figure decoded and drawn with a non-zero size, nothing fetched but the file itself and its inline
images, no script run (the hostile channel name's alert never opens). A full-page screenshot is
kept in ``test-artifacts/`` (or ``$TORSION_TEST_ARTIFACTS``)."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest

from tests.reports.chromium import chromium_path, load_page

pytestmark = pytest.mark.browser

ARTIFACTS = Path(
    os.environ.get("TORSION_TEST_ARTIFACTS", Path(__file__).resolve().parents[2] / "test-artifacts")
)

CHECK = """
(() => {
  const images = [...document.images].map(img => {
    const box = img.getBoundingClientRect();
    return {id: img.closest('figure') ? img.closest('figure').id : '', complete: img.complete,
            natural: [img.naturalWidth, img.naturalHeight], rendered: [box.width, box.height]};
  });
  return JSON.stringify({
    images,
    sections: [...document.querySelectorAll('main > section')].map(s => s.id),
    cases: [...document.querySelectorAll('section.case')].map(s => s.id),
    scripts: document.scripts.length,
    hostile: [...document.querySelectorAll('td')].some(
      td => td.textContent === '<script>alert(1)</script>'),
    title: document.title,
  });
})()
"""


@pytest.fixture(scope="module")
def chromium():
    path = chromium_path()
    if path is None:
        pytest.skip(
            "headless Chromium not installed (/usr/bin/chromium): "
            "apt-get install -y --no-install-recommends chromium"
        )
    return path


@pytest.mark.slow  # 10 s or more on 2 shared cores (issue 27's quick tier)
def test_report_renders_in_headless_chromium(chromium, report):
    stats, _ = report
    screenshot = ARTIFACTS / "report.png"
    page = load_page(stats.path.resolve().as_uri(), CHECK, screenshot, binary=chromium)
    result = json.loads(page.evaluated)

    assert page.errors == [], page.errors  # console errors, exceptions, CSP violations
    assert page.dialogs == []  # no alert(1)
    assert result["scripts"] == 0
    assert result["hostile"]  # the hostile name shows as text
    assert result["sections"] == ["summary", "cases", "table1", "modal", "calibration", "warnings"]
    assert result["cases"] == ["case-run_g08_full_wot", "case-run_g10_full_wot"]
    assert len(result["images"]) == stats.figures
    for image in result["images"]:
        assert image["complete"], image["id"]
        assert min(image["natural"]) > 0, image["id"]  # decoded
        assert min(image["rendered"]) > 0, image["id"]  # laid out with a size
    schemes = {url.split(":", 1)[0] for url in page.requests}
    assert schemes <= {"file", "data"}, page.requests
    assert screenshot.stat().st_size > 50_000
    with open(screenshot, "rb") as handle:
        assert handle.read(8) == b"\x89PNG\r\n\x1a\n"
