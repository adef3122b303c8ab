"""The model beside the measurement: the like-for-like prediction of the detected gear and
load, simulated in a worker process during a replay, drawn into the recording, and the band
warning. Two simulations of a 10th-gear run-up: marked slow."""

from __future__ import annotations

import pytest

from .conftest import SAMPLE, WOT, sample_sensors


def _replay(tmp_path, params):
    from torsion.workflow.live import LiveSession, LiveSettings, ManualClock
    from torsion.workflow.live.sources import ReplaySource
    from torsion.workflow.live.viewer import LiveViewer, recording_rows

    rrd = tmp_path / "live.rrd"
    settings = LiveSettings(sensors=sample_sensors(), update_s=0.5, params=str(params))
    session = LiveSession(
        [ReplaySource(WOT, rate=None)], settings, clock=ManualClock(), viewer=LiveViewer(str(rrd))
    )
    return session.run(), recording_rows(rrd)


@pytest.mark.slow
def test_prediction_of_the_true_truck_holds_the_measurement(tmp_path):
    """The sample campaign was simulated with truth.toml: its prediction's band holds the
    measured cut (no warning), and the recording holds the overlay."""
    summary, rows = _replay(tmp_path, SAMPLE / "truth.toml")
    assert not [w for w in summary["warnings"] if "band" in w]
    # the summary says that the prediction ran, and what it found
    conditions = "gear 10, load 48400 kg, throttle wot"  # the log's load_kg
    assert summary["prediction"]["ran"] == [conditions]
    assert summary["prediction"]["failed"] == summary["prediction"]["not_finished"] == []
    assert summary["runs"][0]["prediction"] == f"ran for {conditions}: 5 cuts within its ±25% band"
    assert rows["/order_cut/prediction"] > 200  # 5 rpm steps from about 690 to 1985 rpm
    assert rows["/order_cut/band_high"] == rows["/order_cut/prediction"]


@pytest.mark.slow
def test_a_stiffer_damper_leaves_the_band_with_a_warning(tmp_path):
    """With the damper's main stiffness doubled the clutch-mode resonance moves up by about
    √2 in speed: the measured cut leaves the prediction's band, and a warning says so."""
    stiff = tmp_path / "stiff.toml"
    stiff.write_text((SAMPLE / "truth.toml").read_text().replace('"410 Nm/deg"', '"820 Nm/deg"'))
    summary, _ = _replay(tmp_path, stiff)
    warnings = [w for w in summary["warnings"] if "prediction's ±25% band" in w]
    assert warnings and "flywheel order 3" in " ".join(warnings)
    assert summary["runs"][0]["warnings"]
    said = f"{len(warnings)} of 5 cuts leave its ±25% band"
    assert summary["runs"][0]["prediction"].endswith(said)
