"""The virtual test chain from the command line, as a user builds it: ``torsion simulate
--pulses`` writes a truck whose damper differs from the preset as pickup pulse trains in an MCAP
test log; ``torsion ingest`` with a manifest that gives only the teeth; the default
``torsion calibrate DIR --free damper.main_stiffness``. Truth: the stiffness the log was
simulated with (400 Nm/deg against the preset's 379); limit: issue 11's 1 %, and the reported
standard error covers the error (3 sigma)."""

from __future__ import annotations

import json

import pytest

from torsion.cli.main import main

SENSORS = "".join(
    f'[[sensors]]\nchannel = "{place}"\nteeth = {teeth}\n\n'
    for place, teeth in (
        ("flywheel", 132),
        ("gearbox_input", 60),
        ("gearbox_output", 128),
        ("middle_axle", 128),
        ("rear_axle", 128),
    )
)


@pytest.mark.slow
def test_simulate_ingest_calibrate_recovers_the_damper(tmp_path):
    log = tmp_path / "g10_full_wot.mcap"
    args = ["simulate", "--gear", "10", "--load", "full", "--throttle", "wot", "--pulses"]
    args += ["--set", "damper.main_stiffness=400 Nm/deg", "--out", str(log)]
    assert main(args) == 0
    manifest = tmp_path / "campaign.toml"
    manifest.write_text(
        f'[campaign]\nname = "virtual truck"\n\n{SENSORS}[[files]]\npath = "{log.name}"\n'
        'gear = 10\nload = "full"\nthrottle = "wot"\n',
        encoding="utf-8",
    )
    assert main(["ingest", str(manifest), "--out", str(tmp_path / "ingest")]) == 0
    out = tmp_path / "calibration"
    args = ["calibrate", str(tmp_path / "ingest"), "--free", "damper.main_stiffness"]
    assert main([*args, "--out", str(out), "--quiet"]) == 0
    result = json.loads((out / "calibration.json").read_text())
    p = result["parameters"]["damper.main_stiffness"]
    value, stderr = p["display"]["value"], p["display"]["stderr"]
    assert value == pytest.approx(400.0, rel=0.01)
    assert abs(value - 400.0) < 3 * stderr
    assert result["quality"]["chi2_per_dof"] <= 3.0


@pytest.mark.slow
def test_noisy_slow_shafts_lose_signal_and_the_campaign_still_calibrates(tmp_path):
    """Issue 24: the three 128-tooth shafts behind the gearbox with 0.15 V of noise (their
    pickups give 0.2-0.7 V at those speeds) lose their pulses for spans: ingest writes NaN
    there, documented; calibrate uses what is valid (the fit needs the flywheel and the gearbox
    input only) and finds the damper within 3 % of the truth it was simulated with."""
    import pandas as pd

    from tests.workflow.noisy_shafts import noisy_slow_shaft_campaign

    manifest = noisy_slow_shaft_campaign(tmp_path, stiffness_nm_deg=400.0)
    assert main(["ingest", str(manifest), "--out", str(tmp_path / "ingest"), "--quiet"]) == 0
    (run,) = (tmp_path / "ingest" / "runs").glob("*_r01.csv")
    lost = pd.read_csv(run, comment="#").isna().sum()
    for place in ("gearbox_output", "middle_axle", "rear_axle"):
        assert lost[f"{place} [rpm]"] > 100, place  # the dead end of the issue: NaN rows
    assert lost["flywheel [rpm]"] == lost["gearbox_input [rpm]"] == 0
    out = tmp_path / "calibration"
    args = ["calibrate", str(tmp_path / "ingest"), "--free", "damper.main_stiffness"]
    assert main([*args, "--out", str(out), "--quiet"]) == 0
    p = json.loads((out / "calibration.json").read_text())["parameters"]["damper.main_stiffness"]
    value, stderr = p["display"]["value"], p["display"]["stderr"]
    assert value == pytest.approx(400.0, rel=0.03)
    assert abs(value - 400.0) < 3 * stderr


def test_simulated_tip_in_rings_at_the_shuffle_frequency(tmp_path):
    # `torsion simulate --scenario tip_in_out` with its default ramp is a tip-in test: the
    # pedal stab rings the shuffle, whose frequency the linear model gives (second method)
    import numpy as np
    from torsion.calib.predict import modal_frequencies
    from torsion.calib.targets import Case
    from torsion.ingest.shuffle import shuffle_estimate
    from torsion.ingest.tracking import read_speed_csv
    from torsion.model.nonlinear import Scenario
    from torsion.model.params import load_mass_kg, load_parameters

    out = tmp_path / "tip.csv"
    args = ["simulate", "--gear", "12", "--load", "full", "--scenario", "tip_in_out"]
    assert main([*args, "--rate", "512", "--end-time", "4", "--out", str(out), "--quiet"]) == 0
    run = read_speed_csv(out)
    defaults = Scenario(kind="tip_in_out")
    ramp_end = defaults.tip_in_s + 0.1
    stop = min(float(run.time_s[-1]), defaults.tip_out_s)
    found = shuffle_estimate(run.time_s, run.speeds_rpm, ramp_end, stop)
    assert found is not None
    base = load_parameters()
    case = Case("tip", 12, "full", load_mass_kg(base, "full"), 1.0, rpm=900.0, kind="tip_in")
    shuffle_hz = modal_frequencies(base.with_load("full"), case)[1]
    assert np.isfinite(shuffle_hz)
    assert found.frequency_hz == pytest.approx(shuffle_hz, rel=0.1)
