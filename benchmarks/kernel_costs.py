"""What each element of the nonlinear kernel costs per right-hand side and per RK4 step (issue 29).

Each element type's compiled law (and the engine torque) is called alone in a compiled loop of
``CALLS`` evaluations on the study's truck (10th gear, full load), the state advancing by one
step of its own speeds at every call so that the angle-dependent branches (cardan joints, mesh
backlash and stiffness waves, engine tables) see the states of a run. The loop with no law in it
(the state's advance only) is measured in the same run and subtracted. Each figure is the min of
``REPEATS`` interleaved repeats. The whole kernel's step (``Simulator.run`` of a 10 s WOT run-up,
four right-hand sides per step plus the step's own work) is printed beside the sum.

Second table, the costs inside the kernel: the same 10 s run-up's integrator (CPU time) with one
element type switched off by its data -- the cardan joints straightened (angle 0), the meshes'
stiffness wave and backlash removed (a linear spring each), the damper's row removed, the engine
off -- against the whole, and the skeleton with all of them and the tyres, road load and clutch
off; the floor of ``benchmarks/simulate.py`` (a minimal 16-DOF RK4 chain at the same step)
interleaved with them. Each figure is the min of ``REPEATS`` interleaved runs. The second table
times the kernel the simulator runs, the one specialised to the network's topology
(:mod:`torsion.model.specialised_kernel`; the variants without the cardan joints or the damper
are other topologies, each generated and compiled once, before its timing), or with
``--generic`` the generic kernel (``model/nonlinear_kernel.py``).

Run: python benchmarks/kernel_costs.py [--generic]
"""

from __future__ import annotations

import os
import sys
import time
from pathlib import Path

import numpy as np
from numba import njit
from torsion.model import nonlinear_kernel as kern
from torsion.model import specialised_kernel
from torsion.model.elements import clutch, damper, mesh, road, shaft, tyre
from torsion.model.engine import engine_torque
from torsion.model.linear import RPM
from torsion.model.nonlinear import Scenario, Simulator
from torsion.model.params import ParameterSet

sys.path.insert(0, str(Path(__file__).resolve().parent))
from simulate import floor_chain

SPECIALISED = "--generic" not in sys.argv
CALLS = 200_000
REPEATS = 5


@njit(cache=True)
def _advance(y, n, h):
    for j in range(n):
        y[j] += h * y[n + j]


@njit(cache=True)
def _loop_none(y, dy, n, h, calls, net, eng):
    acc = 0.0
    for _ in range(calls):
        _advance(y, n, h)
        acc += y[0]
    return acc


@njit(cache=True)
def _loop_shaft(y, dy, n, h, calls, net, eng):
    acc = 0.0
    work = np.zeros(n)
    for _ in range(calls):
        _advance(y, n, h)
        acc += shaft.evaluate(y, n, net.shaft.idx, net.shaft.par, work)
    return acc + work[0]


@njit(cache=True)
def _loop_mesh(y, dy, n, h, calls, net, eng):
    acc = 0.0
    work = np.zeros(n)
    for _ in range(calls):
        _advance(y, n, h)
        acc += mesh.evaluate(y, n, net.mesh.idx, net.mesh.par, work)
    return acc + work[0]


@njit(cache=True)
def _loop_damper(y, dy, n, h, calls, net, eng):
    acc = 0.0
    work = np.zeros(n)
    for _ in range(calls):
        _advance(y, n, h)
        a, b, c = damper.evaluate(y, n, net.damper.idx, net.damper.par, work)
        acc += a + b + c
    return acc + work[0]


@njit(cache=True)
def _loop_tyre(y, dy, n, h, calls, net, eng):
    acc = 0.0
    work = np.zeros(n)
    for _ in range(calls):
        _advance(y, n, h)
        acc += tyre.evaluate(y, dy, n, net.tyre.idx, net.tyre.par, work)
    return acc + work[0]


@njit(cache=True)
def _loop_road(y, dy, n, h, calls, net, eng):
    acc = 0.0
    work = np.zeros(n)
    for _ in range(calls):
        _advance(y, n, h)
        acc += road.evaluate(y, n, net.road_load.idx, net.road_load.par, work)
    return acc + work[0]


@njit(cache=True)
def _loop_clutch(y, dy, n, h, calls, net, eng):
    acc = 0.0
    work = np.zeros(n)
    for _ in range(calls):
        _advance(y, n, h)
        a, b = clutch.evaluate(y, n, net.inertia, net.clutch.idx, net.clutch.par, work, 0.0)
        acc += a + b
    return acc + work[0]


@njit(cache=True)
def _loop_engine(y, dy, n, h, calls, net, eng):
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
            eng.cells,
            eng.cell_kinematics,
            eng.coefficients,
            eng.speed_inv_step,
        )
        acc += front + rear
    return acc


