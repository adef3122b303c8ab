"""One resonance rule for ``torsion track``, the report and calibration (issue 12, point 2).

Truth by construction (synthetic.py): the gearbox input's 3rd order is a resonance (71.9 rpm
peak at 850 rpm, -3 dB width 120 rpm, inside the 650-2000 rpm sweep); the gearbox output's
3rd order has a constant 20 rpm amplitude, a maximum but no resonance. Tracking says so; the
report marks a resonance only where tracking found one (it reads the 3 dB width, which a
non-resonance does not have); calibration takes a target from the resonance and refuses the
plateau. None of the three may disagree, with either method.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from torsion.calib.run_targets import track_csv_targets
from torsion.calib.targets import campaign_tracking
from torsion.ingest.tracking import synthetic as sy
from torsion.ingest.tracking import track_run


def _write(run, path):
    names = list(run.speeds_rpm)
    data = np.column_stack([run.time_s, *[run.speeds_rpm[n] for n in names]])
    header = ",".join(["time [s]", *[f"{n} [rpm]" for n in names]])
    np.savetxt(path, data, delimiter=",", header=header, comments="", fmt="%.9g")


@pytest.mark.parametrize("method", ["vkf", "map"])
def test_track_report_and_calibration_agree_on_what_is_a_resonance(tmp_path, method):
    channels = {
        "gearbox_input": sy.SyntheticChannel([sy.OrderComponent(3.0, 71.9, 850.0, 120.0, 30.0)]),
        "gearbox_output": sy.SyntheticChannel([sy.OrderComponent(3.0, 20.0)], ratio=1 / 3),
    }
    run = sy.swept_run(channels, 650.0, 2000.0, 10.0, 2048.0, seed=2)
    path = tmp_path / "run.csv"
    _write(run, path)
    settings = campaign_tracking(3.0, method)
    result = track_run(run, **settings.kwargs())
    resonant = result.order("gearbox_input", 3).resonance
    plateau = result.order("gearbox_output", 3).resonance
    # tracking: the resonance where it was built, the plateau a maximum only
    assert resonant.is_resonance and resonant.critical_rpm == pytest.approx(850.0, abs=15.0)
    assert not plateau.is_resonance
    assert math.isnan(plateau.critical_rpm) and math.isnan(plateau.frequency_hz)
    # the report's marker and label need the 3 dB width (reports.tracking_plots.order_cut_plot)
    assert math.isfinite(resonant.width_3db_rpm) and math.isnan(plateau.width_3db_rpm)
    # calibration: a target from the resonance, at tracking's critical speed; none from the rest
    targets = track_csv_targets(path, settings)
    # (the bare reference, flywheel, carries no 3rd order: not asserted here)
    peaks = targets.order_peaks(3.0)
    assert set(peaks) & {"gearbox_input", "gearbox_output"} == {"gearbox_input"}
    assert peaks["gearbox_input"].critical_rpm == pytest.approx(resonant.critical_rpm)
    assert "gearbox_output" in targets.not_resonant[3.0]
