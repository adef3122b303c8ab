"""Parameter sets: units, the preset's contents, overrides, load cases and every bad input."""

from __future__ import annotations

import math

import numpy as np
import pytest
from torsion.model.errors import NetworkError, ParameterError
from torsion.model.network import Network
from torsion.model.params import ParameterSet, load_parameters
from torsion.model.units import UnitError, quantity_to_si

REQUIRED = [
    "damper.main_stiffness",
    "damper.main_hysteresis",
    "damper.pre_stiffness",
    "damper.stop_stiffness",
    "clutch.static_capacity",
    "tyre.slip_stiffness",
    "tyre.relaxation_length",
    "vehicle.mass",
]


@pytest.mark.parametrize(
    ("text", "si_unit", "expected"),
    [
        ("379 Nm/deg", "N*m/rad", 379 * 180 / math.pi),
        ("3.5 deg", "rad", 3.5 * math.pi / 180),
        ("77.5 mm", "m", 0.0775),
        ("650 rpm", "rad/s", 650 * 2 * math.pi / 60),
        ("1.461 kg m^2", "kg*m^2", 1.461),
        ("1.461 kg m2", "kg*m^2", 1.461),
        ("6.73e8 N/m", "N/m", 6.73e8),
        ("48.4 t", "kg", 48400.0),
        ("8 Nm s/rad", "N*m*s/rad", 8.0),
        ("0.01 rad/s", "rad/s", 0.01),
        ("42.5 Hz", "1/s", 42.5),
    ],
)
def test_engineering_units_to_si(text, si_unit, expected):
    assert quantity_to_si(text, si_unit)[0] == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize(
    ("text", "si_unit", "fragment"),
    [
        ("379 Nm", "N*m/rad", "dimension"),  # an angle is a dimension here: Nm is not Nm/rad
        ("650 Hz", "rad/s", "dimension"),  # a cycle frequency is not an angular speed
        ("379", "N*m/rad", "no unit"),
        ("379 blargs", "N*m/rad", "unknown unit"),
        ("inf Nm/deg", "N*m/rad", "finite"),
        ("Nm/deg", "N*m/rad", "number"),
    ],
)
def test_bad_quantities(text, si_unit, fragment):
    with pytest.raises(UnitError, match=fragment):
        quantity_to_si(text, si_unit)


def test_preset_documents_every_value():
    params = ParameterSet.preset("heavy_truck_6x4")
    for key in REQUIRED:
        assert key in params
    for p in params:
        assert p.meaning, p.key
        assert p.source or p.assumption, p.key
    assert params.value("damper.main_stiffness") == pytest.approx(379 * 180 / math.pi)
    assert params.value("gearbox.ratio", 10) == 3.0
    assert params.gear_count == 16
    assert params.value("driveline.final_drive_ratio") == 4.0
    # every value the network needs exists, and every Appendix value has a key
    network = Network.for_parameters(params)
    assert network.parameter_keys() <= set(params.keys())
    appendix = [
        0.244,
        0.54,
        1.307,
        0.012,
        0.196,
        0.594,
        0.236,
        0.053,
        0.169,
        1.461,
        883.9,
        4.15e6,
        4.93e6,
        1.05e5,
        1.13e6,
        4.36e3,
        4.57e3,
        9.62e5,
        6.73e8,
        6.83e5,
        8.05e8,
        1.64e4,
        0.0775,
        0.2698,
        0.123,
        5.3,
        3200,
        0.01,
        4,
        80,
        100,
        1000,
        0.0382,
        0.1131,
        4e-5,
        2.78,
        1.80,
        0.0041,
        0.049,
        0.01137,
        1e-3,
        1e-6,
        1.2e5,
        0.54,
        0.4,
        4.84e4,
        1.2258,
        0.7,
        8.0,
    ]
    si_values = []
    for p in params:
        si_values.extend(np.atleast_1d(p.value).tolist())
    for value in appendix:
        assert any(math.isclose(value, v, rel_tol=1e-9) for v in si_values), value
    angles = [math.radians(a) for a in (3.5, 11.3, 1.5, 9.3, 15, 3)]
    stiffness = [math.degrees(k) for k in (6.4, 379, 3e4)]
    for value in angles + stiffness:
        assert any(math.isclose(value, v, rel_tol=1e-9) for v in si_values), value


