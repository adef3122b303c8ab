"""Test-session setup shared by every test folder.

The tests must import the workbench the way users do, as the installed ``torsion`` namespace.
``python -m pytest`` puts the working directory on ``sys.path``; from the repository root that
would make the bare folders (``model``, ``ingest``, …) importable and hide a module that still
refers to one of them, so the repository root is taken off the path here.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != ROOT]


def pytest_runtest_logstart(nodeid, location):
    """Progress for the slow tests (marked ``slow``, a minute or more each) under ``-q``, where
    a dot comes only when a test ends: each one's name as it starts. Under pytest-xdist the
    controlling process, which prints, collects no items: there a run of ``-m slow`` names
    every test."""
    item = _ITEMS.get(nodeid)
    config = _REPORTER.get("config")
    reporter = config.pluginmanager.get_plugin("terminalreporter") if config else None
    if reporter is None:
        return
    if item is not None:
        slow = item.get_closest_marker("slow") is not None
    else:
        slow = (getattr(config.option, "markexpr", "") or "").strip() == "slow"
    if not slow:
        return
    if reporter.verbosity <= 0:
        if getattr(reporter._tw, "width_of_current_line", 0):
            reporter.write("\n")  # after the dots of the tests before it
        reporter.write_line(f"[slow test] {nodeid} …")


_ITEMS: dict = {}
_REPORTER: dict = {}


def pytest_configure(config):
    _REPORTER["config"] = config


def pytest_collection_modifyitems(session, config, items):
    _ITEMS.update({item.nodeid: item for item in items})
