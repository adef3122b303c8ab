"""The campaign runner: output files, resume, campaign folders, dask, the nonlinear path."""

from __future__ import annotations

import json
import math

import numpy as np
import pandas as pd
import pytest
from torsion.calib.campaign import Settings, calibrate
from torsion.calib.targets import Case, Observation, TargetSet, case_name
from torsion.ingest.tracking import track_speeds
from torsion.model.nonlinear import Scenario, simulate
from torsion.model.params import load_parameters
from torsion.model.powertrain import gear_sweep

import torsion.cli.main

from .conftest import write_campaign


@pytest.fixture(scope="module")
def preset():
    return load_parameters()


def modal_targets(tmp_path, preset, factor=0.9):
    truth = preset.with_values(
        {"damper.main_stiffness": f"{factor * preset.value('damper.main_stiffness')!r} N*m/rad"},
        "truth",
    )
    lines = []
    for row in gear_sweep(truth, ["full", "empty"], [6, 10]):
        lines += [
            "[[target]]",
            f"gear = {row['gear']}",
            f'load = "{row["load"]}"',
            'mode = "clutch"',
            f"frequency_hz = {row['clutch_hz']!r}",
            "",
        ]
    path = tmp_path / "targets.toml"
    path.write_text("\n".join(lines), encoding="utf-8")
    return path


def test_outputs_and_resume(tmp_path, preset, capsys):
    targets = modal_targets(tmp_path, preset)
    out = tmp_path / "cal"
    args = ["calibrate", "--targets", str(targets), "--out", str(out), "--method", "pso"]
    args += ["--population", "8", "--iterations", "6", "--free", "damper.main_stiffness"]
    args += ["--case-method", "lsq"]
    assert torsion.cli.main.main(args) == 0
    first = json.loads((out / "calibration.json").read_text())
    assert first["status"] == "done" and first["method"] == "pso"
    assert len(first["case_fits"]) == 4
    cases = pd.read_csv(out / "cases.csv")
    assert len(cases) == 4 and list(cases["quantity"]) == ["frequency"] * 4
    parquet = pd.read_parquet(out / "cases.parquet")
    np.testing.assert_allclose(parquet["after"], cases["after"], rtol=0, atol=0)
    # every case alone is one frequency and one parameter: its own (lsq) fit is exact
    assert np.all(np.abs(cases["residual_case_fit"]) < 1e-3)
    convergence = pd.read_csv(out / "convergence.csv")
    joint = convergence[convergence["fit"] == "joint"]
    assert list(joint["iteration"]) == list(range(7))
    assert np.all(np.diff(joint["cost"]) <= 0)
    assert set(convergence["fit"]) == {"joint"} | {c["case"] for c in first["cases"]}
    err = capsys.readouterr().err
    assert "[case 4/4" in err and "[joint] iteration 6/6" in err

    # a run killed after its cases: calibration.json and the joint result are gone
    (out / "calibration.json").unlink()
    (out / "state" / "joint.json").unlink()
    assert torsion.cli.main.main([*args, "--resume"]) == 0
    err = capsys.readouterr().err
    assert err.count("finished before; skipped (--resume)") == 4
    second = json.loads((out / "calibration.json").read_text())
    assert second["parameters"] == first["parameters"]
    assert second["cost"] == first["cost"]

    # other settings: the finished cases do not match, everything is fitted again
    assert torsion.cli.main.main([*args, "--resume", "--seed", "1"]) == 0
    assert "skipped" not in capsys.readouterr().err