def test_overrides_and_load_cases(tmp_path):
    params = ParameterSet.preset()
    changed = params.with_overrides(['damper.main_stiffness="330 Nm/deg"', "gearbox.ratio[10]=3.1"])
    assert changed.value("damper.main_stiffness") == pytest.approx(330 * 180 / math.pi)
    assert changed.value("gearbox.ratio", 10) == 3.1
    assert changed.value("gearbox.ratio", 9) == params.value("gearbox.ratio", 9)
    assert params.value("damper.main_stiffness") == pytest.approx(379 * 180 / math.pi)  # unchanged
    assert sorted(changed.differences(params)) == ["damper.main_stiffness", "gearbox.ratio"]
    assert params.with_load("empty").value("vehicle.mass") == 9000.0
    assert params.with_load("full").value("vehicle.mass") == 48400.0
    assert params.with_load("30000").value("vehicle.mass") == 30000.0
    assert params.with_load("30 t").value("vehicle.mass") == 30000.0
    layer = tmp_path / "layer.toml"
    layer.write_text(
        '[damper]\nmain_stiffness = "331.5 Nm/deg"\n[tyre.relaxation_length]\n'
        'value = "0.35 m"\nsource = "fitted"\n'
    )
    layered = load_parameters(params_file=layer, overrides=["vehicle.mass=20000 kg"])
    assert layered.value("damper.main_stiffness") == pytest.approx(331.5 * 180 / math.pi)
    assert layered.value("tyre.relaxation_length") == 0.35
    assert layered.parameter("tyre.relaxation_length").source == "fitted"
    assert layered.value("vehicle.mass") == 20000.0


def _layer(tmp_path, text: str):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("text", "fragments"),
    [
        (
            '[damper]\nmain_stifness = "330 Nm/deg"\n',
            ["bad.toml", "main_stifness", "did you mean", "damper.main_stiffness"],
        ),
        (
            '[damper.main_stiffness]\nmeaning = "no value"\n',
            ["bad.toml", "damper.main_stiffness", "missing 'value'"],
        ),
        ('[damper]\nmain_stiffness = ""\n', ["bad.toml", "damper.main_stiffness", "missing value"]),
        (
            '[damper]\nmain_stiffness = "330 Nm"\n',
            ["bad.toml", "damper.main_stiffness", "dimension", "N*m/rad"],
        ),
        ("[damper]\nmain_stiffness = 330\n", ["bad.toml", "damper.main_stiffness", "no unit"]),
        (
            '[engine]\nfront_inertia = "0 kg m^2"\n',
            ["bad.toml", "engine.front_inertia", "positive"],
        ),
        ('[vehicle]\nmass = "-5 kg"\n', ["bad.toml", "vehicle.mass", "positive"]),
        ('[damper]\nmain_stiffness = "-3 Nm/deg"\n', ["damper.main_stiffness", "positive"]),
        ("[damper]\nmain_stiffness = nan\n", ["bad.toml", "damper.main_stiffness", "finite"]),
        (
            '[damper]\nmain_stiffness = "330 Nm/deg"\nmain_stiffness = "1"\n',
            ["bad.toml", "malformed TOML"],
        ),
        ("[damper\n", ["bad.toml", "malformed TOML"]),
        ("[gearbox]\nratio = [1, 2]\n", ["bad.toml", "gearbox.ratio", "16 values"]),
        ('[gearbox]\nratio = "3"\n', ["gearbox.ratio", "list"]),
    ],
)
def test_bad_parameter_files(tmp_path, text, fragments):
    with pytest.raises(ParameterError) as info:
        load_parameters(params_file=_layer(tmp_path, text))
    for fragment in fragments:
        assert fragment in str(info.value)


