"""The README's console examples are what the commands print today (tests/readme_examples.py).

A changed figure fails here until the README is regenerated with
``python tests/readme_examples.py --write``.
"""

from __future__ import annotations

import importlib.util
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent


def _examples_module():
    spec = importlib.util.spec_from_file_location("readme_examples", HERE / "readme_examples.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_the_checker_catches_a_stale_figure():
    ex = _examples_module()
    printed = "   7      44.71 Hz    21.1%  clutch       s (90.1%)\nwall time 3.40 s\n"
    assert ex.compare(["   7      44.71 Hz     8.3%  clutch       s (90.1%)"], printed)
    assert not ex.compare(["   7      44.71 Hz    21.1%  clutch       s (90.1%)", "…"], printed)
    assert not ex.compare(["wall time 1.6 s"], printed)  # machine-dependent: shape only
    assert not ex.compare(["   7      44.71 Hz  …  clutch  …"], printed)


@pytest.mark.slow
def test_readme_console_examples_are_current(capsys):
    ex = _examples_module()
    rc = ex.main([])
    assert rc == 0, capsys.readouterr().err