def test_campaign_folder_end_to_end(tmp_path, preset):
    # 40 Hz clutch mode in 10th gear full load (800 rpm x 3 / 60), 47 Hz in 8th gear empty
    folder = write_campaign(
        tmp_path / "ingest", [("r1", 10, "full", 800.0), ("r2", 8, "empty", 940.0)]
    )
    out = tmp_path / "cal"
    args = ["calibrate", str(folder), "--out", str(out), "--free", "damper.main_stiffness"]
    args += ["--fidelity", "modal"]  # the folder plumbing; synthetic runs are no truck
    assert torsion.cli.main.main([*args, "--executor", "serial", "--quiet"]) == 0
    result = json.loads((out / "calibration.json").read_text())
    measured = {(c["case"], c["quantity"], c["mode"]): c for c in result["cases"]}
    clutch = measured[("g10_full_wot", "frequency", "clutch")]
    assert clutch["target_hz"] == pytest.approx(40.0, abs=0.1)
    # sigma from the measurement (quantisation 0.072 Hz, the fit's jackknife scatter) and the
    # 0.3 % model floor: sharper than one tracking increment (0.25 Hz), never below the floor
    parts = clutch["sigma_parts"]
    assert parts["model floor"] == pytest.approx(0.003 * clutch["target_hz"])
    assert parts["resolution"] == pytest.approx(3 * 5 / 12**0.5 / 60)
    assert clutch["sigma_hz"] == pytest.approx(sum(v * v for v in parts.values()) ** 0.5)
    assert clutch["sigma_hz"] < 0.25
    assert measured[("g08_empty_wot", "critical_speed", "clutch")]["target_rpm"] == pytest.approx(
        940.0, abs=5.0
    )
    # issue 11: a run-up's start is no shuffle target (the shuffle rings in tip-ins)
    assert ("g10_full_wot", "frequency", "shuffle") not in measured
    assert any("cannot be predicted at fidelity 'modal'" in w for w in result["warnings"])
    assert result["cost"] < result["cost_before"]


def response_targets(preset, factor):
    """Clutch-mode frequency and gearbox-input peak of the order response, 10th gear, both
    loads, of the preset with the damper main stiffness × ``factor``."""
    import numpy as np
    from torsion.model.powertrain import Powertrain
    from torsion.model.response import order_response

    truth = preset.with_values(
        {"damper.main_stiffness": f"{factor * preset.value('damper.main_stiffness')!r} N*m/rad"},
        "truth",
    )
    cases, obs = [], []
    for load in ("full", "empty"):
        p = truth.with_load(load)
        train = Powertrain(p)
        peaks = order_response(train, 10, (3.0,), np.arange(600.0, 1300.0, 5.0)).peaks
        gbi = next(x for x in peaks if x["place"] == "gearbox_input")
        name = case_name(10, load, p.value("vehicle.mass"), 1.0)
        cases.append(Case(name, 10, load, float(p.value("vehicle.mass")), 1.0))
        obs.append(Observation(name, "frequency", gbi["frequency_hz"], 0.25, "clutch"))
        obs.append(
            Observation(
                name, "amplitude", gbi["peak_amplitude_rpm"], 2.0, "clutch", "gearbox_input"
            )
        )
    return TargetSet(cases, obs, "response truth")


@pytest.mark.slow  # 10 s or more on 2 shared cores (issue 27's quick tier)
def test_dask_cluster_gives_the_serial_answer(tmp_path, preset, dask_address):
    targets = response_targets(preset, 0.9)
    common = dict(fidelity="response", fits="joint", quiet=True)
    serial = calibrate(
        preset,
        targets,
        tmp_path / "serial",
        ["damper.main_stiffness"],
        settings=Settings(executor="serial", **common),
    )
    on_dask = calibrate(
        preset,
        targets,
        tmp_path / "dask",
        ["damper.main_stiffness"],
        settings=Settings(executor=f"dask://{dask_address.removeprefix('tcp://')}", **common),
    )
    s_serial = serial["parameters"]["damper.main_stiffness"]["value"]
    s_dask = on_dask["parameters"]["damper.main_stiffness"]["value"]
    assert s_dask == pytest.approx(s_serial, rel=1e-12)
    assert s_serial == pytest.approx(0.9 * preset.value("damper.main_stiffness"), rel=2e-3)
    assert "dask cluster" in on_dask["options"]["executor"]


@pytest.mark.slow  # 10 s or more on 2 shared cores (issue 27's quick tier)
def test_nonlinear_amplitude_fit(tmp_path, preset):
    """One case, one parameter: the lumped damper damping from the gearbox-input peak of a
    simulated run-up of a truth with 60 N m s/rad (the preset has 40)."""
    truth = preset.with_values({"damper.viscous_damping": "60 N*m*s/rad"}, "truth")
    run = simulate(truth, 10, Scenario("run_up", 1.0, 700.0, 1100.0, 60.0), rate_hz=1024.0)
    tracked = track_speeds(run.time_s, run.place_speeds(), orders=(3.0,), method="map")
    peak = tracked.order("gearbox_input", 3.0).resonance.peak_amplitude_rpm
    case = Case("g10_full_wot", 10, "full", 48400.0, 1.0, start_rpm=700.0, end_rpm=1100.0)
    targets = TargetSet(
        [case], [Observation(case.name, "amplitude", peak, 0.5, "clutch", "gearbox_input")], "sim"
    )
    result = calibrate(
        preset,
        targets,
        tmp_path / "nl",
        ["damper.viscous_damping"],
        bounds=["damper.viscous_damping=20:120 N*m*s/rad"],
        settings=Settings(fidelity="nonlinear", executor="serial", quiet=True, iterations=6),
    )
    fitted = result["parameters"]["damper.viscous_damping"]
    assert fitted["value"] == pytest.approx(60.0, rel=0.05)
    assert result["cases"][0]["after_rpm"] == pytest.approx(peak, abs=0.5)
    assert math.isfinite(fitted["stderr"])
    assert result["evaluations"] <= 14


