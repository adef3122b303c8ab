"""The physical ranges of the parameter layer (``model/ranges.py``) refuse only what no truck has.

Independent truths: the shipped preset (every value a real truck's), its priors (a draw of ±2 sd
is a truck of the same type), the calibration's bounds (0.5-2 x the start, ``calib/free.py``)
for the parameters the campaigns free, and the engine's own key table.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from torsion.model.errors import ParameterError
from torsion.model.params import ParameterSet
from torsion.model.ranges import CONSISTENCY, RANGES, range_of

PRESET = ParameterSet.preset()


def _range(p):
    from torsion.model.params import physical_sign

    return range_of(p.key, p.si_unit, physical_sign(p.key))


def test_every_preset_value_is_in_range_and_plausible():
    assert not PRESET.implausible()
    for p in PRESET:
        r = _range(p)
        if r is None:
            continue
        for x in np.atleast_1d(p.value):
            assert r.contains(float(x)) and r.is_plausible(float(x)), (p.key, x)


def test_prior_draws_of_two_sd_stay_valid():
    # a draw of the preset's prior (value x (1 ± 2 sd)) is a truck: inside its physical range
    checked = 0
    for p in PRESET:
        r = _range(p)
        if r is None or not (math.isfinite(p.sd) and p.sd > 0):
            continue
        for x in np.atleast_1d(p.value):
            for factor in (1 - 2 * p.sd, 1 + 2 * p.sd):
                assert r.contains(float(x) * factor), (p.key, x, factor)
                checked += 1
    assert checked > 100


# the parameters the sample campaign, the hidden-truck benchmarks and the demo free
FREED = (
    "damper.main_stiffness",
    "damper.viscous_damping",
    "damper.main_hysteresis",
    "damper.pre_stiffness",
    "rear_axle.left_halfshaft_stiffness",
    "rear_axle.right_halfshaft_stiffness",
    "middle_axle.left_halfshaft_stiffness",
    "middle_axle.right_halfshaft_stiffness",
    "tyre.relaxation_length",
    "tyre.slip_stiffness",
    "flywheel.inertia",
    "engine.charge_time_constant",
    "clutch.static_capacity",
)


@pytest.mark.parametrize("key", FREED)
def test_calibration_bounds_stay_valid(key):
    # the optimiser may go to 0.5 x and 2 x the start (calib/free.py _default_bounds)
    for factor in (0.5, 2.0):
        PRESET.with_overrides([f"{key}=*{factor}"])


def test_every_tabled_key_is_a_known_parameter():
    from torsion.model.engine.parameters import KEYS

    known = set(PRESET.keys()) | {key for _, key, _, _ in KEYS}
    assert set(RANGES) <= known, sorted(set(RANGES) - known)
    for rule in CONSISTENCY:
        assert set(rule.keys) <= known, rule.keys


def test_an_error_names_the_key_the_value_and_the_range():
    with pytest.raises(ParameterError) as info:
        PRESET.with_overrides(["clutch.kinetic_ratio=5"])
    text = str(info.value)
    assert "clutch.kinetic_ratio" in text and "= 5" in text and "positive value up to 1" in text


def test_rules_between_keys_hold_after_all_overrides():
    # a longer crank and a longer conrod together are fine; one at a time is refused
    both = PRESET.with_overrides(["engine.crank_radius=300 mm", "engine.conrod_length=900 mm"])
    assert both.value("engine.crank_radius") == pytest.approx(0.3)
    with pytest.raises(ParameterError, match="conrod"):
        PRESET.with_overrides(["engine.crank_radius=300 mm"])


def test_implausible_values_are_warned_not_refused():
    soft = PRESET.with_overrides(["damper.main_stiffness=1e-9 Nm/deg"])
    (warning,) = soft.implausible()
    assert "damper.main_stiffness" in warning and "implausible" in warning


def test_a_stiffness_typed_per_radian_for_per_degree_is_flagged():
    """400 Nm/rad for the damper's 400 Nm/deg is 57 times too soft: a warning that asks about
    the unit; the same number per degree is plausible and silent."""
    slip = PRESET.with_overrides(["damper.main_stiffness=400 Nm/rad"])
    (warning,) = slip.implausible()
    assert "damper.main_stiffness" in warning and "meant per deg, not per rad" in warning
    assert not PRESET.with_overrides(["damper.main_stiffness=400 Nm/deg"]).implausible()
    # far outside with either unit: implausible, without a unit question
    (far,) = PRESET.with_overrides(["damper.main_stiffness=1e-9 Nm/deg"]).implausible()
    assert "meant per" not in far


def test_prior_draws_of_the_damper_stages_stay_plausible():
    for key in ("damper.pre_stiffness", "damper.main_stiffness", "damper.stop_stiffness"):
        p = PRESET.parameter(key)
        r = _range(p)
        for f in (0.8, 1.25):  # beyond the prior's ±2 sd of 7.5 %
            assert r.is_plausible(float(p.value) * f), key


def test_a_value_without_its_unit_is_refused_naming_the_listed_unit():
    from torsion.model.errors import ParameterError

    with pytest.raises(
        ParameterError, match=r'400 has no unit; write it with one, like "400 Nm/deg"'
    ):
        PRESET.with_overrides(["damper.main_stiffness=400"])
