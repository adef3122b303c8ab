"""Every parameter reachable (issue 22, item 7): list parameters set, layered, scaled; the
engine's torque scale freed; a prior for a parameter that is not free; priors shown."""

from __future__ import annotations

import numpy as np
import pytest
from torsion.calib.free import apply, parse_free
from torsion.calib.nuisance import nuisance_parameters, with_prior_overrides
from torsion.model.errors import ParameterError
from torsion.model.params import load_parameters

import torsion.cli.main

TORQUE = [1100, 1500, 2000, 2100, 2100, 2000, 1800, 1600, 1350]  # the preset's curve [Nm]


def test_list_parameter_set_scaled_and_layered(tmp_path):
    p = load_parameters(
        overrides=["engine.full_load_torque=[1000,1400,1900,2000,2000,2000,1900,1800,1700]"]
    )
    np.testing.assert_allclose(
        p.value("engine.full_load_torque"), [1000, 1400, 1900, 2000, 2000, 2000, 1900, 1800, 1700]
    )
    scaled = load_parameters(overrides=["engine.full_load_torque=*0.95"])
    np.testing.assert_allclose(scaled.value("engine.full_load_torque"), 0.95 * np.array(TORQUE))
    one_gear = load_parameters(overrides=["gearbox.input_inertia[10]=*1.05"])
    inertia = one_gear.value("gearbox.input_inertia")
    assert inertia[9] == pytest.approx(1.05 * 0.196) and inertia[8] == pytest.approx(0.196)
    stiff = load_parameters(overrides=["damper.main_stiffness=*1.1"])
    assert stiff.parameter("damper.main_stiffness").display_value() == pytest.approx(416.9)
    layer = tmp_path / "truck.toml"
    layer.write_text(
        '[engine.full_load_torque]\nvalue = [1,2,3,4,5,6,7,8,9]\nunit = "kNm"\nsd = "4 %"\n'
    )
    layered = load_parameters(params_file=layer)
    np.testing.assert_allclose(layered.value("engine.full_load_torque"), 1000 * np.arange(1, 10))
    assert layered.parameter("engine.full_load_torque").sd == pytest.approx(0.04)
    with pytest.raises(ParameterError, match="expected a list of 9 values"):
        load_parameters(overrides=["engine.full_load_torque=2000 Nm"])
    with pytest.raises(ParameterError, match="expected 9 values"):
        load_parameters(overrides=["engine.full_load_torque=[1,2]"])
    with pytest.raises(ParameterError, match="FACTOR"):
        load_parameters(overrides=["damper.main_stiffness=*big"])


def test_engine_torque_scale_can_be_freed():
    preset = load_parameters()
    (free,) = parse_free(["engine.full_load_torque"], preset)
    assert free.kind == "scale" and free.keys == ("engine.full_load_torque",)
    moved = apply(preset, [free], [1.05])
    np.testing.assert_allclose(moved.value("engine.full_load_torque"), 1.05 * np.array(TORQUE))
    nuisances, unstated = nuisance_parameters(preset, [free])
    assert "engine.full_load_torque" not in {n.key for n in nuisances} and not unstated


def test_every_preset_parameter_has_a_prior_and_the_cli_shows_it(capsys):
    preset = load_parameters()
    for p in preset:
        assert np.isfinite(p.sd) and p.sd >= 0 and p.sd_basis, p.key
    # the spreads of one truck type, read as 95 % ranges (sd = half)
    assert preset.parameter("flywheel.inertia").sd == pytest.approx(0.025)
    assert preset.parameter("propshaft.front_stiffness").sd == pytest.approx(0.075)
    assert preset.parameter("damper.main_hysteresis").sd == pytest.approx(0.125)
    assert (
        preset.parameter("gearbox.ratio").sd == 0
        and preset.parameter("gearbox.ratio").sd_basis == "exact"
    )
    assert torsion.cli.main.main(["params"]) == 0
    out = capsys.readouterr().out
    assert "[sd 2.5 % catalogue]" in out and "[exact]" in out


def test_prior_for_a_parameter_that_is_not_free():
    preset = load_parameters()
    base, rest = with_prior_overrides(
        preset, ["flywheel.inertia=1.4±0.014 kg m^2", "halfshafts=1±0.2"]
    )
    assert rest == ["halfshafts=1±0.2"]  # not a key: left for the free set
    p = base.parameter("flywheel.inertia")
    assert p.value == pytest.approx(1.4) and p.sd == pytest.approx(0.01)
    assert preset.parameter("flywheel.inertia").value == pytest.approx(1.307)  # a copy


def test_prior_routing_in_a_calibration():
    from torsion.calib.campaign import _free_set
    from torsion.calib.errors import CalibrationError
    from torsion.calib.targets import Observation, TargetSet

    preset = load_parameters()
    targets = TargetSet([], [Observation("c", "frequency", 40.0, 0.2)], "test")
    base, free, _, _ = _free_set(
        preset,
        targets,
        ["damper.main_stiffness"],
        (),
        ["damper.main_stiffness=379±5%", "flywheel.inertia=1.307±2%"],
    )
    assert free[0].prior[1] == pytest.approx(0.05 * free[0].prior[0])
    assert base.parameter("flywheel.inertia").sd == pytest.approx(0.02)
    with pytest.raises(CalibrationError, match="names neither"):
        _free_set(preset, targets, ["damper.main_stiffness"], (), ["no.such=1±1"])