def test_a_tip_in_case_determines_the_half_shafts_not_the_damper():
    """Issue 11 pt 5: a per-case fit frees only what the case's targets determine.

    A 12th-gear tip-in's shuffle frequency and damping ratio (sigmas as the shuffle estimator
    gives them on pickup data: 0.022 Hz, 0.012) see the half-shafts strongly (the shuffle is
    the half-shafts' and tyres' mode, reconstruction 3.2) and the damper stiffness a little:
    beside the half-shafts the damper's linearised standard error is about twice its value,
    so it must be left out (before, both were freed and the damper went to its bound).
    """
    from torsion.calib.free import parse_free
    from torsion.calib.objective import Objective, identifiable
    from torsion.calib.predict import CaseModel, modal_result
    from torsion.calib.targets import Case, Observation
    from torsion.model.params import load_mass_kg, load_parameters

    base = load_parameters()
    case = Case(
        "g12_tipin",
        12,
        "full",
        load_mass_kg(base, "full"),
        1.0,
        rpm=900.0,
        start_rpm=900.0,
        kind="tip_in",
    )
    modes = modal_result(base.with_load("full"), case)
    i = modes.index_of("shuffle")
    obs = [
        Observation(case.name, "frequency", float(modes.frequencies_hz[i]), 0.022, "shuffle"),
        Observation(case.name, "damping", float(modes.damping_ratios[i]), 0.012, "shuffle"),
    ]
    free = parse_free(["damper.main_stiffness,halfshafts"], base)
    model = CaseModel(case, obs, "modal")
    model.prepare(base)
    keep = identifiable(Objective(base, free, [model]))
    assert [free[j].name for j in keep] == ["halfshafts"]


class _Linear:
    """An objective reduced to what :func:`identifiable` reads: a fixed σ-weighted Jacobian
    (per 100 % change of each parameter) at z = 1 with bounds 0..2."""

    def __init__(self, jac):
        self.jac = np.asarray(jac, dtype=float)
        self.n_data = self.jac.shape[0]
        self.z0 = np.ones(self.jac.shape[1])
        self.lower, self.upper = np.zeros(self.jac.shape[1]), 2.0 * np.ones(self.jac.shape[1])

    def jacobian(self, z):
        return self.jac


def test_identifiable_takes_the_best_determined_set_not_the_greedy_one():
    from torsion.calib.objective import identifiable

    # columns: damper stiffness, half-shafts, tyre relaxation length, viscous damping; rows:
    # clutch frequency, gearbox-input peak, shuffle frequency, shuffle damping (σ-weighted, per
    # 100 % change). The tyre is seen more than the half-shafts, the viscous damping least.
    jac = [[10.8, 4.8, 0, 0], [8.8, 0, 0, 11.3], [9.7, 8.2, 7.3, 0], [0, 9.1, 11.6, 5.3]]
    objective = _Linear(jac)
    norms = np.linalg.norm(objective.jac, axis=0)
    greedy = identifiable(objective, order=sorted(range(4), key=lambda j: -norms[j]))
    best = identifiable(objective)

    def worst(cols):  # largest linearised relative standard error (values are 1)
        a = objective.jac[:, cols]
        return float(np.max(np.sqrt(np.diag(np.linalg.inv(a.T @ a)))))

    assert greedy == [0, 1, 2]  # best-seen first: damper, tyre, half-shafts; no room for c
    assert best == [0, 1, 3]  # the viscous damping the peak pins, beside damper and shafts
    assert worst(best) < 0.1 < 0.3 < worst(greedy) <= 0.5
    # all four: some parameter undetermined (relative standard error > 0.5)
    assert worst([0, 1, 2, 3]) > 0.5
