"""Modal calibration against known parameter sets: recovery, standard errors, the study's case.

Truth: the preset with the damper main stiffness −15 %, the four half-shafts +15 % and the tyre
relaxation length +12 %; its clutch-mode and shuffle frequencies (from :func:`gear_sweep` of the
model package, not the calibration code) with noise at the tracking resolution are the targets.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from torsion.calib.campaign import Settings, calibrate
from torsion.calib.free import HALFSHAFT_KEYS
from torsion.calib.targets import Case, Observation, TargetSet, case_name
from torsion.model.params import load_parameters
from torsion.model.powertrain import Powertrain, gear_sweep

import torsion.cli.main

CLUTCH_SIGMA, SHUFFLE_SIGMA = 0.25, 0.1
S_FACTOR, H_FACTOR, SIGMA_FACTOR = 0.85, 1.15, 1.12


@pytest.fixture(scope="module")
def preset():
    return load_parameters()


@pytest.fixture(scope="module")
def truth(preset):
    values = {
        "damper.main_stiffness": f"{S_FACTOR * preset.value('damper.main_stiffness')!r} N*m/rad",
        "tyre.relaxation_length": f"{SIGMA_FACTOR * preset.value('tyre.relaxation_length')!r} m",
    }
    for key in HALFSHAFT_KEYS:
        values[key] = f"{H_FACTOR * preset.value(key)!r} N*m/rad"
    return preset.with_values(values, "truth")


def noisy_rows(truth, gears, seed):
    rng = np.random.default_rng(seed)
    rows = gear_sweep(truth, ["full", "empty"], gears)
    for row in rows:
        row["clutch_hz"] += rng.normal(0.0, CLUTCH_SIGMA)
        row["shuffle_hz"] += rng.normal(0.0, SHUFFLE_SIGMA)
    return rows


def target_set(rows) -> TargetSet:
    cases, obs = [], []
    for r in rows:
        name = case_name(r["gear"], r["load"], r["load_kg"], 1.0)
        cases.append(Case(name, r["gear"], r["load"], r["load_kg"], 1.0))
        obs.append(Observation(name, "frequency", r["clutch_hz"], CLUTCH_SIGMA, "clutch"))
        obs.append(Observation(name, "frequency", r["shuffle_hz"], SHUFFLE_SIGMA, "shuffle"))
    return TargetSet(cases, obs, "synthetic")


@pytest.mark.slow  # 10 s or more on 2 shared cores (issue 27's quick tier)
def test_joint_fit_from_a_targets_toml_recovers_the_truth(tmp_path, preset, truth, capsys):
    rows = noisy_rows(truth, [2, 5, 8, 10, 12, 14, 16], seed=11)
    lines = []
    for r in rows:
        for mode in ("clutch", "shuffle"):
            lines += [
                "[[target]]",
                f"gear = {r['gear']}",
                f'load = "{r["load"]}"',
                f'mode = "{mode}"',
                f"frequency_hz = {r[f'{mode}_hz']!r}",
                "",
            ]
    targets = tmp_path / "targets.toml"
    targets.write_text("\n".join(lines), encoding="utf-8")
    out = tmp_path / "calibration"
    code = torsion.cli.main.main(
        ["calibrate", "--targets", str(targets), "--out", str(out), "--quiet"]
    )
    assert code == 0
    result = json.loads((out / "calibration.json").read_text())
    p = result["parameters"]
    s_true = S_FACTOR * preset.value("damper.main_stiffness")
    s = p["damper.main_stiffness"]
    assert s["unit"] == "Nm/rad"
    assert s["initial"] == pytest.approx(preset.value("damper.main_stiffness"))
    assert abs(s["value"] / s_true - 1) < 0.02
    assert abs(s["value"] - s_true) < 3 * s["stderr"]
    h = p["halfshafts"]
    assert abs(h["value"] / H_FACTOR - 1) < 0.10
    assert abs(h["value"] - H_FACTOR) < 3 * h["stderr"]
    for key in HALFSHAFT_KEYS:  # the keys the factor sets are listed with their SI values
        k_true = H_FACTOR * preset.value(key)
        assert abs(p[key]["value"] / k_true - 1) < 0.10
        assert p[key]["derived_from"] == "halfshafts"
        assert abs(p[key]["value"] - k_true) < 3 * p[key]["stderr"]
    assert result["method"] == "lsq" and result["cost"] < result["cost_before"]
    assert len(result["cases"]) == 28 and {"target_hz", "before_hz", "after_hz"} <= set(
        result["cases"][0]
    )
    corr = np.array(result["correlation"]["matrix"])
    assert corr.shape == (3, 3) and np.allclose(np.diag(corr), 1.0)
    # per-case fits: never worse than the start; two targets and two determined parameters
    # are an exact fit (below 16th gear: there the damper stiffness hardly moves the paired
    # mode and the bounds stop the fit)
    for fit in result["case_fits"]:
        assert fit["cost"] <= fit["cost_before"] + 1e-9
        residuals = [c["residual_case_fit"] for c in result["cases"] if c["case"] == fit["case"]]
        if not fit["case"].startswith("g16"):
            assert len(fit["free"]) == 2 and np.max(np.abs(residuals)) < 1e-3
    # parameters.toml is loadable with --params and reproduces the fitted frequencies
    calibrated = load_parameters(params_file=out / "parameters.toml")
    assert calibrated.value("damper.main_stiffness") == pytest.approx(s["value"], rel=1e-12)
    first = result["cases"][0]
    train = Powertrain(calibrated.with_load(first["load"]))
    modes = train.modes(first["gear"], train.operating_point(1000 * 2 * math.pi / 60))
    assert modes.frequency_of(first["mode"]) == pytest.approx(first["after_hz"], rel=1e-9)
    assert "parameter" in capsys.readouterr().out


@pytest.mark.slow  # 10 s or more on 2 shared cores (issue 27's quick tier)
def test_standard_errors_cover_the_truth_in_repeated_draws(tmp_path, preset, truth):
    free = ["damper.main_stiffness,halfshafts,tyre.relaxation_length"]
    inside_s = inside_h = 0
    draws = 16
    for seed in range(draws):
        targets = target_set(noisy_rows(truth, [4, 8, 11, 14], seed=100 + seed))
        result = calibrate(
            preset,
            targets,
            tmp_path / f"draw{seed}",
            free,
            settings=Settings(fidelity="modal", fits="joint", quiet=True, executor="serial"),
        )
        p = result["parameters"]
        s_true = S_FACTOR * preset.value("damper.main_stiffness")
        inside_s += (
            abs(p["damper.main_stiffness"]["value"] - s_true)
            < 2 * p["damper.main_stiffness"]["stderr"]
        )
        inside_h += abs(p["halfshafts"]["value"] - H_FACTOR) < 2 * p["halfshafts"]["stderr"]
    # 2 sigma covers 95.4 %: at least 13 of 16 (a binomial tail below 1 % otherwise)
    assert inside_s >= 13 and inside_h >= 13


def test_study_10th_gear_values(tmp_path, preset):
    targets = tmp_path / "study.toml"
    targets.write_text(
        '[[target]]\ngear = 10\nload = "full"\nmode = "clutch"\nfrequency_hz = 40.0\n'
        'location = "gearbox_input"\norder = 3\npeak_amplitude_rpm = 69.3\n\n'
        '[[target]]\ngear = 10\nload = "full"\nmode = "shuffle"\nfrequency_hz = 3.4\n',
        encoding="utf-8",
    )
    out = tmp_path / "out"
    assert torsion.cli.main.main(["calibrate", "--targets", str(targets), "--out", str(out)]) == 0
    result = json.loads((out / "calibration.json").read_text())
    after = {c["mode"]: c["after_hz"] for c in result["cases"]}
    assert after["clutch"] == pytest.approx(40.0, abs=0.01)
    assert after["shuffle"] == pytest.approx(3.4, abs=0.01)
    # two targets determine two parameters: the tyre is left at its value, with a warning
    assert set(result["free"]) != set() and result["free_dropped"] == ["tyre.relaxation_length"]
    assert any("peak at gearbox_input cannot be predicted" in w for w in result["warnings"])
    # an independent check of the written set with the model
    calibrated = load_parameters(params_file=out / "parameters.toml")
    train = Powertrain(calibrated.with_load("full"))
    modes = train.modes(10, train.operating_point(1000 * 2 * math.pi / 60))
    assert modes.frequency_of("clutch") == pytest.approx(40.0, abs=0.01)
    assert modes.frequency_of("shuffle") == pytest.approx(3.4, abs=0.01)


def test_a_tight_prior_pins_its_parameter(tmp_path, preset, truth):
    targets = target_set(noisy_rows(truth, [6, 10], seed=3))
    result = calibrate(
        preset,
        targets,
        tmp_path / "prior",
        ["damper.main_stiffness,halfshafts"],
        priors=["halfshafts=1.0±0.001"],
        settings=Settings(fidelity="modal", fits="joint", quiet=True),
    )
    assert result["parameters"]["halfshafts"]["value"] == pytest.approx(1.0, abs=0.005)
    # the prior's sd, inflated by the Birge ratio of the (now worse) fit
    assert result["stderr_scale"] > 1.0
    assert result["parameters"]["halfshafts"]["stderr"] < 0.0011 * result["stderr_scale"]


def test_the_result_type_is_the_calibration_file(tmp_path, preset, truth):
    """Issue 13 pt 4: calibrate returns a CalibrationResult; loading calibration.json gives the
    same; SI and display values agree through the unit conversion (1 Nm/deg = 180/π Nm/rad)."""
    from torsion.calib.result import CalibrationResult

    targets = target_set(noisy_rows(truth, [6, 10], seed=3))
    out = tmp_path / "typed"
    result = calibrate(
        preset,
        targets,
        out,
        ["damper.main_stiffness,halfshafts"],
        settings=Settings(fidelity="modal", fits="joint", quiet=True),
    )
    assert isinstance(result, CalibrationResult)
    loaded = CalibrationResult.load(out)
    assert loaded.fitted == result.fitted and loaded.quality == result.quality
    assert set(result.fitted) == {"damper.main_stiffness", "halfshafts"}
    k = result.fitted["damper.main_stiffness"]
    assert (k.unit, k.display_unit) == ("Nm/rad", "Nm/deg")
    assert k.value == pytest.approx(k.display_value * 180 / math.pi, rel=1e-12)
    assert k.stderr == pytest.approx(k.display_stderr * 180 / math.pi, rel=1e-12)
    assert (
        result.value("damper.main_stiffness")
        == result["parameters"]["damper.main_stiffness"]["value"]
    )
    # the half-shaft keys are listed, derived from the factor, and not among the fitted
    derived = [p for p in result.parameters.values() if p.derived_from == "halfshafts"]
    assert len(derived) == 4
    assert all(p.value == pytest.approx(p.initial * result.value("halfshafts")) for p in derived)
    assert result.parameters_toml.is_file()
    assert result.quality.acceptable == (result.quality.chi2_per_dof <= 3.0)


def test_clutch_mode_pairing_in_the_top_gear(preset):
    """In 16th gear the damper's energy spreads over two modes; a target pairs with the nearer
    of them, and without a target the clutch mode is the largest damper share."""
    from torsion.calib.predict import clutch_frequency

    train = Powertrain(preset.with_load("full"))
    result = train.modes(16, train.operating_point(1000 * 2 * math.pi / 60))
    shares = [result.damper_share(i) for i in range(len(result.frequencies_hz))]
    largest = int(np.argmax(shares))
    second = int(np.argsort(shares)[-2])
    assert shares[second] > 0.1  # the mixed wheel mode holds an appreciable share
    f_largest, f_second = result.frequencies_hz[largest], result.frequencies_hz[second]
    assert clutch_frequency(result) == f_largest
    assert clutch_frequency(result, f_second + 0.5) == f_second
    assert clutch_frequency(result, f_largest - 0.5) == f_largest
