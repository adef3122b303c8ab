"""What each element of the nonlinear kernel costs per right-hand side and per RK4 step (issue 29).

Each element type's compiled law (and the engine torque) is called alone in a compiled loop of
``CALLS`` evaluations on the study's truck (10th gear, full load), the state advancing by one
step of its own speeds at every call so that the angle-dependent branches (cardan joints, mesh
backlash and stiffness waves, engine tables) see the states of a run. The loop with no law in it
(the state's advance only) is measured in the same run and subtracted. Each figure is the min of
``REPEATS`` interleaved repeats. The whole kernel's step (``Simulator.run`` of a 10 s WOT run-up,
four right-hand sides per step plus the step's own work) is printed beside the sum.

Run: python benchmarks/kernel_costs.py
"""

from __future__ import annotations

import time

import numpy as np
from numba import njit
from torsion.model import nonlinear_kernel as kern  # noqa: F401  (compiles the laws)
from torsion.model.elements import clutch, damper, mesh, road, shaft, tyre
from torsion.model.engine import engine_torque
from torsion.model.linear import RPM
from torsion.model.nonlinear import Scenario, Simulator
from torsion.model.params import ParameterSet

CALLS = 200_000
REPEATS = 5


@njit(cache=True)
def _advance(y, n, h):
    for j in range(n):
        y[j] += h * y[n + j]


@njit(cache=True)
def _loop_none(y, dy, n, h, calls, net, eng, trig):
    acc = 0.0
    for _ in range(calls):
        _advance(y, n, h)
        acc += y[0]
    return acc


@njit(cache=True)
def _loop_shaft(y, dy, n, h, calls, net, eng, trig):
    acc = 0.0
    work = np.zeros(n)
    for _ in range(calls):
        _advance(y, n, h)
        acc += shaft.evaluate(y, n, net.shaft.idx, net.shaft.par, work, y, trig, 1)
    return acc + work[0]


@njit(cache=True)
def _loop_shaft_stage(y, dy, n, h, calls, net, eng, trig):
    """The cardans' sin and cos by angle addition from the step's start (stages 2-4); every
    fourth call also computes them at a new start (a quarter of that cost is subtracted)."""
    acc = 0.0
    work = np.zeros(n)
    base = y.copy()
    for i in range(calls):
        _advance(y, n, h)
        if i % 4 == 0:
            base[:] = y
            shaft.evaluate(y, n, net.shaft.idx, net.shaft.par, work, base, trig, 1)
        acc += shaft.evaluate(y, n, net.shaft.idx, net.shaft.par, work, base, trig, 2)
    return acc + work[0]


@njit(cache=True)
def _loop_mesh(y, dy, n, h, calls, net, eng, trig):
    acc = 0.0
    work = np.zeros(n)
    for _ in range(calls):
        _advance(y, n, h)
        acc += mesh.evaluate(y, n, net.mesh.idx, net.mesh.par, work)
    return acc + work[0]


@njit(cache=True)
def _loop_damper(y, dy, n, h, calls, net, eng, trig):
    acc = 0.0
    work = np.zeros(n)
    for _ in range(calls):
        _advance(y, n, h)
        a, b, c = damper.evaluate(y, n, net.damper.idx, net.damper.par, work)
        acc += a + b + c
    return acc + work[0]


@njit(cache=True)
def _loop_tyre(y, dy, n, h, calls, net, eng, trig):
    acc = 0.0
    work = np.zeros(n)
    for _ in range(calls):
        _advance(y, n, h)
        acc += tyre.evaluate(y, dy, n, net.tyre.idx, net.tyre.par, work)
    return acc + work[0]


@njit(cache=True)
def _loop_road(y, dy, n, h, calls, net, eng, trig):
    acc = 0.0
    work = np.zeros(n)
    for _ in range(calls):
        _advance(y, n, h)
        acc += road.evaluate(y, n, net.road_load.idx, net.road_load.par, work)
    return acc + work[0]


@njit(cache=True)
def _loop_clutch(y, dy, n, h, calls, net, eng, trig):
    acc = 0.0
    work = np.zeros(n)
    for _ in range(calls):
        _advance(y, n, h)
        a, b = clutch.evaluate(y, n, net.inertia, net.clutch.idx, net.clutch.par, work, 0.0)
        acc += a + b
    return acc + work[0]


