"""Steady-state forced response to engine orders against engine speed.

At each engine speed the model is linearized at that operating point (mean torque from the
throttle and the full-load curve, tyre damping from the vehicle speed) and driven at each order's
frequency ω = order × Ω by the engine's order torques on the crank sections. The response is the
speed fluctuation amplitude of every inertia in its own shaft (peak, rpm) — where a slow run-up
will resonate and how strongly (the sweep is slow enough for steady state: reconstruction 5,
more than 15 cycles in the half-power band at 42 Hz).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from .linear import RPM, linearize_sweep
from .powertrain import Powertrain

# (engine speed rad/s, order) -> {place or inertia name: complex torque amplitude N m (peak)}
Excitation = Callable[[float, float], dict[str, complex]]


@dataclass
class OrderResponse:
    gear: int | None
    load_kg: float
    throttle: float
    rpm: np.ndarray
    orders: list[float]
    inertia_names: list[str]
    places: dict[str, str]
    speed_amplitude_rpm: dict[float, np.ndarray]  # order -> (n_rpm, n_inertias)
    damper_twist_deg: dict[float, np.ndarray]  # order -> (n_rpm,)
    peaks: list[dict[str, Any]] = field(default_factory=list)

    def amplitude(self, order: float, place: str) -> np.ndarray:
        name = self.places.get(place, place)
        return self.speed_amplitude_rpm[order][:, self.inertia_names.index(name)]

    def to_dict(self) -> dict[str, Any]:
        return {
            "gear": self.gear,
            "load_kg": self.load_kg,
            "throttle": self.throttle,
            "rpm": self.rpm.tolist(),
            "amplitude": "peak",
            "orders": {
                f"{o:g}": {
                    "speed_amplitude_rpm": {
                        place: self.amplitude(o, place).tolist() for place in self.places
                    },
                    "damper_twist_deg": self.damper_twist_deg[o].tolist(),
                }
                for o in self.orders
            },
            "peaks": self.peaks,
        }


def peak_of(rpm: np.ndarray, amplitude: np.ndarray) -> tuple[float, float]:
    """(rpm, amplitude) of the maximum, refined by a parabola through the top three points."""
    i = int(np.argmax(amplitude))
    if 0 < i < len(rpm) - 1:
        y0, y1, y2 = amplitude[i - 1 : i + 2]
        denom = y0 - 2 * y1 + y2
        if denom < 0:
            t = 0.5 * (y0 - y2) / denom
            h = rpm[i + 1] - rpm[i]
            return float(rpm[i] + t * h), float(y1 - 0.25 * (y0 - y2) * t)
    return float(rpm[i]), float(amplitude[i])


def engine_excitation(train: Powertrain, throttle: float) -> Excitation:
    """Order torques of the engine model (gas and inertia torque) on the two crank sections."""
    from .engine import EngineParameters, engine_order_torques

    engine = EngineParameters.from_params(train.params)

    def excite(speed: float, order: float) -> dict[str, complex]:
        front, rear = engine_order_torques(speed, throttle, engine, orders=(order,))[order]
        return {"engine_front": complex(front), "engine_rear": complex(rear)}

    return excite


def order_response(
    train: Powertrain,
    gear: int | None,
    orders=(3.0, 6.0, 9.0),
    rpm: np.ndarray | None = None,
    throttle: float = 1.0,
    excitation: Excitation | None = None,
) -> OrderResponse:
    rpm = np.arange(600.0, 2200.0 + 1e-9, 5.0) if rpm is None else np.asarray(rpm, dtype=float)
    excitation = excitation or engine_excitation(train, throttle)
    net = train.resolved(gear)
    damper = next((e for e in net.elements if e.type == "damper"), None)
    speeds = {o: np.zeros((len(rpm), len(net.inertias))) for o in orders}
    twist = {o: np.full(len(rpm), np.nan) for o in orders}
    # the linear models of every speed at once (grouped by clutch state), solved in batches:
    # the same as linearize + receptance point by point (tests/model/test_response_sweep.py)
    engine_speeds = rpm * RPM
    torques = throttle * np.asarray(train.full_load_torque(engine_speeds), dtype=float)
    for group in linearize_sweep(net, engine_speeds, torques):
        pts = group.points
        for o in orders:
            omega = o * engine_speeds[pts]
            forcing = np.zeros((len(pts), len(net.inertias)), dtype=complex)
            for row, n in enumerate(pts):
                for name, amplitude in excitation(engine_speeds[n], o).items():
                    forcing[row, net.index(name)] += amplitude
            z = group.dynamic_stiffness(omega)
            q = np.linalg.solve(z, (forcing @ group.transform)[..., None])[..., 0]
            x = q @ group.transform.T
            speeds[o][pts] = np.abs(x) * (omega / RPM)[:, None]
            if damper is not None:
                a, b = damper.nodes[0], damper.nodes[1]
                twist[o][pts] = np.degrees(np.abs(x[:, a] - x[:, b]))
    places = {p: net.inertias[i].name for p, i in net.places.items()}
    result = OrderResponse(
        gear,
        train.vehicle_mass(),
        throttle,
        rpm,
        [float(o) for o in orders],
        net.inertia_names,
        places,
        speeds,
        twist,
    )
    for o in orders:
        for place in places:
            at, amp = peak_of(rpm, result.amplitude(o, place))
            result.peaks.append(
                {
                    "order": float(o),
                    "place": place,
                    "inertia": places[place],
                    "critical_rpm": at,
                    # the largest amplitude at an end of the speed range: no resonance inside it
                    "at_edge": bool(at in (float(rpm[0]), float(rpm[-1]))),
                    "frequency_hz": o * at / 60.0,
                    "peak_amplitude_rpm": amp,
                }
            )
    return result
