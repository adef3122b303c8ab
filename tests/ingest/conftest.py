"""Shared fixtures: the real CAN logs in $TORSION_TEST_DATA (default ../shared/data/external
beside the clone; tests skip when absent)."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

EXTERNAL = Path(
    os.environ.get(
        "TORSION_TEST_DATA",
        Path(__file__).resolve().parents[2].parent / "shared" / "data" / "external",
    )
)


def external_file(relative: str) -> Path:
    path = EXTERNAL / relative
    if not path.is_file():
        pytest.skip(f"real test log {relative} not found under {EXTERNAL} (shared data absent)")
    return path


@pytest.fixture
def truck_log() -> Path:
    return external_file("systemscyber/truck_drive_normal.log")


@pytest.fixture
def idle_mf4() -> Path:
    return external_file("css-electronics/truck_idle_j1939.MF4")


@pytest.fixture
def tp_mf4() -> Path:
    return external_file("css-electronics/j1939_transport_protocol.MF4")


@pytest.fixture(scope="session")
def truck_signals():
    from torsion.ingest import canlogs, j1939

    path = EXTERNAL / "systemscyber/truck_drive_normal.log"
    if not path.is_file():
        pytest.skip(f"real test log not found: {path}")
    log = canlogs.read_candump(path)
    return log, j1939.decode(log.can_frames)
