"""Shared analytic runs for the tracking tests (truth known in closed form)."""

from __future__ import annotations

from types import SimpleNamespace

import pytest
from torsion.ingest.tracking import synthetic as sy

# The study's simulated gearbox-input resonance (Figure 9): 71.9 rpm peak at 850 rpm, 42.5 Hz.
TRUTH = SimpleNamespace(rate_hz=2048.0, peak_rpm=71.9, critical_rpm=850.0, width_rpm=120.0)


def resonant_run(sweep_factor: float = 1.0, direction: str = "up", width_rpm: float = 120.0):
    """Gearbox input with a 3rd-order resonance; 650 → 2000 rpm in 10 s / sweep_factor."""
    start, end = (650.0, 2000.0) if direction == "up" else (2000.0, 650.0)
    component = sy.OrderComponent(3.0, TRUTH.peak_rpm, TRUTH.critical_rpm, width_rpm, 30.0)
    channels = {"gearbox_input": sy.SyntheticChannel([component], noise_rms_rpm=0.2)}
    run = sy.swept_run(channels, start, end, 10.0 / sweep_factor, TRUTH.rate_hz, seed=1)
    return run, component


@pytest.fixture(scope="session")
def truth():
    return TRUTH


@pytest.fixture(scope="session")
def make_run():
    return resonant_run


@pytest.fixture(scope="session")
def slow_run():
    return resonant_run(1.0)


@pytest.fixture(scope="session")
def fast_run():
    return resonant_run(3.0)
