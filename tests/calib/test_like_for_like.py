"""Issue 11 pt 1: a like-for-like prediction at the true parameters reproduces the measurement.

Truth: a campaign simulated by the sample-data generator with known parameters (a truck whose
damper is 6 % softer and its viscous damping 20 % higher than the preset), turned into pickup
edge times with tooth-pitch errors and jitter plus the J1939 bus, ingested with the manifest and
tracked — "measured". The nonlinear prediction of the same cases *at those true parameters* is a
second path to the same numbers (the model, the measured run's pedal history, the pickups'
tooth averaging, anti-alias decimation, the same tracking settings and resonance estimator).
If the chain is like for like, the two agree within the measurement's own noise; a bias here is
a bias of every calibration (before the pedal history was repeated, the clutch frequency came
out 1.2 % low at full load and 1.4 % low empty: a 3 % error on the damper stiffness).
Limits: 0.3 % on the clutch frequency and critical speed (the calibration's 1 % on the stiffness
is 0.5 % on the frequency), 3 % on the 3rd-order peaks at the crankshaft-speed places.
"""

from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture(scope="module")
def campaign(tmp_path_factory):
    from torsion.ingest.manifest import load_manifest
    from torsion.ingest.pipeline import ingest_batch
    from torsion.model.params import load_parameters
    from torsion.sample_data.generate import HiddenTruck, generate

    root = tmp_path_factory.mktemp("like_for_like")
    preset = load_parameters()
    factors = {"damper.main_stiffness": 0.94, "damper.viscous_damping": 1.2}
    truth = {
        k: f"{f * float(preset.value(k))!r} {preset.parameter(k).si_unit}"
        for k, f in factors.items()
    }
    cases = [
        {"gear": 10, "load": load, "throttle": "wot", "name": f"g10_{load}_wot"}
        for load in ("full", "empty")
    ]
    generate(
        root / "truck",
        seed=7,
        quiet=True,
        truck=HiddenTruck(truth=truth, halfshaft_factor=1.0, cases=cases),
    )
    ingest_batch(load_manifest(root / "truck" / "manifest.toml"), root / "ingest", progress=False)
    return root / "ingest", preset.with_values(truth, "truth")


def test_runs_carry_the_pedal_history(campaign):
    import pandas as pd

    runs = pd.read_csv(campaign[0] / "runs.csv")
    # the generator: steady creep at 650 rpm, pedal ramp from t = 1.0 s over 1.5 s
    assert np.allclose(runs["onset_s"], 1.0, atol=0.02)
    assert np.allclose(runs["ramp_s"], 1.5, rtol=0.02)
    assert np.allclose(runs["onset_rpm"], 650.0, atol=3.0)


@pytest.mark.slow  # 10 s or more on 2 shared cores (issue 27's quick tier)
def test_prediction_at_the_truth_matches_the_measurement(campaign):
    from torsion.calib.predict import CaseModel, predict
    from torsion.calib.targets import targets_from_campaign

    folder, truth = campaign
    targets = targets_from_campaign(folder, truth)
    checked = 0
    for case in targets.cases:
        # without the RMS over the run: the prediction then runs only as far as its peaks
        # need (Case.fit_end_rpm), as in the default calibration
        obs = [
            o for o in targets.observations if o.case == case.name and o.quantity != "clutch_rms"
        ]
        model = CaseModel(case, obs, "nonlinear")
        model.prepare(truth)
        predicted = predict(truth, model)
        for o, value in zip(obs, predicted, strict=True):
            if o.quantity in ("frequency", "critical_speed"):
                assert value == pytest.approx(o.value, rel=0.003), (case.name, o.label())
                checked += 1
            elif o.quantity == "amplitude" and o.location in ("flywheel", "gearbox_input"):
                assert value == pytest.approx(o.value, rel=0.03), (case.name, o.label())
                checked += 1
    assert checked >= 5  # both cases gave clutch-mode targets and gearbox-input peaks


def test_saved_tracking_results_are_reused_only_for_the_same_settings(
    campaign, tmp_path, monkeypatch
):
    """Issue 13 pt 3, track once: targets from saved results equal those tracked afresh, and
    a result saved with other settings is tracked again (truth: the fresh tracking)."""
    import torsion.ingest.tracking as tracking
    from torsion.calib.targets import campaign_tracking, targets_from_campaign
    from torsion.ingest.tracking.batch import track_one

    folder, truth = campaign
    fresh = targets_from_campaign(folder, truth)
    for csv in sorted((folder / "runs").glob("*.csv")):
        track_one(csv, tmp_path / "same" / f"{csv.stem}.json", campaign_tracking())
        other = campaign_tracking().with_(rpm_step=10.0)
        track_one(csv, tmp_path / "other" / f"{csv.stem}.json", other)
    calls = []
    real = tracking.track_run
    monkeypatch.setattr(tracking, "track_run", lambda *a, **k: calls.append(1) or real(*a, **k))
    reused = targets_from_campaign(folder, truth, tracked=tmp_path / "same")
    assert calls == []  # nothing tracked again
    assert reused.observations == fresh.observations and reused.cases == fresh.cases
    again = targets_from_campaign(folder, truth, tracked=tmp_path / "other")
    assert len(calls) == len(fresh.cases)  # other settings: every run tracked again
    assert again.observations == fresh.observations


def test_a_heavily_damped_clutch_mode_near_the_runs_start_is_a_target(tmp_path):
    """The clutch mode of a softer, more damped damper sits close to the run's start: its cut
    rises less than 3 dB from the start (1.28x here) though the resonance is plain. Truth: an
    analytic 3rd order at the gearbox input with a resonance-curve envelope, centre 820 rpm,
    -3 dB width 300 rpm, on a run from 700 to 1400 rpm; the target is its centre (the tracking's
    smear and the fit allow 1 %), which the 3 dB rule alone would have refused."""
    from torsion.calib.run_targets import track_csv_targets
    from torsion.calib.targets import campaign_tracking
    from torsion.ingest.sampled import write_sampled_csv

    rate, duration = 2048.0, 6.0
    t = np.arange(0.0, duration, 1.0 / rate)
    rpm = 700.0 + 700.0 * t / duration
    angle = 2 * np.pi * np.cumsum(rpm / 60.0) / rate
    envelope = 40.0 / np.sqrt(1.0 + (2.0 * (rpm - 820.0) / 300.0) ** 2)
    path = tmp_path / "run.csv"
    write_sampled_csv(
        path,
        t,
        {"flywheel [rpm]": rpm, "gearbox_input [rpm]": rpm + envelope * np.sin(3.0 * angle)},
    )
    found = track_csv_targets(path, campaign_tracking(3.0, "map"))
    critical = found.order_peaks(3.0)["gearbox_input"].critical_rpm
    assert critical == pytest.approx(820.0, rel=0.01)
