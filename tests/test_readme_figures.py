"""The README's figures come from one generated file, docs/figures.json (tests/readme_figures.py):
each marked figure equals the file's text for its key, each of the file's figures is quoted, and
the check catches an edited figure and a figure quoted twice with two values."""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path

HERE = Path(__file__).resolve().parent


def _module():
    spec = importlib.util.spec_from_file_location("readme_figures", HERE / "readme_figures.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_readme_quotes_the_generated_figures():
    figures_module = _module()
    figures = json.loads(figures_module.FIGURES.read_text("utf-8"))
    text = figures_module.README.read_text("utf-8")
    assert figures_module.spans(text), "the README marks no figure"
    assert figures_module.check_all(figures) == []


def test_the_check_fails_when_a_quoted_figure_is_edited():
    figures_module = _module()
    figures = json.loads(figures_module.FIGURES.read_text("utf-8"))
    text = figures_module.README.read_text("utf-8")
    _line, key, shown = figures_module.spans(text)[0]
    # a copy of the README with one digit of its first figure changed
    digit = next(c for c in shown if c.isdigit())
    edited = shown.replace(digit, str((int(digit) + 1) % 10), 1)
    marked = f"<!--fig:{key}-->{shown}<!--/fig-->"
    copy = text.replace(marked, f"<!--fig:{key}-->{edited}<!--/fig-->", 1)
    problems = figures_module.check(copy, figures, elsewhere=figures_module.quoted_elsewhere())
    assert len(problems) == 1 and key in problems[0] and repr(edited) in problems[0]
    # the same figure quoted a second time with another value
    twice = text + f"\nagain: <!--fig:{key}-->{edited}<!--/fig-->\n"
    assert (
        len(figures_module.check(twice, figures, elsewhere=figures_module.quoted_elsewhere())) == 1
    )
    # a figure of the file the README no longer quotes, and a key the file does not have
    dropped = text.replace(marked, shown)
    if text.count(marked) == 1:
        assert any(
            "quoted nowhere" in p
            for p in figures_module.check(
                dropped, figures, elsewhere=figures_module.quoted_elsewhere()
            )
        )
    unknown = text + "\n<!--fig:demo.no_such_figure-->1 m<!--/fig-->\n"
    assert any(
        "no_such_figure" in p
        for p in figures_module.check(unknown, figures, elsewhere=figures_module.quoted_elsewhere())
    )


def test_the_readme_names_only_what_a_clone_has():
    """No link or path out of the repository (../shared/… is this machine's, not a clone's)."""
    text = _module().README.read_text("utf-8")
    assert "../" not in text
