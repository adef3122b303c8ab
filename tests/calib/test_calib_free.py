"""Free parameters: names, groups, bounds and priors with units; applying them to a set."""

from __future__ import annotations

import math

import pytest
from torsion.calib.errors import CalibrationError
from torsion.calib.free import (
    HALFSHAFT_KEYS,
    apply,
    apply_bounds,
    apply_priors,
    default_free_names,
    parse_free,
)
from torsion.calib.targets import Observation
from torsion.model.params import load_parameters

NM_PER_DEG = 180.0 / math.pi  # N m/rad in one N m/deg


@pytest.fixture(scope="module")
def preset():
    return load_parameters()


def test_names_groups_and_gears(preset):
    free = parse_free(["damper.main_stiffness,halfshafts", "gearbox.input_inertia[10]"], preset)
    stiffness, halfshafts, inertia = free
    assert stiffness.kind == "value" and stiffness.initial == pytest.approx(379 * NM_PER_DEG)
    assert stiffness.unit == "Nm/deg" and stiffness.si_unit == "N*m/rad"
    assert halfshafts.kind == "scale" and halfshafts.keys == HALFSHAFT_KEYS
    assert inertia.index == 10 and inertia.initial == pytest.approx(0.196)
    whole = parse_free(["gearbox.input_inertia"], preset)[0]  # per-gear key: one factor
    assert whole.kind == "scale" and whole.keys == ("gearbox.input_inertia",)


def test_apply_sets_values_factors_and_one_gear(preset):
    free = parse_free(["damper.main_stiffness,halfshafts,gearbox.input_inertia[10]"], preset)
    out = apply(preset, free, [18995.0, 1.25, 0.25])
    assert out.value("damper.main_stiffness") == 18995.0
    for key in HALFSHAFT_KEYS:
        assert out.value(key) == pytest.approx(1.25 * preset.value(key), rel=1e-15)
    assert out.value("gearbox.input_inertia", 10) == 0.25
    assert out.value("gearbox.input_inertia", 9) == pytest.approx(0.196)
    assert preset.value("damper.main_stiffness") == pytest.approx(379 * NM_PER_DEG)


def test_bounds_with_units_plain_and_relative(preset):
    free = parse_free(["damper.main_stiffness,halfshafts,tyre.relaxation_length"], preset)
    free = apply_bounds(
        free,
        [
            "damper.main_stiffness=250:450 Nm/deg",
            "halfshafts=0.7:1.4",
            "tyre.relaxation_length=-30%:+25%",
        ],
    )
    assert (free[0].lower, free[0].upper) == pytest.approx((250 * NM_PER_DEG, 450 * NM_PER_DEG))
    assert (free[1].lower, free[1].upper) == (0.7, 1.4)
    assert (free[2].lower, free[2].upper) == pytest.approx((0.28, 0.5))
    # without a unit: the unit the parameter set writes (Nm/deg for the damper)
    plain = apply_bounds(free, ["damper.main_stiffness=300:400"])[0]
    assert plain.lower == pytest.approx(300 * NM_PER_DEG)
    si = apply_bounds(free, ["damper.main_stiffness=15000:25000 N*m/rad"])[0]
    assert (si.lower, si.upper) == (15000.0, 25000.0)


@pytest.mark.parametrize(
    "text, words",
    [
        ("damper.main_stiffness", ["NAME=LO:HI"]),
        ("damper.main_stiffness=450:250 Nm/deg", ["LO < HI"]),
        ("damper.main_stiffness=250:450 Hz", ["Hz"]),
        ("damper.main_stiffness=-1:450 Nm/deg", ["positive"]),
        ("halfshafts=0.5:2 Nm/rad", ["plain factors"]),
        ("tyre.slip_stiffness=1:2", ["not a free parameter", "--free"]),
        ("damper.main_stiffness=a:b", ["LO:HI"]),
    ],
)
def test_bad_bounds(preset, text, words):
    free = parse_free(["damper.main_stiffness,halfshafts"], preset)
    with pytest.raises(CalibrationError) as info:
        apply_bounds(free, [text])
    assert "--bounds" in str(info.value)
    for word in words:
        assert word in str(info.value)


def test_priors(preset):
    free = parse_free(["damper.main_stiffness,halfshafts"], preset)
    free = apply_priors(free, ["damper.main_stiffness=330±10 Nm/deg", "halfshafts=1+-20%"])
    assert free[0].prior == pytest.approx((330 * NM_PER_DEG, 10 * NM_PER_DEG))
    assert free[1].prior == pytest.approx((1.0, 0.2))
    with pytest.raises(CalibrationError, match="MEAN±SD"):
        apply_priors(free, ["halfshafts=1"])


def test_bad_free_names(preset):
    with pytest.raises(CalibrationError, match=r"damper\.main_stifness.*did you mean"):
        parse_free(["damper.main_stifness"], preset)
    with pytest.raises(CalibrationError, match="named twice"):
        parse_free(["halfshafts,rear_axle.left_halfshaft_stiffness"], preset)
    with pytest.raises(CalibrationError, match="not a per-gear"):
        parse_free(["damper.main_stiffness[3]"], preset)
    with pytest.raises(CalibrationError, match="no parameter"):
        parse_free([" , "], preset)


def test_default_free_set_follows_the_modes(preset):
    clutch = Observation("c", "frequency", 40.0, 0.25, "clutch")
    shuffle = Observation("c", "frequency", 3.4, 0.1, "shuffle")
    peak = Observation("c", "amplitude", 69.3, 2.0, "clutch", "gearbox_input")
    assert default_free_names([clutch], preset) == ["damper.main_stiffness"]
    assert default_free_names([clutch, shuffle], preset) == [
        "damper.main_stiffness",
        "halfshafts",
        "tyre.relaxation_length",
    ]
    assert default_free_names([peak], preset) == [
        "damper.main_stiffness",
        "damper.viscous_damping",
    ]
