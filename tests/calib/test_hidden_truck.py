"""Issue 11 acceptance, one hidden truck end to end through the virtual test chain.

The truck (damper main stiffness −8 %, viscous damping +25 %, half-shafts × 1.15 against the
preset) is simulated by the sample-data generator — nonlinear model, encoder edges of the pickup
wheels with pitch errors and jitter, the J1939 CAN bus, MCAP test logs and a manifest — ingested,
and calibrated with the default ``torsion calibrate DIR --free …``. Truth: the values the campaign
was simulated with. Limits: issue 11's — 1 % on the damper stiffness, 5 % on its viscous
damping and the half-shaft factor, |error| < 3 σ and χ²/dof ≤ 3. The three-truck run is
benchmarks/calibrate_hidden_trucks.py.
"""

from __future__ import annotations

import json

import pytest

import torsion.cli.main

FACTORS = {"damper.main_stiffness": 0.92, "damper.viscous_damping": 1.25, "halfshafts": 1.15}
# Issue 11's limits. Before the run-ups repeated the measured pedal history (ingest's onset, ramp
# and speed before the rise), this truck came back +3.4 % / +4.5 % / +0.8 %.
LIMITS = {"damper.main_stiffness": 0.01, "damper.viscous_damping": 0.05, "halfshafts": 0.05}


@pytest.mark.slow
def test_default_calibration_recovers_a_hidden_truck(tmp_path):
    from torsion.ingest.manifest import load_manifest
    from torsion.ingest.pipeline import ingest_batch
    from torsion.model.params import load_parameters
    from torsion.sample_data.generate import HiddenTruck, generate, tip_in_cases

    preset = load_parameters()
    truth = {
        key: f"{FACTORS[key] * float(preset.value(key))!r} {preset.parameter(key).si_unit}"
        for key in ("damper.main_stiffness", "damper.viscous_damping")
    }
    runs = [
        {"gear": g, "load": load, "throttle": "wot", "name": f"g{g:02d}_{load}_wot"}
        for g, load in ((10, "full"), (12, "full"), (10, "empty"))
    ]
    cases = runs + tip_in_cases(((10, "full"), (12, "full"), (12, "empty")))
    generate(
        tmp_path / "truck",
        seed=31,
        quiet=True,
        truck=HiddenTruck(truth=truth, halfshaft_factor=FACTORS["halfshafts"], cases=cases),
    )
    ingest_batch(load_manifest(tmp_path / "truck" / "manifest.toml"), tmp_path / "ingest")
    out = tmp_path / "cal"
    free = ",".join(FACTORS)
    args = ["calibrate", str(tmp_path / "ingest"), "--free", free, "--out", str(out), "--quiet"]
    assert torsion.cli.main.main(args) == 0
    result = json.loads((out / "calibration.json").read_text())
    assert result["fidelity"] == "corrected"  # the default for a campaign folder
    assert result["quality"]["chi2_per_dof"] <= 3.0
    for key, factor in FACTORS.items():
        p = result["parameters"][key]
        true = factor if key == "halfshafts" else factor * float(preset.value(key))
        assert abs(p["value"] / true - 1) <= LIMITS[key], (key, p["value"], true)
        assert abs(p["value"] - true) < 3 * p["stderr"], (key, p["value"], true, p["stderr"])
        assert not p["at_bound"]