@njit(cache=True)
def _loop_engine(y, dy, n, h, calls, net, eng, trig):
    acc = 0.0
    a = net.engine_idx[0]
    for _ in range(calls):
        _advance(y, n, h)
        front, rear = engine_torque(
            y[a],
            y[n + a],
            0.0,
            1.0,
            eng.angle_step,
            eng.speed_grid,
            eng.load_grid,
            eng.gas,
            eng.ring,
            eng.kinematics,
            eng.coefficients,
        )
        acc += front + rear
    return acc


LOOPS = {
    "none (the loop and the state's advance)": _loop_none,
    "shafts, cardans' sin/cos computed (1 of 4 stages)": _loop_shaft,
    "shafts, cardans' sin/cos by angle addition (3 of 4)": _loop_shaft_stage,
    "gear meshes": _loop_mesh,
    "torsional dampers": _loop_damper,
    "tyres": _loop_tyre,
    "road load": _loop_road,
    "clutch (stuck)": _loop_clutch,
    "engine torque (tables)": _loop_engine,
}


def kernel_step_ns(sim: Simulator) -> float:
    scenario = Scenario(kind="run_up", throttle=1.0, end_rpm=1e9, end_time_s=10.0)
    best = np.inf
    for _ in range(3):
        result = sim.run(scenario)
        best = min(best, result.wall_time_s)
    return best / (result.time_s[-1] / sim.step_s) * 1e9


def main() -> None:
    params = ParameterSet.preset().with_load("full")
    sim = Simulator(params, 10)
    sim.run(Scenario(end_time_s=0.01))
    y0, _ = sim.initial_state(1500 * RPM)
    net = sim.compiled.kernel_net()
    eng = sim.tables.kernel_args
    n = len(sim.compiled.inertia)
    h = sim.step_s
    counts = {g: getattr(net, g).idx.shape[0] for g in ("shaft", "mesh", "damper", "tyre")}
    counts["cardans"] = int(np.count_nonzero(net.shaft.par[:, shaft.CARDAN_ANGLE]))
    dy = np.zeros_like(y0)
    trig = np.zeros(2 * n)
    for fn in LOOPS.values():
        fn(y0.copy(), dy, n, h, 10, net, eng, trig)
    best = dict.fromkeys(LOOPS, np.inf)
    for _ in range(REPEATS):
        for name, fn in LOOPS.items():
            y = y0.copy()
            t0 = time.perf_counter()
            fn(y, dy, n, h, CALLS, net, eng, trig)
            best[name] = min(best[name], (time.perf_counter() - t0) / CALLS * 1e9)
    base = best.pop("none (the loop and the state's advance)")
    # the angle-addition loop also computes sin and cos once every four calls (its base state)
    computed = best["shafts, cardans' sin/cos computed (1 of 4 stages)"] - base
    best["shafts, cardans' sin/cos by angle addition (3 of 4)"] -= 0.25 * computed
    print(f"the study's truck, 10th gear, full load: {n} inertias, {counts}; step {h:.3g} s")
    print(f"per right-hand side, min of {REPEATS} interleaved repeats of {CALLS} calls")
    print("| element | ns per right-hand side | ns per RK4 step (4 right-hand sides) |")
    print("|---|---|---|")
    per_step = 0.0
    for name, ns in best.items():
        ns -= base
        if name.startswith("shafts, cardans' sin/cos computed"):
            step = ns
        elif name.startswith("shafts, cardans' sin/cos by"):
            step = 3 * ns
        else:
            step = 4 * ns
        per_step += step
        print(f"| {name} | {ns:.1f} | {step:.1f} |")
    whole = kernel_step_ns(sim)
    print(f"| sum of the laws | | {per_step:.0f} |")
    print(f"| the whole kernel (10 s WOT run-up, min of 3) | | {whole:.0f} |")
    rest = whole - per_step
    print(f"| the rest: stages, dense output, divergence check, clutch logic | | {rest:.0f} |")


if __name__ == "__main__":
    main()
