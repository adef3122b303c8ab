"""A CAN-only run carries its engine speed's own message rate (issue: 50 Hz EEC1 put on the
100 Hz run grid): tracking refuses orders above 45 % of that rate, naming channel and rate.

Truth: the generated log sends EEC1 every 20 ms (50 Hz), so orders above 0.45 x 50 = 22.5 Hz are
aliases; an order inside the limit tracks exactly as it did before the rate travelled with the
run (the same run without its sidecar entry is the second method).
"""

from __future__ import annotations

import json

import numpy as np
import pytest
from torsion.ingest.tracking import track_run
from torsion.ingest.tracking.errors import TrackingError
from torsion.ingest.tracking.io import load_run

from tests.ingest.test_run_rows import write_drive_log
from torsion.cli.main import main


@pytest.fixture(scope="module")
def can_run(tmp_path_factory):
    """The first run-up (700 -> 1900 rpm in 6th) of a CAN-only drive with EEC1 at 50 Hz."""
    folder = tmp_path_factory.mktemp("rates")
    log = write_drive_log(folder / "drive.log", seconds=21.0, engine_period_ms=20)
    assert main(["ingest", str(log), "--out", str(folder / "out"), "--quiet"]) == 0
    (csv,) = sorted((folder / "out" / "runs").glob("drive_r*.csv"))
    return csv


def test_the_run_carries_the_can_message_rate(can_run):
    sidecar = json.loads(can_run.with_name(f"{can_run.stem}.sensors.json").read_text())
    assert sidecar["source_rate_hz"]["engine_speed"] == pytest.approx(50.0, rel=1e-6)
    run = load_run(can_run)
    assert run.rate_hz == pytest.approx(100.0)  # the run's grid stays 100 Hz
    assert run.metadata["source_rate_hz"] == {"engine_speed": pytest.approx(50.0, rel=1e-6)}


def test_an_order_above_the_source_rate_is_refused_naming_it(can_run):
    run = load_run(can_run)
    top = float(np.max(run.speeds_rpm["engine_speed"]))
    assert 1.2 * top / 60.0 > 0.45 * 50.0  # aliased in a 50 Hz signal, within the 100 Hz grid
    assert 1.2 * top / 60.0 < 0.45 * 100.0
    with pytest.raises(TrackingError, match=r"50 Hz source rate of channel 'engine_speed'"):
        track_run(run, orders=(1.2,), method="map")
    with pytest.raises(TrackingError, match=r"50 Hz source rate"):
        track_run(run, orders=(0.5, 1.2), method="vkf")


def test_an_order_within_the_limit_tracks_as_before(can_run):
    run = load_run(can_run)
    assert 0.5 * float(np.max(run.speeds_rpm["engine_speed"])) / 60.0 < 0.45 * 50.0
    got = track_run(run, orders=(0.5,), method="map")
    before = load_run(can_run)
    del before.metadata["source_rate_hz"]  # the run as tracked before the rate travelled
    expected = track_run(before, orders=(0.5,), method="map")
    a = got.channels["engine_speed"].orders
    b = expected.channels["engine_speed"].orders
    assert a.keys() == b.keys()
    for key in a:
        np.testing.assert_array_equal(a[key].amplitude_rpm, b[key].amplitude_rpm)


def test_the_command_line_refuses_and_names_the_rate(can_run, capsys):
    args = ["track", str(can_run), "--orders", "1.2", "--reference", "engine_speed"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert "50 Hz source rate of channel 'engine_speed'" in err


def test_a_slow_reference_does_not_limit_a_fast_channel(can_run):
    """The reference gives the speed axis only (its trend below 2 Hz): a channel sampled at the
    grid's rate tracked against a 50 Hz CAN engine speed keeps the grid's limit."""
    run = load_run(can_run)
    run.speeds_rpm["pickup"] = run.speeds_rpm["engine_speed"].copy()  # no source rate: the grid's
    got = track_run(
        run, orders=(1.2,), method="map", reference="engine_speed", channels=("pickup",)
    )
    assert "pickup" in got.channels
    with pytest.raises(TrackingError, match=r"50 Hz source rate"):
        track_run(run, orders=(1.2,), method="map", reference="engine_speed")
