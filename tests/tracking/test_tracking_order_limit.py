"""Pulse sensors resolve orders up to teeth/2 of their own shaft: tracking refuses above it."""

from __future__ import annotations

import json

import numpy as np
import pytest
from torsion.ingest.tracking import track_run
from torsion.ingest.tracking.errors import TrackingError
from torsion.ingest.tracking.io import read_speed_csv


def _run_csv(folder, teeth):
    t = np.arange(0, 4.0, 1 / 2048)
    engine = 700 + 150 * t
    rows = np.column_stack([t, engine, engine / 3.0])
    path = folder / "r01.csv"
    np.savetxt(
        path,
        rows,
        delimiter=",",
        header="time [s],flywheel [rpm],gearbox_output [rpm]",
        comments="",
    )
    (folder / "r01.sensors.json").write_text(json.dumps({"teeth": teeth}))
    return path


def test_orders_above_half_the_teeth_of_the_shaft_are_refused(tmp_path):
    # gearbox output turns 3x slower: engine order 12 is its order 36, above 60/2
    run = read_speed_csv(_run_csv(tmp_path, {"flywheel": 132, "gearbox_output": 60}))
    assert run.metadata["teeth"]["gearbox_output"] == 60
    track_run(run, orders=(3.0, 9.0), method="map")  # orders 27 of the output: resolved
    with pytest.raises(TrackingError, match=r"gearbox_output.*order 36.*teeth/2 = 30"):
        track_run(run, orders=(12.0,), method="map")
    with pytest.raises(TrackingError, match=r"flywheel.*teeth/2 = 66"):
        track_run(run, orders=(70.0,), channels=["flywheel"], method="map")
