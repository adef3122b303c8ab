"""A command's parser is built from its own module (issue 29, item 5: start-up).

Truth: the full parser, built from every command module: each command the static map names
must be registered by that module and no other, every registered command must be in the map,
and the one-module parser must parse a command line to the same namespace as the full one.
"""

from __future__ import annotations

import argparse
import importlib
import json
import subprocess
import sys

import pytest

from torsion.cli.main import COMMAND_MODULES, COMMANDS, build_parser, command_of


def _registered() -> dict[str, str]:
    out = {}
    for name in COMMAND_MODULES:
        parser = argparse.ArgumentParser()
        sub = parser.add_subparsers(dest="command")
        importlib.import_module(name).register(sub)
        for command in sub.choices:
            assert command not in out, f"{command} registered by {out.get(command)} and {name}"
            out[command] = name
    return out


def test_the_map_names_the_module_of_every_command():
    assert COMMANDS == _registered()


def test_the_command_word_after_top_level_flags():
    assert command_of(["simulate", "--gear", "10"]) == "simulate"
    assert command_of(["--debug", "track", "run.csv"]) == "track"
    assert command_of(["--help"]) is None
    assert command_of(["--version"]) is None
    assert command_of([]) is None
    assert command_of(["simulat"]) is None  # not a command: the full parser says so


@pytest.mark.parametrize(
    "argv",
    [
        ["simulate", "--gear", "8", "--end-time", "2", "--out", "x.csv"],
        ["track", "run.csv", "--orders", "3,6"],
        ["calibrate", "folder", "--free", "damper.main_stiffness", "--out", "o", "--workers", "2"],
    ],
)
def test_one_module_parses_as_the_full_parser(argv):
    full = vars(build_parser().parse_args(argv))
    lazy = vars(build_parser(command_of(argv)).parse_args(argv))
    assert lazy == full


def test_simulate_imports_no_other_command_module():
    probe = (
        "import sys\n"
        "from torsion.cli.main import build_parser, command_of\n"
        "argv = ['simulate', '--gear', '10', '--out', 'x.csv']\n"
        "build_parser(command_of(argv)).parse_args(argv)\n"
        "import json\n"
        "print(json.dumps(sorted(m for m in sys.modules if m.startswith('torsion.cli.'))))\n"
    )
    out = subprocess.run(
        [sys.executable, "-c", probe], check=True, capture_output=True, text=True
    ).stdout
    loaded = json.loads(out)
    others = set(COMMAND_MODULES) - {"torsion.cli.model"}
    assert not others & set(loaded), loaded