LOOPS = {
    "none (the loop and the state's advance)": _loop_none,
    "shafts (2 with cardan joints, tabulated)": _loop_shaft,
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


def _empty(rows):
    return type(rows)(
        np.zeros((0, *rows.idx.shape[1:]), np.int64), np.zeros((0, rows.par.shape[1]))
    )


def _switched_off(net, off: tuple[str, ...]):
    """The kernel's ``net`` with the element types in ``off`` switched off by their data."""
    if "cardans" in off:
        par = net.shaft.par.copy()
        par[:, shaft.CARDAN_ANGLE] = 0.0
        net = net._replace(shaft=type(net.shaft)(net.shaft.idx, par))
    if "meshes" in off:
        par = net.mesh.par.copy()
        par[:, mesh.EXTRA_PAIR] = 0.0
        par[:, mesh.HALF_BACKLASH] = 0.0
        net = net._replace(mesh=type(net.mesh)(net.mesh.idx, par))
    for kind, group in (("damper", "damper"), ("tyres", "tyre"), ("road", "road_load")):
        if kind in off:
            net = net._replace(**{group: _empty(getattr(net, group))})
    if "clutch" in off:
        net = net._replace(clutch=_empty(net.clutch))
    return net


VARIANTS = {
    "the whole kernel": (),
    "without the cardan joints' lead": ("cardans",),
    "without the meshes' wave and backlash": ("meshes",),
    "without the damper": ("damper",),
    "without the engine torque": ("engine",),
    "skeleton: linear shafts and meshes, tyres, road, clutch, integrator": (
        "cardans", "meshes", "damper", "engine",
    ),
    "skeleton without tyres, road load, clutch": (
        "cardans", "meshes", "damper", "engine", "tyres", "road", "clutch",
    ),
}  # fmt: skip


def in_kernel(sim: Simulator) -> None:
    """The second table: CPU ns per RK4 step of the run-up's kernel, element types switched off."""
    scenario = Scenario(kind="run_up", throttle=1.0, end_rpm=1e9, end_time_s=10.0)
    steps = round(10.0 / sim.step_s)
    floor = floor_chain(10.0, sim.step_s)

    def run(off):
        r = sim._prepare(scenario, 5120.0, (), 51200.0, 2.0)
        settings = list(r.settings)
        settings[1] = _switched_off(settings[1], off)
        settings[7] = "engine" not in off  # engine_on
        integrate = specialised_kernel.integrator(settings[1]) if SPECIALISED else kern.integrate
        integrate(r.y, r.carry, r.ints, r.scratch, *settings[:-2], 0.0, settings[-1])  # compile
        r = sim._prepare(scenario, 5120.0, (), 51200.0, 2.0)
        c0 = time.process_time()
        while True:
            integrate(r.y, r.carry, r.ints, r.scratch, *settings)
            if r.ints[kern.STATUS] != kern.RUNNING:
                return time.process_time() - c0

    best = dict.fromkeys(VARIANTS, np.inf)
    floor_best = np.inf
    for _ in range(REPEATS):
        for name, off in VARIANTS.items():
            best[name] = min(best[name], run(off))
        floor_best = min(floor_best, floor()[1])
    whole = best["the whole kernel"] / steps * 1e9
    which = "the specialised kernel" if SPECIALISED else "the generic kernel"
    print(f"\ninside {which}: CPU ns per RK4 step, min of {REPEATS} interleaved 10 s run-ups")
    print("| kernel | ns per step | the element's share (whole − without) |")
    print("|---|---|---|")
    for name, value in best.items():
        ns = value / steps * 1e9
        share = (
            ""
            if name.startswith(("the whole", "skeleton"))
            else f"{whole - ns:.0f} ns, {(whole - ns) / whole:.0%}"
        )
        print(f"| {name} | {ns:.0f} | {share} |")
    floor_ns = floor_best / steps * 1e9
    print(f"| the floor: minimal 16-DOF RK4 chain, same step | {floor_ns:.0f} | |")
    print(f"ratio whole/floor (CPU): {whole / floor_ns:.2f}; load average {os.getloadavg()[0]:.1f}")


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
    for fn in LOOPS.values():
        fn(y0.copy(), dy, n, h, 10, net, eng)
    best = dict.fromkeys(LOOPS, np.inf)
    for _ in range(REPEATS):
        for name, fn in LOOPS.items():
            y = y0.copy()
            t0 = time.perf_counter()
            fn(y, dy, n, h, CALLS, net, eng)
            best[name] = min(best[name], (time.perf_counter() - t0) / CALLS * 1e9)
    base = best.pop("none (the loop and the state's advance)")
    print(f"the study's truck, 10th gear, full load: {n} inertias, {counts}; step {h:.3g} s")
    print(f"per right-hand side, min of {REPEATS} interleaved repeats of {CALLS} calls")
    print("| element | ns per right-hand side | ns per RK4 step (4 right-hand sides) |")
    print("|---|---|---|")
    per_step = 0.0
    for name, ns in best.items():
        ns -= base
        step = 4 * ns
        per_step += step
        print(f"| {name} | {ns:.1f} | {step:.1f} |")
    whole = kernel_step_ns(sim)
    print(f"| sum of the laws | | {per_step:.0f} |")
    print(f"| the whole kernel (10 s WOT run-up, min of 3) | | {whole:.0f} |")
    rest = whole - per_step
    print(f"| the rest: stages, dense output, divergence check, clutch logic | | {rest:.0f} |")
    in_kernel(sim)


if __name__ == "__main__":
    main()
