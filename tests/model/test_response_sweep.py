"""The forced-response sweep solved in batches equals the point-by-point linear model.

The second method is the definition itself: at every engine speed, :func:`linearize` at that
operating point and :func:`receptance` at each order's frequency (what ``order_response`` did
before it was vectorised). Checked across gears, loads, part throttle, and a clutch whose
capacity the full-load torque exceeds over part of the sweep (two constraint groups).
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from torsion.model.linear import RPM, damper_operating_twist, damper_operating_twists
from torsion.model.modal import receptance
from torsion.model.params import load_parameters
from torsion.model.powertrain import Powertrain
from torsion.model.response import engine_excitation, order_response


def point_by_point(train, gear, orders, rpm, throttle):
    excite = engine_excitation(train, throttle)
    net = train.resolved(gear)
    out = {o: np.zeros((len(rpm), len(net.inertias))) for o in orders}
    for n, r in enumerate(rpm):
        model = train.linear_model(gear, train.operating_point(r * RPM, throttle))
        for o in orders:
            omega = o * r * RPM
            x = receptance(model, np.array([omega / (2 * math.pi)]), excite(r * RPM, o))[0]
            out[o][n] = np.abs(x) * omega / RPM
    return out


@pytest.mark.parametrize(
    ("gear", "load", "throttle", "capacity"),
    [(10, "full", 1.0, None), (3, "empty", 0.6, None), (14, "full", 1.0, 1500.0)],
)
def test_batched_sweep_equals_point_by_point(gear, load, throttle, capacity):
    params = load_parameters().with_load(load)
    if capacity is not None:  # the clutch slips where full-load torque exceeds it
        params = params.with_values({"clutch.static_capacity": f"{capacity} Nm"}, "test")
    train = Powertrain(params)
    rpm = np.arange(700.0, 1800.0 + 1e-9, 25.0)
    orders = (3.0, 6.0)
    if capacity is not None:
        torques = [train.operating_point(r * RPM, throttle).torque for r in rpm]
        assert min(torques) < capacity < max(torques)  # both clutch states occur
    result = order_response(train, gear, orders, rpm, throttle)
    reference = point_by_point(train, gear, orders, rpm, throttle)
    for o in orders:
        np.testing.assert_allclose(result.speed_amplitude_rpm[o], reference[o], rtol=1e-9)


def test_vectorised_damper_twist_matches_brentq():
    params = load_parameters()
    damper = next(e for e in Powertrain(params).resolved(10).elements if e.type == "damper")
    torques = np.array([-1500.0, -10.0, 0.0, 3.0, 250.0, 1200.0, 2600.0, 9000.0])
    twists = damper_operating_twists(damper, torques)
    scalar = np.array([damper_operating_twist(damper, t) for t in torques])
    np.testing.assert_allclose(twists, scalar, rtol=0, atol=1e-11)
