"""The report as a document of sections (reports/report/document.py, sections.py).

The page must be exactly its sections, in the documented order (``html.SECTION_IDS``, the order
of the monolithic template they replaced), each drawn by its own partial from its own view: the
text of every ``<section>`` of the page equals its partial rendered alone, the header's counts
are the sums of the sections' own counts, and every figure lies in the section that counted it.
"""

from __future__ import annotations

from html.parser import HTMLParser

import pytest
from torsion.reports.report.document import Report, Section, environment
from torsion.reports.report.html import SECTION_IDS

NAV = {  # the navigation labels of the monolithic template
    "summary": "Summary",
    "cases": "Cases",
    "table1": "Resonance per gear",
    "modal": "Modal",
    "calibration": "Calibration",
}


class Outline(HTMLParser):
    """The page's top-level sections (children of <main>): their ids, texts and figure ids;
    the navigation links; the header text."""

    def __init__(self, text: str):
        super().__init__(convert_charrefs=True)
        self.sections: dict[str, dict] = {}
        self.nav: list[tuple[str, str]] = []
        self.header: list[str] = []
        self._depth = 0  # <section> nesting inside <main>
        self._main = False
        self._current: str | None = None
        self._link: list[str] | None = None
        self._in_header = False
        self.feed(text)
        self.close()

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag == "main":
            self._main = True
        elif tag == "header":
            self._in_header = True
        elif tag == "section" and self._main:
            if self._depth == 0:
                self._current = attrs["id"]
                self.sections[self._current] = {"text": [], "figures": [], "cases": []}
            elif "case" in (attrs.get("class") or ""):
                self.sections[self._current]["cases"].append(attrs["id"])
            self._depth += 1
        elif tag == "figure" and self._current:
            self.sections[self._current]["figures"].append(attrs["id"])
        elif tag == "a" and self._in_header:
            self._link = [attrs["href"]]

    def handle_endtag(self, tag):
        if tag == "section" and self._main:
            self._depth -= 1
            if self._depth == 0:
                self._current = None
        elif tag == "header":
            self._in_header = False
        elif tag == "a" and self._link is not None:
            self.nav.append((self._link[0], "".join(self._link[1:]).strip()))
            self._link = None

    def handle_data(self, data):
        if self._link is not None:
            self._link.append(data)
        if self._in_header:
            self.header.append(data)
        if self._current:
            self.sections[self._current]["text"].append(data)


def _words(parts) -> str:
    return " ".join("".join(parts).split())


@pytest.fixture(scope="module")
def outline(report) -> Outline:
    return Outline(report[1])


def test_sections_in_the_documented_order(report, outline):
    stats, _ = report
    assert SECTION_IDS == ("summary", "cases", "table1", "modal", "calibration", "warnings")
    assert tuple(stats.sections) == SECTION_IDS
    assert tuple(stats.context["sections"]) == SECTION_IDS
    assert tuple(outline.sections) == SECTION_IDS  # <main> holds the sections, nothing else
    # the navigation names every section, in order, by its anchor
    assert [href for href, _ in outline.nav] == [f"#{s}" for s in SECTION_IDS]
    labels = dict(zip(SECTION_IDS, (label for _, label in outline.nav), strict=True))
    assert {k: labels[k] for k in NAV} == NAV
    assert labels["warnings"] == f"Warnings ({stats.warnings})"


def test_each_section_is_its_partial_rendered_alone(report, outline):
    """Rebuild every section's HTML from its view with its own partial, outside the page: the
    page's section text must be that, word for word (nothing lost, nothing added by the page)."""
    stats, _ = report
    context = stats.context
    env = environment()
    templates = {s: f"section_{s}.html.j2" for s in SECTION_IDS}
    for section in SECTION_IDS:
        alone = Outline(
            "<main><section id='x'>"
            + env.get_template(templates[section]).render(**context)
            + "</section></main>"
        )
        assert _words(alone.sections["x"]["text"]) == _words(outline.sections[section]["text"])
        assert alone.sections["x"]["figures"] == outline.sections[section]["figures"]


def test_counts_are_the_sections_sums(report, outline):
    stats, html = report
    figures = {s: outline.sections[s]["figures"] for s in SECTION_IDS}
    # every figure in the section that drew it
    assert figures["summary"] == [] and figures["warnings"] == []
    assert figures["table1"] == ["table1-plot"]
    assert {"calibration-convergence", "calibration-residuals"} <= set(figures["calibration"])
    assert all(f.startswith("modal-") for f in figures["modal"]) and len(figures["modal"]) == 3
    assert all(f.startswith("case-") for f in figures["cases"])
    assert stats.figures == sum(len(v) for v in figures.values()) == html.count("<figure")
    # one sub-section per case, in the order of runs.csv
    cases = outline.sections["cases"]["cases"]
    assert cases == [c["slug"] for c in stats.context["cases"]]
    assert cases == ["case-run_g08_full_wot", "case-run_g10_full_wot"]
    header = _words(outline.header)
    assert f"{stats.cases} cases · {stats.figures} figures · {stats.warnings} warnings" in header
    groups = stats.context["warnings"]
    assert stats.warnings == sum(len(v) for v in groups.values()) > 0


def test_a_section_id_is_an_anchor_so_it_is_unique():
    report = Report(title="t", results_dir="r", generated="g")
    report.add(Section("cases", "Cases", "section_cases.html.j2", {"cases": []}))
    with pytest.raises(ValueError, match="already has a section 'cases'"):
        report.add(Section("cases", "Cases", "section_cases.html.j2", {"cases": []}))
    # a report of one section renders that section alone, escaped, under the page's CSP
    report.title = "<b>t</b>"
    report.sections[0].view["colormap_places"] = ["<i>x</i>"]
    html = report.render()
    assert "&lt;b&gt;t&lt;/b&gt;" in html and "&lt;i&gt;x&lt;/i&gt;" in html and "<i>" not in html
    assert "No cases." in html and "default-src &#39;none&#39;; img-src data:" in html
    assert Outline(html).nav == [("#cases", "Cases")]


def test_a_tip_in_case_says_what_it_is():
    # a tip-in run (runs.csv kind tip_in) is not a run-up: its verdict says so, whatever it holds
    from torsion.reports.report.results import Case
    from torsion.reports.report.views import case_verdict

    tip = Case(run="t10_full_tipin_t01", gear=10, load="full", row={"kind": "tip_in"})
    verdict = case_verdict(tip, 8.0, 20.0)
    assert verdict["status"] == "incomplete" and verdict["text"].startswith("tip-in test")
    run_up = Case(run="g10_full_wot_r01", gear=10, load="full", row={"kind": "run_up"})
    assert case_verdict(run_up, 8.0, 20.0)["text"] == "no measured tracking"


def test_counts_read_as_integers_and_measures_to_four_digits():
    from torsion.reports.report.model_view import _display

    assert _display(6.0) == "6" and _display([1.0, 5.0, 3.0]) == "1, 5, 3"
    assert _display(379.0, "Nm/deg") == "379.0" and _display(0.43472) == "0.4347"
