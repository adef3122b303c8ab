"""Shared fixtures of the live-mode tests: the sample campaign's sensors, one replay of the
10th-gear full-load WOT log at ``--rate max`` with an injected clock (shared by the module's
tests), and the real CAN logs (skipped with a reason when the shared data is absent)."""

from __future__ import annotations

import os
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "sample_data"
WOT = SAMPLE / "logs" / "g10_full_wot.mcap"


def _external() -> Path:
    if "TORSION_TEST_DATA" in os.environ:
        return Path(os.environ["TORSION_TEST_DATA"])
    # beside the clone, or beside the clone a worktree (wt/NAME) belongs to
    for base in (ROOT.parent, ROOT.parent.parent):
        candidate = base / "shared" / "data" / "external"
        if candidate.is_dir():
            return candidate
    return ROOT.parent / "shared" / "data" / "external"


def external_file(relative: str) -> Path:
    path = _external() / relative
    if not path.is_file():
        pytest.skip(f"real test log {relative} not found under {_external()} (shared data absent)")
    return path


def sample_sensors() -> dict:
    manifest = tomllib.loads((SAMPLE / "manifest.toml").read_text())
    return {
        s["channel"]: {k: v for k, v in s.items() if k != "channel"} for s in manifest["sensors"]
    }


@pytest.fixture(scope="module")
def wot_replay(tmp_path_factory):
    """The WOT log replayed at max rate (ManualClock), saved as it arrived: (summary, saved)."""
    from torsion.workflow.live import LiveSession, LiveSettings, ManualClock
    from torsion.workflow.live.sources import ReplaySource

    saved = tmp_path_factory.mktemp("live") / "saved.mcap"
    settings = LiveSettings(sensors=sample_sensors(), name_prefix="g10_full_wot", update_s=0.5)
    session = LiveSession([ReplaySource(WOT, rate=None)], settings, clock=ManualClock(), save=saved)
    return session.run(), saved
