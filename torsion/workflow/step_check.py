"""Convergence check of the simulation step by step halving, against what is tracked.

The default RK4 step (:func:`torsion.model.nonlinear.default_step`) is chosen for accuracy, not
stability. This module is the test that justifies it, and the tool to choose a step for another
driveline: the same run at the step h and at h/2, both tracked like a measurement (Vold-Kalman
order cuts at the gearbox input), compared on

- the peak amplitude and the critical speed of the engine orders (3, 6 and 9 by default),
- the peak of the gear-mesh order (the teeth of the first mesh, an order of its input shaft),
- the clutch: the share of the run it slips and the number of slip events.

It composes the model (simulation) and ingest (tracking), so it lives in the workflow layer.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

PLACE = "gearbox_input"


@dataclass
class StepCheck:
    """The figures at the step and at half of it, and their relative differences."""

    step_s: float
    figures: dict[str, float]  # name -> value at step_s
    half_step_figures: dict[str, float]  # name -> value at step_s / 2
    differences: dict[str, float] = field(default_factory=dict)  # name -> |a/b - 1|

    def worst(self) -> tuple[str, float]:
        name = max(self.differences, key=self.differences.get)
        return name, self.differences[name]

    def converged(self, tolerance: float = 0.005) -> bool:
        return all(d <= tolerance for d in self.differences.values())


def _figures(result, orders, mesh_order) -> dict[str, float]:
    from torsion.ingest.tracking import track_speeds

    speeds = result.place_speeds()
    figures: dict[str, float] = {}
    tracked = track_speeds(result.time_s, speeds, orders=tuple(orders), method="vkf")
    for order in orders:
        resonance = tracked.order(PLACE, order).resonance
        figures[f"order {order:g} peak"] = resonance.peak_amplitude_rpm
        figures[f"order {order:g} critical speed"] = resonance.critical_rpm
    if mesh_order:
        mesh = track_speeds(result.time_s, speeds, orders=(mesh_order,), method="vkf")
        figures[f"mesh order {mesh_order:g} peak"] = mesh.order(
            PLACE, mesh_order
        ).resonance.peak_amplitude_rpm
    stuck = np.asarray(result.clutch_stuck, dtype=bool)
    figures["clutch slipping share"] = float(np.mean(~stuck)) if len(stuck) else 0.0
    figures["clutch slip events"] = float(np.count_nonzero(stuck[:-1] & ~stuck[1:]))
    return figures


def _difference(a: float, b: float) -> float:
    if a == b:
        return 0.0
    return abs(a - b) / max(abs(b), 1e-12)


def mesh_order_of(sim) -> float | None:
    """Teeth of the first mesh: its order of the engine speed at the gearbox input."""
    for e in sim.net.elements_of("mesh"):
        teeth = e.values.get("teeth_from", 0.0)
        if teeth:
            return float(teeth)
    return None


def step_convergence(
    params,
    gear: int | None,
    scenario=None,
    step_s: float | None = None,
    orders=(3, 6, 9),
    rate_hz: float = 5120.0,
) -> StepCheck:
    """Run ``scenario`` (default: a WOT run-up) at ``step_s`` (default: the model's default
    step) and at half of it; compare what tracking sees (see the module docstring)."""
    from torsion.model.nonlinear import Scenario, Simulator

    scenario = scenario or Scenario(kind="run_up", throttle=1.0)
    sim = Simulator(params, gear, step_s)
    half = Simulator(params, gear, 0.5 * sim.step_s)
    runs = [s.run(scenario, rate_hz=rate_hz) for s in (sim, half)]
    mesh_order = mesh_order_of(sim)
    top_rpm = max(float(np.max(r.place("flywheel"))) for r in runs)
    if mesh_order and mesh_order * top_rpm / 60.0 >= 0.45 * rate_hz:
        mesh_order = None  # too close to the outputs' Nyquist frequency to be tracked
    a, b = (_figures(r, orders, mesh_order) for r in runs)
    check = StepCheck(sim.step_s, a, b)
    for name in a:
        if name == "clutch slip events":
            check.differences[name] = float(abs(a[name] - b[name]) > 1)  # one event of slack
        elif name == "clutch slipping share":
            check.differences[name] = abs(a[name] - b[name])  # a share of the run
        else:
            check.differences[name] = _difference(a[name], b[name])
    return check


def choose_step(
    params, gear: int | None, scenario=None, tolerance: float = 0.005, max_halvings: int = 4
) -> tuple[float, StepCheck]:
    """The largest step, from the default down by halving, whose tracked figures agree with a
    half-step run within ``tolerance``; returns (step, its check). Raises when none does."""
    from torsion.model.nonlinear import Simulator

    step = Simulator(params, gear).step_s
    for _ in range(max_halvings + 1):
        check = step_convergence(params, gear, scenario, step)
        if check.converged(tolerance):
            return step, check
        step *= 0.5
    name, worst = check.worst()
    raise ValueError(
        f"no converged step down to {step:.3g} s: {name} still differs by {worst:.2%} from the "
        f"half-step run (tolerance {tolerance:.2%})"
    )
