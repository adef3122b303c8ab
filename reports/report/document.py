"""The report as a document of sections, after MNE-Python's ``Report``.

A :class:`Report` holds its :class:`Section` s in page order; each section carries the data it
computed (its *view*) and the jinja partial that draws it (``reports/templates/sections/``).
:meth:`Report.render` renders every partial with autoescaping, then the page
(``report.html.j2``: head, Content-Security-Policy, navigation) iterates over the rendered
sections. A partial sees only its own view and the page facts (:attr:`Report.page`), so a new
section is one builder function and one partial, added with :meth:`Report.add`.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from .views import num, pct, sig

CSP = (
    "default-src 'none'; img-src data:; style-src 'unsafe-inline'; "
    "base-uri 'none'; form-action 'none'"
)


@dataclass
class Section:
    """One section of the page: its anchor, its navigation label, its partial and its data."""

    id: str  # the HTML id and the navigation anchor
    nav: str  # the navigation label
    template: str  # the partial under reports/templates/
    view: dict[str, Any] = field(default_factory=dict)  # what the partial renders
    figures: int = 0  # figures the section draws (the header's count)
    warnings: int = 0  # warnings the section lists (the header's count)
    cases: int = 0  # cases the section shows (the header's count)


@dataclass
class Report:
    """The sections of one report, in page order, and the facts of the page around them."""

    title: str
    results_dir: str
    generated: str
    sections: list[Section] = field(default_factory=list)
    extra: dict[str, Any] = field(default_factory=dict)  # context entries of no section

    def add(self, section: Section) -> Section:
        """Append ``section`` to the page (ids are anchors, so they must be unique)."""
        if any(s.id == section.id for s in self.sections):
            raise ValueError(f"the report already has a section {section.id!r}")
        self.sections.append(section)
        return section

    def section(self, section_id: str) -> Section:
        return next(s for s in self.sections if s.id == section_id)

    @property
    def n_figures(self) -> int:
        return sum(s.figures for s in self.sections)

    @property
    def n_warnings(self) -> int:
        return sum(s.warnings for s in self.sections)

    @property
    def n_cases(self) -> int:
        return sum(s.cases for s in self.sections)

    @property
    def page(self) -> dict[str, Any]:
        """What every template may use besides its own view."""
        return {
            "title": self.title,
            "csp": CSP,
            "generated": self.generated,
            "results_dir": self.results_dir,
            "n_figures": self.n_figures,
            "n_warnings": self.n_warnings,
            "n_cases": self.n_cases,
            **self.extra,
        }

    def context(self) -> dict[str, Any]:
        """Every section's view merged with the page facts: what :class:`ReportStats` keeps
        (the tests and the command line read cases, warnings and counts from it)."""
        merged: dict[str, Any] = {}
        for s in self.sections:
            merged.update(s.view)
        return {**merged, **self.page, "sections": [s.id for s in self.sections]}

    def render(self) -> str:
        """The page: each section's partial rendered with its view, inside ``report.html.j2``."""
        from markupsafe import Markup

        env = environment()
        page = self.page
        rendered = [
            {
                "id": s.id,
                "nav": s.nav,
                "html": Markup(env.get_template(s.template).render(**page, **s.view)),
            }
            for s in self.sections
        ]
        return env.get_template("report.html.j2").render(**page, sections=rendered)


def environment():
    """The jinja environment of the report: autoescaping, strict undefined, number filters."""
    import jinja2

    env = jinja2.Environment(
        loader=jinja2.PackageLoader("torsion.reports", "templates"),
        autoescape=True,
        undefined=jinja2.StrictUndefined,
        trim_blocks=True,
        lstrip_blocks=True,
    )
    env.filters["num"] = num
    env.filters["pct"] = pct
    env.filters["sig"] = sig
    return env