@pytest.mark.parametrize(
    ("option", "fragments"),
    [
        ("damper.main_stiffness", ["--set", "KEY=VALUE"]),
        ("damper.main_stiffness=", ["missing value", "damper.main_stiffness"]),
        ("damper.mian_stiffness=330 Nm/deg", ["unknown parameter key", "damper.main_stiffness"]),
        ("damper.main_stiffness=330 kg", ["--set", "dimension"]),
        ("vehicle.mass=0 kg", ["--set", "vehicle.mass", "positive"]),
        ("gearbox.ratio[17]=2", ["gear 17", "1–16"]),
    ],
)
def test_bad_overrides(option, fragments):
    with pytest.raises(ParameterError) as info:
        ParameterSet.preset().with_overrides([option])
    for fragment in fragments:
        assert fragment in str(info.value)


def test_bad_load_and_preset():
    with pytest.raises(ParameterError, match="--load"):
        ParameterSet.preset().with_load("heavy")
    with pytest.raises(ParameterError, match="unknown preset"):
        ParameterSet.preset("no_such_truck")
    with pytest.raises(ParameterError, match="does not exist"):
        load_parameters(params_file="/nonexistent/params.toml")


def test_a_complete_user_parameter_set_with_its_own_network(tmp_path):
    # A user models another driveline without code: a 2-inertia rig with its own network file.
    (tmp_path / "rig.network.toml").write_text(
        '[network]\nname = "rig"\n'
        '[[inertia]]\nname = "motor"\ninertia = "rig.motor_inertia"\n'
        '[[inertia]]\nname = "load"\ninertia = "rig.load_inertia"\n'
        '[[element]]\ntype = "shaft"\nname = "k"\nfrom = "motor"\nto = "load"\n'
        'stiffness = "rig.shaft_stiffness"\n'
    )
    (tmp_path / "rig.toml").write_text(
        '[meta]\nname = "rig"\nnetwork = "rig.network.toml"\n'
        '[rig]\nmotor_inertia = "0.2 kg m^2"\nload_inertia = "0.6 kg m^2"\n'
        'shaft_stiffness = "1e4 Nm/rad"\n'
    )
    from torsion.model.powertrain import Powertrain

    params = load_parameters(params_file=tmp_path / "rig.toml")
    train = Powertrain(params)
    result = train.modes(None, train.operating_point(0.0, torque=0.0))
    expected = math.sqrt(1e4 * (0.2 + 0.6) / (0.2 * 0.6)) / (2 * math.pi)
    assert result.frequencies_hz[1] == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize(
    ("element", "fragment"),
    [
        ({"type": "spring", "from": "A", "to": "B"}, "unknown type"),
        ({"type": "shaft", "from": "A", "to": "C", "stiffness": "1 Nm/rad"}, "unknown inertia 'C'"),
        ({"type": "shaft", "from": "A", "to": "B"}, "missing propert"),
        (
            {"type": "shaft", "from": "A", "to": "B", "stiffness": "1 Nm/rad", "colour": 1},
            "unknown propert",
        ),
        (
            {
                "type": "mesh",
                "from": "A",
                "to": "B",
                "stiffness": "1 N/m",
                "base_radius_from": "1 mm",
            },
            "exactly one of 'ratio' and 'base_radius_to'",
        ),
    ],
)
def test_bad_networks(element, fragment):
    data = {
        "inertia": [{"name": "A", "inertia": "1 kg m^2"}, {"name": "B", "inertia": "1 kg m^2"}],
        "element": [element],
    }
    with pytest.raises(NetworkError, match=fragment):
        Network.from_dict(data, "net.toml")


def test_disconnected_inertia_and_bad_literal():
    data = {
        "inertia": [
            {"name": "A", "inertia": "1 kg m^2"},
            {"name": "B", "inertia": "1 kg m^2"},
            {"name": "C", "inertia": "1 kg m^2"},
        ],
        "element": [{"type": "shaft", "from": "A", "to": "B", "stiffness": "1 Nm/rad"}],
    }
    with pytest.raises(NetworkError, match=r"\['C'\] are not connected"):
        Network.from_dict(data, "net.toml")
    data["element"].append(
        {"type": "shaft", "name": "bad", "from": "B", "to": "C", "stiffness": "5 kg"}
    )
    net = Network.from_dict(data, "net.toml")
    with pytest.raises(NetworkError, match="element bad, stiffness"):
        net.resolve(ParameterSet({}, {}, "t"))
