"""The study's 6x4 truck (preset heavy_truck_6x4): the issue's acceptance figures.

Independent truths: the study's modal results (paper, "Mechanism of powertrain torsional
resonance": shuffle 3.3 Hz, clutch mode 42.1 Hz with > 88 % of its energy in the damper s, GB-I
about 2.98 × GB-O, 3rd order crossing at 850 rpm) and the reconstruction's independent solve of
the 15-DOF model from the Appendix values (model-reconstruction.md 2.3, case A).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from torsion.model.campbell import campbell, rpm_of_crossing
from torsion.model.linear import RPM
from torsion.model.params import ParameterSet
from torsion.model.powertrain import Powertrain, gear_sweep

STUDY_SPRINGS = {
    "k2",
    "k3",
    "s",
    "kg1",
    "kp",
    "k8",
    "k9",
    "k10",
    "k11",
    "k13",
    "kg2",
    "k14",
    "k15",
    "kt10",
    "kt11",
    "kt14",
    "kt15",
}


@pytest.fixture(scope="module")
def preset() -> ParameterSet:
    return ParameterSet.preset("heavy_truck_6x4")


@pytest.fixture(scope="module")
def tenth(preset):
    train = Powertrain(preset.with_load("full"))
    return train.modes(10, train.operating_point(1000 * RPM))


def test_fifteen_dof_with_study_labels(tenth):
    assert len(tenth.model.coordinate_names) == 15
    assert "J4" not in tenth.model.coordinate_names  # the stuck disc is reported under J3
    assert set(tenth.spring_names) == STUDY_SPRINGS
    assert len(tenth.inertia_names) == 16
    assert tenth.shapes[tenth.inertia_names.index("J4")].tolist() == pytest.approx(
        tenth.shapes[tenth.inertia_names.index("J3")].tolist()
    )


def test_acceptance_tenth_gear_full_load(tenth):
    assert tenth.rigid.sum() == 1 and (~tenth.rigid).sum() == 14
    assert 3.0 <= tenth.frequency_of("shuffle") <= 3.5
    clutch = tenth.index_of("clutch")
    assert 40.0 <= tenth.frequencies_hz[clutch] <= 46.0
    assert tenth.energy_of(clutch)["s"] > 0.85
    shape = tenth.shape_of(clutch)
    assert 2.7 <= shape["J5"] / shape["J6"] <= 3.3


def test_reproduces_reconstruction_frequency_list(tenth):
    # model-reconstruction.md 2.3, case A (table values, s = 379 Nm/deg, kt = 5468 Nm/rad)
    case_a = [
        3.21,
        12.88,
        13.06,
        13.14,
        13.19,
        44.71,
        109.16,
        208.87,
        464.91,
        496.47,
        728.31,
        857.58,
        865.55,
        2535.70,
    ]
    assert tenth.frequencies_hz[1:] == pytest.approx(case_a, rel=1e-3)
    clutch = tenth.index_of("clutch")
    assert tenth.energy_of(clutch)["s"] == pytest.approx(0.901, abs=0.002)


def test_third_order_crosses_clutch_mode(preset):
    train = Powertrain(preset.with_load("full"))
    result = campbell(train, 10)
    rpm = rpm_of_crossing(result, 3.0, "clutch")
    assert 780.0 <= rpm <= 920.0
    # crossing rpm = 60 f / 3 for a frequency constant over the range
    assert rpm == pytest.approx(60.0 * result.frequencies_hz[0, 6] / 3.0, rel=2e-3)
    labels = {o.kind for o in result.orders}
    assert labels == {"engine", "cardan", "mesh"}
    cardan = next(o for o in result.orders if o.kind == "cardan")
    assert cardan.order == pytest.approx(2.0 / 3.0)  # 2 x propshaft speed, 10th gear ratio 3
    mesh_orders = sorted(o.order for o in result.orders if o.kind == "mesh")
    assert mesh_orders == pytest.approx([59 / 3, 20.0])


def test_damper_stiffness_override_tunes_the_clutch_mode(preset):
    # The reconstruction (3.1): 331.5 Nm/deg puts the clutch mode at 42.10 Hz.
    tuned = preset.with_overrides(['damper.main_stiffness="331.5 Nm/deg"']).with_load("full")
    train = Powertrain(tuned)
    result = train.modes(10, train.operating_point(1000 * RPM))
    assert result.frequency_of("clutch") == pytest.approx(42.10, abs=0.03)
    # and the study's optimised clutch, 0.8 x that stiffness: 38.13 Hz
    train = Powertrain(preset.with_overrides(['damper.main_stiffness="265.2 Nm/deg"']))
    assert train.modes(10, train.operating_point(1000 * RPM)).frequency_of(
        "clutch"
    ) == pytest.approx(38.13, abs=0.05)


def test_clutch_mode_falls_in_higher_gears(preset):
    rows = gear_sweep(preset, ["full", "empty"])
    assert len(rows) == 32
    for load in ("full", "empty"):
        clutch = [r["clutch_hz"] for r in rows if r["load"] == load]
        assert np.all(np.diff(clutch[:15]) < 0), clutch
    full_10 = next(r for r in rows if r["gear"] == 10 and r["load"] == "full")
    assert full_10["clutch_hz"] == pytest.approx(44.71, abs=0.02)


def test_referral_to_another_shaft_leaves_frequencies_unchanged(preset):
    # Refer everything behind the gearbox to the gearbox input (factor n = 3 in 10th gear):
    # J' = J/n², k' = k/n², mesh radii /n, final drive n·i0. Frequencies must not change;
    # own-shaft amplitudes behind the gearbox scale by n.
    n = 3.0
    base = preset.with_load("full")
    train = Powertrain(base)
    reference = train.modes(10, train.operating_point(1000 * RPM))
    values = {
        "gearbox.ratio[10]": 1.0,
        "gearbox.output_inertia[10]": f"{0.594 / n**2!r} kg m^2",
        "transfer.driving_base_radius": f"{113.1 / n!r} mm",
        "transfer.driven_base_radius": f"{113.1 / n!r} mm",
        "driveline.final_drive_ratio": 4.0 * n,
    }
    for key in (
        "transfer.driving_inertia",
        "transfer.thru_shaft_inertia",
        "transfer.driven_inertia",
        "rear_axle.inertia",
        "middle_axle.inertia",
        "rear_axle.left_wheel_inertia",
        "rear_axle.right_wheel_inertia",
        "middle_axle.left_wheel_inertia",
        "middle_axle.right_wheel_inertia",
    ):
        values[key] = f"{base.value(key) / n**2!r} kg m^2"
    for key in (
        "propshaft.front_stiffness",
        "transfer.thru_shaft_stiffness",
        "propshaft.rear_stiffness",
        "rear_axle.left_halfshaft_stiffness",
        "rear_axle.right_halfshaft_stiffness",
        "middle_axle.input_stiffness",
        "middle_axle.left_halfshaft_stiffness",
        "middle_axle.right_halfshaft_stiffness",
    ):
        values[key] = f"{base.value(key) / n**2!r} Nm/rad"
    # keep the shaft damping coefficients equal: c = 2ζ sqrt(k J_red) scales by 1/n² too
    referred = base.with_values(values, "test referral")
    train2 = Powertrain(referred)
    result = train2.modes(10, train2.operating_point(1000 * RPM))
    assert result.frequencies_hz == pytest.approx(reference.frequencies_hz, rel=1e-9, abs=1e-9)
    clutch_a, clutch_b = reference.index_of("clutch"), result.index_of("clutch")
    a, b = reference.shape_of(clutch_a), result.shape_of(clutch_b)
    assert b["J9"] / b["J5"] == pytest.approx(n * a["J9"] / a["J5"], rel=1e-9)
    assert reference.damping_ratios == pytest.approx(result.damping_ratios, rel=1e-6, abs=1e-9)


def test_damper_stage_follows_mean_torque(preset):
    train = Powertrain(preset)
    low = train.linear_model(10, train.operating_point(1000 * RPM, torque=10.0))
    high = train.linear_model(10, train.operating_point(1000 * RPM, torque=2000.0))
    # beyond the end stop (2978 N m) by several smoothing widths (1/1000 rad)
    beyond = train.linear_model(10, train.operating_point(1000 * RPM, torque=12000.0))
    s_low, s_high, s_beyond = (
        next(x for x in m.springs if x.name == "s").stiffness for m in (low, high, beyond)
    )
    assert s_low == pytest.approx(math.degrees(6.4), rel=1e-6)  # 6.4 Nm/deg in Nm/rad
    assert s_high == pytest.approx(math.degrees(379), rel=1e-6)
    assert s_beyond == pytest.approx(math.degrees(3e4), rel=1e-3)
    assert "stop stage" in beyond.states["s"]
    assert "main stage" in high.states["s"] and "pre stage" in low.states["s"]
    # the twist carrying 2000 N m: 3.5 deg + (2000 − 6.4·3.5)/379 deg (reconstruction 1.3: 8.73)
    twist = float(high.states["s"].split("twist ")[1].split(" deg")[0])
    assert twist == pytest.approx(3.5 + (2000 - 6.4 * 3.5) / 379, abs=0.01)
    # above the static capacity (3200 N m) the clutch slips: flywheel and disc decouple
    slipping = train.linear_model(10, train.operating_point(1000 * RPM, torque=3300.0))
    assert slipping.states["clutch"] == "slipping" and len(slipping.coordinate_names) == 16


def test_tyre_spring_limit_and_vehicle_inertia(preset):
    net = Powertrain(preset).resolved(10)
    model = Powertrain(preset).linear_model(10)
    kt = next(s for s in model.springs if s.name == "kt10").stiffness
    assert kt == pytest.approx(1.2e5 * 0.54**2 / (0.4 * 16), rel=1e-12)  # 5468 Nm/rad
    j16 = net.inertias[net.index("vehicle")].inertia
    assert j16 == pytest.approx(48400 * 0.54**2 / 16, rel=1e-12)
    # the Appendix's 883.9 kg m² corresponds to 48.5 t; ours is 48.4 t (reconstruction 1.2)
    assert j16 == pytest.approx(preset.value("reference.vehicle_inertia"), rel=3e-3)
    # the gearbox base radius in 10th gear reproduces the Appendix's 114.6 mm
    assert net.element("kg1")["base_radius_to"] == pytest.approx(0.1146, rel=1e-9)
    # vehicle speed at 1000 rpm in 10th: 1000/(3·4) rpm at the wheel × r
    assert model.vehicle_speed == pytest.approx(1000 * RPM / 12 * 0.54, rel=1e-9)


def test_one_clutch_mode_in_every_gear(preset):
    # In direct drive (16th) the damper's energy spreads over two modes; the clutch mode is the
    # one with the largest damper share, and only it is called "clutch".
    train = Powertrain(preset)
    for gear in range(1, 17):
        result = train.modes(gear, train.operating_point(1000 * RPM))
        assert result.kinds.count("clutch") == 1, gear
        clutch = result.index_of("clutch")
        shares = [result.damper_share(r) for r in range(len(result.kinds))]
        assert clutch == int(np.argmax(shares))
    top = train.modes(16, train.operating_point(1000 * RPM))
    assert top.damper_share(top.index_of("clutch")) > 0.5


def test_vectorised_loss_factors_equal_the_per_spring_law():
    # Second method: Spring.loss_factor_at, one spring and one frequency at a time (tyres give the
    # Maxwell part, shafts the viscous part, the damper the hysteretic part; ω = 0 as well).
    import numpy as np
    from torsion.model.modal import loss_factors
    from torsion.model.params import ParameterSet
    from torsion.model.powertrain import Powertrain

    train = Powertrain(ParameterSet.preset().with_load("full"))
    model = train.linear_model(10)
    omega = np.array([0.0, 3.0, 270.0, 1.6e4])
    expected = np.array([[s.loss_factor_at(w) for w in omega] for s in model.springs])
    assert np.allclose(loss_factors(model.springs, omega), expected, rtol=1e-13, atol=0.0)


def test_resolved_network_is_cached_per_parameter_set_and_copied():
    # The second resolve of the same values is the cache's; a changed value is resolved anew;
    # callers get their own copies (changing one does not change the next).
    from torsion.model.params import ParameterSet
    from torsion.model.powertrain import Powertrain

    params = ParameterSet.preset().with_load("full")
    a = Powertrain(params).resolved(10)
    b = Powertrain(ParameterSet.preset().with_load("full")).resolved(10)
    assert a is not b and a.places == b.places
    assert [e.values for e in a.elements] == [e.values for e in b.elements]
    a.places["engine_front"] = 99
    a.elements[0].values["stiffness"] = -1.0
    c = Powertrain(params).resolved(10)
    assert c.places["engine_front"] != 99 and c.elements[0].values["stiffness"] > 0
    heavier = Powertrain(params.with_load("empty")).resolved(10)
    vehicle = [i.inertia for i in heavier.inertias] != [i.inertia for i in c.inertias]
    assert vehicle  # another load: other vehicle inertia
