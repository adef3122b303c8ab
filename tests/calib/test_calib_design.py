"""`torsion optimize clutch`: the objective against an independent nonlinear simulation, the
constraint handling where the unconstrained optimum sits on the damper stop, the command, its
help, and the command-line errors of `torsion calibrate`."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest
from torsion.calib import design_defaults
from torsion.calib.design import (
    DesignProblem,
    DesignSettings,
    design_cases,
    design_free,
    optimize_clutch,
)
from torsion.calib.executor import SerialExecutor
from torsion.model.params import load_parameters

import torsion.cli.main

END_RPM = 1300.0  # short run-ups: the 10th-gear resonance is at about 875 rpm


@pytest.fixture(scope="module")
def preset():
    return load_parameters()


def independent_run(params, end_rpm: float) -> dict:
    """The model's own nonlinear run-up (650 rpm on, 1.5 s pedal ramp after 0.2 s, as a typed
    target's), tracked directly from the simulator's speeds at 1024 Hz: peak, RMS, twist."""
    from torsion.ingest.tracking import track_speeds
    from torsion.model.nonlinear import Scenario, Simulator

    sim = Simulator(params.with_load("full"), 10)
    scenario = Scenario(
        kind="run_up", start_rpm=610.0, end_rpm=end_rpm, end_time_s=30.0, ramp_s=1.5, delay_s=0.2
    )
    run = sim.run(scenario, rate_hz=1024.0)
    speeds = run.place_speeds()
    start = int(np.flatnonzero(speeds["flywheel"] >= 650.0)[0])
    tracked = track_speeds(
        run.time_s[start:], {k: v[start:] for k, v in speeds.items()}, orders=(3.0,)
    )
    r = tracked.order("gearbox_input", 3.0).resonance
    return {
        "peak": r.peak_amplitude_rpm,
        "rms": tracked.clutch_relative_rms_rpm,
        "twist": float(np.max(run.damper_twist_deg)),
    }


def problem_for(params, settings):
    free = design_free(params, settings.vary, settings.bounds)
    return DesignProblem(
        params, free, design_cases(params, settings), [{}], settings, SerialExecutor()
    )


def test_objective_is_the_nonlinear_run_up_of_the_same_design(preset):
    settings = DesignSettings(end_rpm=END_RPM)
    problem = problem_for(preset, settings)
    values = [330.0 * 180.0 / math.pi, 150.0]  # 330 Nm/deg (SI: N m/rad), 150 N m
    fig = problem.figures([values])[0]
    design = preset.with_values(
        {"damper.main_stiffness": "330 N*m/deg", "damper.main_hysteresis": "150 N*m"}, "test"
    )
    truth = independent_run(design, END_RPM)
    assert fig["peak"] == pytest.approx(truth["peak"], rel=0.03)
    assert fig["rms"] == pytest.approx(truth["rms"], rel=0.05)
    assert fig["twist"] == pytest.approx(truth["twist"], rel=0.01)
    stop_deg = math.degrees(float(preset.value("damper.drive_stop_angle")))
    assert fig["stop"] == pytest.approx(truth["twist"] / stop_deg - 1.0, abs=0.01)
    # capacity in closed form: engine 2100 N m against 6.4 Nm/deg x 3.5 deg + 330 x 7.8 deg
    stop_torque = 6.4 * 3.5 + 330.0 * (11.3 - 3.5)
    assert fig["capacity"] == pytest.approx(
        max(2100.0 / stop_torque - 1.0, stop_torque / 3200.0 - 1.0), rel=0.01
    )


@pytest.mark.slow
def test_constraint_keeps_the_optimum_off_the_stop(preset):
    """At 40 N m hysteresis the run-up peak falls with the stiffness all the way onto the stop
    (the issue's wide-bounds trap): the reported design must be the softest one off it."""
    base = preset.with_values({"damper.main_hysteresis": "40 N*m"}, "test")
    settings = DesignSettings(
        vary=("damper.main_stiffness=200:460 Nm/deg",),
        end_rpm=END_RPM,
        constraints=("stop",),
        population=12,
        iterations=10,
        rounds=6,
        pareto=0,
    )
    result = optimize_clutch(base, settings, SerialExecutor())
    k_best = result["parameters"]["damper.main_stiffness"]["display"]["value"]

    def run(k):
        return independent_run(
            base.with_values({"damper.main_stiffness": f"{k} N*m/deg"}, "test"), END_RPM
        )

    stop_deg = 11.3
    soft = run(200.0)
    assert soft["twist"] > stop_deg  # unconstrained, the best design is on the stop …
    best = run(k_best)
    assert best["twist"] <= stop_deg + 1e-3  # … the reported one is not
    assert soft["peak"] < best["peak"]
    # the stop boundary bracketed by bisection on independent runs: the optimum is within 4 %
    lo, hi = 200.0, 379.0
    for _ in range(5):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if run(mid)["twist"] > stop_deg else (lo, mid)
    assert lo <= k_best  # lo: on the stop (independent runs); k_best off it (above)
    assert k_best <= 1.04 * hi
    assert result["verification"]["nonlinear_peak_rpm"] == pytest.approx(best["peak"], rel=0.03)
    assert result["after"]["margins"]["stop"] <= 0


def test_optimize_clutch_command(tmp_path, capsys):
    out = tmp_path / "opt"
    args = ["optimize", "clutch", "--method", "pso", "--population", "6", "--iterations", "4"]
    args += ["--bounds", "damper.main_stiffness=300:400 Nm/deg", "--executor", "serial"]
    args += ["--rounds", "1", "--initial", "4", "--pareto", "1", "--end-rpm", str(END_RPM)]
    assert torsion.cli.main.main([*args, "--quiet", "--out", str(out)]) == 0
    result = json.loads((out / "optimization.json").read_text())
    stiffness = result["parameters"]["damper.main_stiffness"]["display"]
    assert stiffness["bounds"] == pytest.approx([300.0, 400.0])
    assert 300.0 <= stiffness["value"] <= 400.0
    designs = pd.read_csv(out / "designs.csv")
    assert designs["damper.main_stiffness [Nm/deg]"].between(300.0, 400.0).all()
    assert len(designs) == result["simulations"]  # every design simulated, one case, one truck
    # the reported best is the best feasible simulated design, its simulated value
    feasible = designs[designs["feasible"]]
    assert result["after"]["peak_rpm"] == pytest.approx(feasible["peak_rpm"].min())
    assert result["verification"]["nonlinear_peak_rpm"] == result["after"]["peak_rpm"]
    assert (out / "pareto.png").stat().st_size > 1000
    # the design's report: self-contained, the verified peak as the console gives it, no raw key
    from torsion.display import number

    html = (out / "report.html").read_text(encoding="utf-8")
    assert "<script" not in html and "default-src 'none'" in html
    assert html.count("data:image/png;base64,") == 1
    assert f"<td>{number(result['after']['peak_rpm'])}</td>" in html
    assert "verified" in html and "peak_rpm" not in html and "clutch_relative" not in html
    assert load_parameters(params_file=out / "parameters.toml").value(
        "damper.main_stiffness"
    ) == pytest.approx(result["parameters"]["damper.main_stiffness"]["value"])
    text = capsys.readouterr().out
    assert "peak amplitude" in text and "verification:" in text
    assert "clutch relative speed RMS (run-up)" in text
    rms = [result[k]["clutch_relative_rms_rpm"] for k in ("before", "after")]
    assert all(r > 0 for r in rms)


def test_help_states_the_code_defaults(capsys):
    with pytest.raises(SystemExit):
        torsion.cli.main.main(["optimize", "clutch", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for key, (lo, hi) in design_defaults.DEFAULT_FACTORS.items():
        assert f"{key} {lo:g}-{hi:g} x" in text
    assert f"± {design_defaults.PLAUSIBLE_SD:g} prior sd" in text
    assert f"default {design_defaults.END_RPM:g} rpm" in text
    assert f"(default {design_defaults.TOLERANCE:g})" in text
    # and the code uses them: the default variables' bounds are those factors
    base = load_parameters()
    for f in design_free(base):
        lo, hi = design_defaults.DEFAULT_FACTORS[f.name]
        assert (f.lower, f.upper) == pytest.approx((lo * f.initial, hi * f.initial))


def test_unverified_result_is_marked(preset):
    """A tolerance no emulator meets: the result carries the unverified warning."""
    settings = DesignSettings(
        end_rpm=END_RPM,
        tolerance=1e-9,
        rounds=1,
        initial=3,
        population=6,
        iterations=3,
        pareto=0,
        methods=("pso",),
    )
    result = optimize_clutch(preset, settings, SerialExecutor())
    assert not result["verification"]["verified"]
    assert any(w.startswith("unverified") for w in result["warnings"])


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
