"""The sample campaign's default calibration tells the truth about its hidden truck.

``torsion calibrate`` of the sample campaign's ingest folder with its default free set (the
damper's stiffness and viscous damping, the half-shafts, the tyre relaxation length: four
parameters, 14 cases, part- and full-throttle run-ups and tip-ins). Truth: ``sample_data/
truth.toml``, the values the campaign was simulated with. Every truth must lie inside its
reported 95 % interval. Before the outer loop's corrections were plain (a Broyden slope was
added until 2026-12-24) the half-shafts came back at 0.790 ± 0.006 against 0.90: 17 sigma.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

SAMPLE = Path(__file__).resolve().parents[2] / "sample_data"


@pytest.mark.slow
def test_every_truth_inside_its_interval(tmp_path):
    from torsion.model.params import load_parameters

    from torsion.cli.main import main

    assert main(["ingest", str(SAMPLE / "manifest.toml"), "--out", str(tmp_path / "ing"),
                 "--quiet"]) == 0  # fmt: skip
    assert main(["calibrate", str(tmp_path / "ing"), "--out", str(tmp_path / "cal"),
                 "--quiet"]) == 0  # fmt: skip
    result = json.loads((tmp_path / "cal" / "calibration.json").read_text())
    preset = load_parameters()
    truth = load_parameters(params_file=SAMPLE / "truth.toml")
    key = "rear_axle.left_halfshaft_stiffness"
    expected = {
        "damper.main_stiffness": float(truth.value("damper.main_stiffness")),
        "damper.viscous_damping": float(truth.value("damper.viscous_damping")),
        "tyre.relaxation_length": float(truth.value("tyre.relaxation_length")),
        "halfshafts": float(truth.value(key)) / float(preset.value(key)),  # 0.9
    }
    fitted = result["parameters"]
    assert set(expected) <= set(fitted)
    for name, true in expected.items():
        p = fitted[name]
        error = (p["value"] - true) / p["stderr"]
        assert abs(error) < 1.96, (name, p["value"], p["stderr"], true, error)
