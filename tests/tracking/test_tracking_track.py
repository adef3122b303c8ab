"""track_run end to end: JSON layout, clutch relative RMS, arrays in, errors out."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from torsion.ingest.tracking import TrackingError, track_run, track_speeds
from torsion.ingest.tracking import synthetic as sy


def _two_channel_run():
    fly = sy.SyntheticChannel([sy.OrderComponent(3.0, 6.0)])
    gbi = sy.SyntheticChannel([sy.OrderComponent(3.0, 40.0, phase_deg=np.rad2deg(2.0))])
    return sy.swept_run({"flywheel": fly, "gearbox_input": gbi}, 800, 1400, 6.0, 2048.0)


def test_json_layout_of_the_issue():
    result = track_run(_two_channel_run(), orders=(3, 6), method="vkf")
    d = json.loads(json.dumps(result.to_json_dict(), allow_nan=False))
    assert d["reference"] == "flywheel"
    o3 = d["channels"]["gearbox_input"]["orders"]["3"]
    # A constant-amplitude order is no resonance (issue 12): no critical speed nor frequency,
    # only its maximum and where it is.
    assert o3["resonance"] is False
    assert o3["critical_rpm"] is None and o3["frequency_hz"] is None
    assert o3["max_amplitude_rpm"] == pytest.approx(40.0, rel=0.01)
    assert 800.0 <= o3["max_at_rpm"] <= 1400.0
    assert o3["amplitude"] == "peak" and o3["method"] == "vkf"
    assert len(o3["cut"]["rpm"]) == len(o3["cut"]["amplitude_rpm"]) > 50
    assert set(d["channels"]["gearbox_input"]["orders"]) == {"3", "6"}
    assert np.allclose(o3["cut"]["amplitude_rpm"][5:-5], 40.0, rtol=0.01)
    # Clutch relative speed: |6 − 40 e^{2j}| / sqrt 2 for two 3rd-order phasors.
    expected = abs(6.0 - 40.0 * np.exp(2.0j)) / math.sqrt(2)
    assert d["clutch_relative_rms_rpm"] == pytest.approx(expected, rel=0.01)


def test_track_speeds_takes_plain_arrays():
    run = _two_channel_run()
    result = track_speeds(run.time_s, run.speeds_rpm, reference="flywheel", orders=3)
    assert result.order("gearbox_input", 3).resonance.peak_amplitude_rpm == pytest.approx(
        40.0, rel=0.02
    )


def test_user_errors_name_the_channel_and_what_exists():
    run = _two_channel_run()
    with pytest.raises(TrackingError, match=r"rear_axle.*flywheel, gearbox_input"):
        track_run(run, channels=["rear_axle"])
    with pytest.raises(TrackingError, match="reference channel 'engine'"):
        track_run(run, reference="engine")
    with pytest.raises(TrackingError, match="order 200 reaches"):
        track_run(run, orders=(200,))
