"""`torsion optimize clutch` and the command-line errors of `torsion calibrate`."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from torsion.calib.design import DesignSettings, optimize_clutch
from torsion.calib.executor import SerialExecutor
from torsion.model.params import load_parameters
from torsion.model.powertrain import Powertrain
from torsion.model.response import order_response

import torsion.cli.main


@pytest.fixture(scope="module")
def preset():
    return load_parameters()


def gbi_peak(params) -> float:
    """Gearbox-input 3rd-order peak of the order response on a fine grid (the model's own)."""
    train = Powertrain(params.with_load("full"))
    result = order_response(train, 10, (3.0,), np.arange(600.0, 1300.0, 2.0))
    return next(p for p in result.peaks if p["place"] == "gearbox_input")["peak_amplitude_rpm"]


@pytest.mark.slow  # 10 s or more on 2 shared cores (issue 27's quick tier)
def test_optimisation_lowers_the_peak_within_bounds(preset):
    settings = DesignSettings(methods=("sa", "ga", "pso"), population=6, iterations=3, check=False)
    result = optimize_clutch(preset, settings, executor=SerialExecutor())
    best = result["best_method"]
    peaks = {m: r["peak_rpm"] for m, r in result["methods"].items()}
    assert peaks[best] == min(peaks.values())
    before = result["before"]["response"]["gearbox_input"]["peak_amplitude_rpm"]
    after = result["after"]["response"]["gearbox_input"]["peak_amplitude_rpm"]
    assert after == pytest.approx(peaks[best], rel=1e-9)
    assert after < 0.95 * before
    # an independent look with the model on a finer grid agrees with the reported peaks
    assert gbi_peak(preset) == pytest.approx(before, rel=0.01)
    assert gbi_peak(result["calibrated"]) == pytest.approx(after, rel=0.01)
    for p in result["parameters"].values():
        assert p["bounds"][0] <= p["value"] <= p["bounds"][1]
    # softer, more damped: the clutch mode moves down (study: 42.1 -> 38.13 Hz)
    assert result["after"]["modal_clutch_hz"] < result["before"]["modal_clutch_hz"]
    for run in result["methods"].values():
        history = [h["peak_rpm"] for h in run["history"]]
        assert history == sorted(history, reverse=True)


def test_optimize_clutch_command(tmp_path, capsys):
    out = tmp_path / "opt"
    args = ["optimize", "clutch", "--method", "pso", "--population", "4", "--iterations", "2"]
    args += ["--bounds", "damper.main_stiffness=300:400 Nm/deg", "--executor", "serial"]
    assert torsion.cli.main.main([*args, "--quiet", "--out", str(out)]) == 0
    result = json.loads((out / "optimization.json").read_text())
    stiffness = result["parameters"]["damper.main_stiffness"]["display"]
    assert stiffness["bounds"] == pytest.approx([300.0, 400.0])
    assert 300.0 <= stiffness["value"] <= 400.0
    convergence = pd.read_csv(out / "convergence.csv")
    assert list(convergence["method"].unique()) == ["pso"]
    assert convergence["main_stiffness [Nm/deg]"].between(300.0, 400.0).all()
    assert load_parameters(params_file=out / "parameters.toml").value(
        "damper.main_stiffness"
    ) == pytest.approx(result["parameters"]["damper.main_stiffness"]["value"])
    text = capsys.readouterr().out
    assert "peak amplitude" in text and "best pso" in text
    assert "clutch relative speed RMS (run-up)" in text  # the nonlinear check before/after
    rms = [result[k]["nonlinear"]["clutch_relative_rms_rpm"] for k in ("before", "after")]
    assert all(r > 0 for r in rms)


@pytest.mark.parametrize(
    "args, words",
    [
        (["calibrate", "--out", "X"], ["CAMPAIGN_DIR or --targets"]),
        (["calibrate", "--targets", "missing.toml", "--out", "X"], ["missing.toml"]),
        (["calibrate", "--targets", "T", "--free", "damper.stiff", "--out", "X"], ["damper.stiff"]),
        (["calibrate", "--targets", "T", "--bounds", "damper.main_stiffness=1", "--out", "X"], []),
        (["calibrate", "--targets", "T", "--executor", "ray://h", "--out", "X"], ["--executor"]),
        (["calibrate", "--targets", "T", "--population", "0", "--out", "X"], ["--population"]),
    ],
)
def test_calibrate_command_errors(tmp_path, capsys, args, words):
    targets = tmp_path / "t.toml"
    targets.write_text(
        '[[target]]\ngear = 10\nload = "full"\nmode = "clutch"\nfrequency_hz = 40.0\n',
        encoding="utf-8",
    )
    args = [str(targets) if a == "T" else str(tmp_path / a) if a == "X" else a for a in args]
    assert torsion.cli.main.main(args) == 2
    err = capsys.readouterr().err
    assert "torsion calibrate: error:" in err
    for word in words:
        assert word in err
    if "--bounds" in args:
        assert "--bounds" in err and "LO:HI" in err
