"""The element registry drives the network's validation, resolution, linearisation and packing
(issue 26, elements as components): a purpose-made element type, registered from this file
alone, is read, checked, resolved and linearised like a built-in one, and the built-in types'
schemas and kernel groups agree with the kernel's named tuple."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import numpy as np
import pytest
from torsion.model.compiled_network import KERNEL_GROUPS, KernelNetwork, compile_network
from torsion.model.elements import registry
from torsion.model.elements.base import ElementType, LinearSpring, Property, two_node_coupling
from torsion.model.errors import NetworkError, ParameterError

from tests.model.helpers import EMPTY, modes, network


def _bar_stiffness(values: dict, inertias: list[float], where: str) -> None:
    """A solid round bar in torsion: k = G (π d⁴/32) / L (Roark's Formulas for Stress and
    Strain, 7th ed., table 10.1, case 1)."""
    polar = math.pi * values["diameter"] ** 4 / 32.0
    values["stiffness"] = values["shear_modulus"] * polar / values["length"]


TORSION_BAR = ElementType(
    name="torsion_bar",
    summary="shear_modulus [Pa], diameter [m], length [m]",
    properties={
        "shear_modulus": Property("Pa", default=79.3e9),
        "diameter": Property("m", required=True),
        "length": Property("m", required=True),
    },
    derive=_bar_stiffness,
    linearize=lambda e, context: LinearSpring(two_node_coupling(e.nodes), e["stiffness"]),
    not_simulated="the nonlinear simulation has no torsion_bar",
)


@pytest.fixture
def torsion_bar():
    registry.register(TORSION_BAR)
    try:
        yield TORSION_BAR
    finally:
        registry.unregister(TORSION_BAR.name)


def _bar(**props) -> dict:
    return {"type": "torsion_bar", "name": "bar", "from": "A", "to": "B", **props}


def test_a_registered_type_is_read_resolved_and_linearised(torsion_bar):
    ja, jb = 0.5, 2.0
    net = network({"A": ja, "B": jb}, [_bar(diameter="40 mm", length="1.2 m")])
    resolved = net.resolve(EMPTY).element("bar")
    assert resolved["shear_modulus"] == 79.3e9  # the schema's default
    k = 79.3e9 * math.pi * 0.04**4 / 32.0 / 1.2
    assert resolved["stiffness"] == pytest.approx(k, rel=1e-12)
    # two inertias on one spring: ω² = k (J_a + J_b)/(J_a J_b)
    result = modes(net)
    expected_hz = math.sqrt(k * (ja + jb) / (ja * jb)) / (2.0 * math.pi)
    assert result.frequencies_hz[~result.rigid] == pytest.approx([expected_hz], rel=1e-10)
    with pytest.raises(ParameterError, match="'bar': the nonlinear simulation has no torsion_bar"):
        resolved_net = net.resolve(EMPTY)
        resolved_net.places["engine_front"] = 0
        compile_network(resolved_net, 1e-5)


def test_the_schema_of_a_registered_type_is_enforced(torsion_bar):
    with pytest.raises(
        NetworkError, match=r"element #1 \(bar\): missing propert\(ies\) \['length'\]"
    ):
        network({"A": 1.0, "B": 1.0}, [_bar(diameter="40 mm")])
    with pytest.raises(
        NetworkError, match=r"unknown propert\(ies\) \['stiffness'\] for a torsion_bar"
    ):
        network({"A": 1.0, "B": 1.0}, [_bar(diameter="40 mm", length="1 m", stiffness="1 Nm/rad")])
    with pytest.raises(NetworkError, match=r"length: .* expected a quantity in m"):
        network({"A": 1.0, "B": 1.0}, [_bar(diameter="40 mm", length=1.0)]).resolve(EMPTY)
    registry.unregister(torsion_bar.name)
    with pytest.raises(NetworkError, match="unknown type 'torsion_bar'; expected one of shaft"):
        network({"A": 1.0, "B": 1.0}, [_bar(diameter="40 mm", length="1 m")])


def test_a_type_is_registered_once():
    with pytest.raises(ValueError, match="'shaft' is registered twice"):
        registry.register(registry.ELEMENT_TYPES["shaft"])


def test_every_simulated_type_has_a_kernel_group_and_slots():
    simulated = {name for name, e in registry.ELEMENT_TYPES.items() if e.kernel_row is not None}
    assert (
        set(KERNEL_GROUPS)
        == simulated
        == {"shaft", "mesh", "damper", "tyre", "road_load", "clutch"}
    )
    assert set(KernelNetwork._fields) - simulated == {"inertia", "engine_idx", "inv_inertia"}
    for name in simulated:
        kind = registry.ELEMENT_TYPES[name]
        assert kind.width > 0 and kind.required, name


def test_reading_and_linearising_a_network_loads_no_numba():
    """The element modules hold their compiled laws, yet the light paths (a network read, the
    linear model: ``torsion modes``) import no numba; the simulation kernel compiles them."""
    code = """
import json, sys
from torsion.model.modal import modal_analysis
from torsion.model.powertrain import Powertrain
from torsion.model.params import ParameterSet
from torsion.model.elements import damper
train = Powertrain(ParameterSet.preset().with_load("full"))
modal_analysis(train.linear_model(10))
light = "numba" not in sys.modules
from torsion.model import nonlinear_kernel
print(json.dumps({"light": light, "compiled": hasattr(damper.spring, "signatures"),
                  "laws": type(damper.spring).__name__}))
"""
    out = subprocess.run(
        [sys.executable, "-c", code], check=True, capture_output=True, text=True, timeout=300
    )
    found = json.loads(out.stdout.strip().splitlines()[-1])
    assert found == {"light": True, "compiled": True, "laws": "CPUDispatcher"}


def test_a_compiled_law_called_from_python_before_the_kernel_is_compiled():
    """A law called before the kernel module is imported compiles the laws first and gives the
    same value as its Python function."""
    code = """
import json
import numpy as np
from torsion.model.elements import damper
values = dict(pre_stiffness=1e3, main_stiffness=2e4, stop_stiffness=1e6, drive_pre_angle=0.02,
              drive_stop_angle=0.12, coast_pre_angle=0.02, coast_stop_angle=0.08,
              pre_hysteresis=1.0, main_hysteresis=20.0, stop_hysteresis=50.0, smoothing=300.0,
              viscous_damping=0.0, hysteresis_speed_scale=0.1)
par = np.array([damper.pack(values)])
compiled = damper.spring(0.05, par, 0)
python = damper.spring.py_func(0.05, par, 0)
print(json.dumps({"compiled": list(compiled), "python": list(python)}))
"""
    out = subprocess.run(
        [sys.executable, "-c", code], check=True, capture_output=True, text=True, timeout=300
    )
    found = json.loads(out.stdout.strip().splitlines()[-1])
    np.testing.assert_allclose(found["compiled"], found["python"], rtol=1e-14)
    # main stage at 0.05 rad: k_pre φ + (k_main − k_pre)(φ − drive_pre), the smoothing offsets
    # ln 2/(2σ) of the drive and coast ramps cancelling
    assert found["python"][0] == pytest.approx(1e3 * 0.05 + 1.9e4 * 0.03, rel=1e-9)
