"""What a warning means for the user: its kind, severity and category (issue 27).

Warnings are born as texts in every layer (ingest, tracking, calibration, simulation, the report)
and cross process and file boundaries as texts: ``summary.json``, ``calibration.json`` and the
tracking JSON files store them as strings, and the campaign reads them back from there. So the
classification reads the text, in this one place, by the rules of :data:`RULES`:

- **result** (severity 3): the warning changed what was calibrated, simulated or reported — a
  target dropped, a run not tracked or not simulated, a fit at a bound, a misfit, a sensor that
  cannot be trusted, a parameter the targets do not determine;
- **data** (severity 2): the measurement was repaired or is doubtful where it was read — bridged
  dropouts, irregular teeth, tooth-pitch harmonics next to engine orders, too fast a sweep;
- **note** (severity 1): information (a target the chosen fidelity cannot predict, a prior taken
  as exact).

A text no rule knows is a *data* warning of the category "other": counted on the console and
listed in ``warnings.txt``, never silently dropped. The console (:mod:`torsion.cli.notices`),
``warnings.txt`` (:mod:`torsion.workflow.campaign`) and the report's warnings section group by
:func:`group`.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

RESULT, DATA, NOTE = "result", "data", "note"
KINDS = (RESULT, DATA, NOTE)  # in the order they are shown
SEVERITY = {RESULT: 3, DATA: 2, NOTE: 1}

# (kind, category, pattern): the first rule whose pattern is found in the text decides
RULES: tuple[tuple[str, str, str], ...] = (
    # a target the chosen fidelity cannot predict is left out by design: a note
    (NOTE, "targets the fidelity cannot predict", r"cannot be predicted at fidelity"),
    (NOTE, "priors", r"no prior sd in the parameter set"),
    # "not tracked jointly" of a fast sweep is tracking quality, not a run dropped
    (DATA, "sweep rate", r"sweep .* too fast|too fast to separate"),
    (RESULT, "sensor not trusted", r"suspect|cannot be trusted|not trusted|likelier cause"),
    (RESULT, "targets dropped", r"no [\w -]*target|target[s]? dropped|rejected"),
    (RESULT, "runs dropped", r"run skipped|not tracked|not simulated|no speed\b|not read"),
    (RESULT, "fit at a bound", r"at a bound"),
    (RESULT, "misfit", r"[+-]?\d+(\.\d+)? sigma\b|one-sided residuals|fits disagree|chi2/dof"),
    (RESULT, "undetermined parameters", r"not determined|undetermined"),
    (RESULT, "posterior", r"autocorrelation|effective samples|walkers"),
    (DATA, "dropouts", r"dropout|missing pulses|signal loss"),
    (DATA, "irregular teeth", r"irregular tooth"),
    (DATA, "tooth spacing", r"tooth-pitch|tooth spacing|pitch error"),
    (DATA, "noise pulses", r"extra pulses"),
    (DATA, "reference marks", r"index pulse|reference mark|no gap found"),
    (DATA, "unreadable records", r"malformed|not understood|skipped|transport protocol"),
    (DATA, "order reach", r"carries engine order|order reach|cannot carry"),
    (DATA, "orders not separated", r"not separated by the order map"),
)
_COMPILED = tuple((kind, category, re.compile(p, re.I)) for kind, category, p in RULES)
OTHER = "other"


@dataclass(frozen=True)
class Classified:
    """One warning with what it means: ``kind`` (result / data / note), ``severity`` (3 / 2 / 1),
    ``category`` (for grouping: "tooth spacing", "dropouts", …)."""

    text: str
    kind: str
    category: str

    @property
    def severity(self) -> int:
        return SEVERITY[self.kind]


def classify(text: str) -> Classified:
    """The kind and category of one warning text (:data:`RULES`; unknown: data, "other")."""
    text = str(text)
    for kind, category, pattern in _COMPILED:
        if pattern.search(text):
            return Classified(text, kind, category)
    return Classified(text, DATA, OTHER)


@dataclass(frozen=True)
class Group:
    """The warnings of one kind, with the count per category (most first)."""

    kind: str
    items: tuple[Classified, ...]

    @property
    def categories(self) -> list[tuple[str, int]]:
        counts: dict[str, int] = {}
        for item in self.items:
            counts[item.category] = counts.get(item.category, 0) + 1
        return sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))

    def headline(self) -> str:
        """ "17 data warnings: tooth spacing 9, dropouts 5, …"."""
        n = len(self.items)
        name = {RESULT: "result warning", DATA: "data warning", NOTE: "note"}[self.kind]
        parts = ", ".join(f"{c} {k}" for c, k in self.categories)
        return f"{n} {name}{'s' if n != 1 else ''}: {parts}"


def group(texts) -> list[Group]:
    """The warnings by kind (result, data, note; empty kinds left out), each text once, in
    their order within a kind."""
    seen = list(dict.fromkeys(str(t) for t in texts))
    classified = [classify(t) for t in seen]
    return [
        Group(kind, tuple(c for c in classified if c.kind == kind))
        for kind in KINDS
        if any(c.kind == kind for c in classified)
    ]


def relative(text: str, folders) -> str:
    """``text`` with every absolute path under one of ``folders`` written relative to it
    (the longest folder first): the campaign's files named as the user wrote them."""
    for folder in sorted((str(f).rstrip("/") for f in folders if f), key=len, reverse=True):
        if folder and folder != ".":
            text = text.replace(folder + "/", "")
    return text
