"""Every command's help is plain text and names only what an installed package has (issue 27):
no reST markup (``x``, :func:`x`), no repository paths (docs/…, model/engine.py: a wheel has no
docs/ and installs the folders as torsion.<name>), and every module it names imports."""

from __future__ import annotations

import argparse
import importlib
import re

from torsion.cli.main import build_parser, plain


def _parsers(parser, name="torsion"):
    yield name, parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub_name, sub in action.choices.items():
                yield from _parsers(sub, f"{name} {sub_name}")


def _resolves(dotted: str) -> bool:
    """A module, or an attribute of a module, of the installed package."""
    parts = dotted.split(".")
    for cut in range(len(parts), 1, -1):
        try:
            module = importlib.import_module(".".join(parts[:cut]))
        except ImportError:
            continue
        obj = module
        for attr in parts[cut:]:
            if not hasattr(obj, attr):
                return False
            obj = getattr(obj, attr)
        return True
    return False


def test_every_help_is_plain_text_naming_what_the_package_has():
    seen = 0
    for name, parser in _parsers(build_parser()):
        text = parser.format_help()
        seen += 1
        assert "``" not in text and not re.search(r":[a-z]+:`", text), name
        paths = re.findall(r"\b[\w.-]+/[\w./-]*\.(?:py|md)\b", text)
        assert not paths, f"{name} --help names repository files: {paths}"
        assert "docs/" not in text, name
        for dotted in re.findall(r"\btorsion(?:\.\w+)+", text):
            assert _resolves(dotted.rstrip(".")), (
                f"{name} --help names {dotted}, which is not there"
            )
    assert seen > 12  # every command and the optimize subcommand


def test_plain_strips_the_markup_of_a_docstring():
    assert plain("that is ``torsion run`` (:func:`demo_plan`, :mod:`~torsion.x`)") == (
        "that is torsion run (demo_plan, torsion.x)"
    )
