"""Nonlinear simulation speed: a 10 s full-load WOT run-up of the 16-DOF truck in 10th gear.

Target: issue 29 -- the kernel within 3x of a minimal numba RK4 of a 16-DOF spring-damper chain
**at the kernel's own step** (1/25600 s for the study's truck, 256 000 steps), measured in the
same run: the run-up and the floor are timed alternately, ``REPEATS`` times each, and the min of
each is compared (the machine is shared; interleaving and the min keep the load out of the
ratio). Before issue 29 the floor ran at 1/51200 s, twice the kernel's steps, which halved the
ratio. The kernel is the one the simulator runs, specialised to the truck's topology
(``model/specialised_kernel.py``; loaded from its cache, or generated and compiled, before the
timing). Also prints the RK4 steps per second, the ratio against ``scipy.integrate.solve_ivp``
(RK45) on the same model written as a plain Python right-hand side (the kernel's ``.py_func``),
measured over a short span and scaled, and the batch throughput on all cores. What each element
costs per step: ``benchmarks/kernel_costs.py``.

Run: python benchmarks/simulate.py
"""

from __future__ import annotations

import os
import time

import numpy as np
from numba import njit
from torsion.model import nonlinear_kernel as k
from torsion.model.linear import RPM
from torsion.model.nonlinear import Scenario, Simulator, simulate_batch
from torsion.model.params import ParameterSet


@njit(cache=True)
def _chain_rhs(y, dy, inv_j, k, c, n):
    for j in range(n):
        dy[j] = y[n + j]
        dy[n + j] = 0.0
    for i in range(n - 1):
        tq = k[i] * (y[i] - y[i + 1]) + c[i] * (y[n + i] - y[n + i + 1])
        dy[n + i] -= tq
        dy[n + i + 1] += tq
    for j in range(n):
        dy[n + j] *= inv_j[j]


@njit(cache=True)
def _chain_rk4(y0, h, steps, inv_j, k, c, decimate):
    """The floor: classical RK4 of an n-DOF linear chain, rows of speeds every decimate steps."""
    n = inv_j.shape[0]
    m = 2 * n
    y = y0.copy()
    k1, k2, k3, k4, tmp = np.empty(m), np.empty(m), np.empty(m), np.empty(m), np.empty(m)
    out = np.empty((steps // decimate + 1, n))
    r = 0
    for s in range(steps):
        if s % decimate == 0:
            for j in range(n):
                out[r, j] = y[n + j]
            r += 1
        _chain_rhs(y, k1, inv_j, k, c, n)
        for j in range(m):
            tmp[j] = y[j] + 0.5 * h * k1[j]
        _chain_rhs(tmp, k2, inv_j, k, c, n)
        for j in range(m):
            tmp[j] = y[j] + 0.5 * h * k2[j]
        _chain_rhs(tmp, k3, inv_j, k, c, n)
        for j in range(m):
            tmp[j] = y[j] + h * k3[j]
        _chain_rhs(tmp, k4, inv_j, k, c, n)
        for j in range(m):
            y[j] += h / 6.0 * (k1[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
    return y, out


REPEATS = 5


def floor_chain(duration_s: float, step_s: float):
    """A timer of the minimal 16-DOF RK4 chain over ``duration_s`` at ``step_s``: a function
    returning the (wall, CPU) time of one run (compiled or loaded here, outside the timing)."""
    n = 16
    rng = np.random.default_rng(0)
    inv_j = 1.0 / rng.uniform(0.05, 2.0, n)
    stiffness = rng.uniform(1e4, 1e6, n - 1)
    damping = 0.01 * np.sqrt(stiffness)
    y0 = np.zeros(2 * n)
    y0[n:] = 100.0
    y0[0] = 1e-3
    steps = round(duration_s / step_s)
    _chain_rk4(y0, step_s, 10, inv_j, stiffness, damping, 10)

    def run():
        t0, c0 = time.perf_counter(), time.process_time()
        _chain_rk4(y0, step_s, steps, inv_j, stiffness, damping, 10)
        return time.perf_counter() - t0, time.process_time() - c0

    return run


def main() -> None:
    params = ParameterSet.preset().with_load("full")
    t0 = time.perf_counter()
    sim = Simulator(params, 10)
    setup = time.perf_counter() - t0
    scenario = Scenario(kind="run_up", throttle=1.0, end_rpm=1e9, end_time_s=10.0)
    sim.run(Scenario(end_time_s=0.01))  # compile / load the cache
    floor = floor_chain(10.0, sim.step_s)
    walls, cpus, kernels, floor_walls, floor_cpus = [], [], [], [], []
    for _ in range(REPEATS):  # interleaved: the run-up, then the floor
        t0, c0 = time.perf_counter(), time.process_time()
        result = sim.run(scenario)
        cpus.append(time.process_time() - c0)
        walls.append(time.perf_counter() - t0)
        kernels.append(result.wall_time_s)
        fw, fc = floor()
        floor_walls.append(fw)
        floor_cpus.append(fc)
    wall, cpu, kernel = min(walls), min(cpus), min(kernels)
    floor_wall, floor_cpu = min(floor_walls), min(floor_cpus)
    steps = result.time_s[-1] / sim.step_s
    print(
        f"10 s run-up, 10th gear, full load, WOT: {wall:.3f} s wall, {cpu:.3f} s CPU (whole "
        f"Simulator.run: initial state, kernel, energy balance; the kernel alone {kernel:.3f} s "
        f"wall); step {sim.step_s:.3g} s, "
        f"{steps / wall / 1e3:.0f} k RK4 steps/s; set-up (network, engine tables) {setup:.2f} s; "
        f"energy residual {result.energy_balance['relative_residual']:.1e}"
    )
    print(
        f"floor (minimal numba RK4, 16-DOF chain, at the kernel's step 1/{1 / sim.step_s:.0f} s, "
        f"10 s, {round(10.0 / sim.step_s)} steps): {floor_wall:.3f} s wall, {floor_cpu:.3f} s CPU "
        f"(min of {REPEATS} interleaved runs); ratio: the kernel {kernel / floor_wall:.2f}x wall, "
        f"the whole run {wall / floor_wall:.2f}x wall, {cpu / floor_cpu:.2f}x CPU "
        f"(issue 29: the kernel <= 3x)"
    )

    # solve_ivp RK45 calling the right-hand side from Python (one compiled call per
    # evaluation, as a user of scipy would), over a short span, scaled to 10 s
    y0, _ = sim.initial_state(900 * RPM)
    n = len(sim.compiled.inertia)
    net = sim.compiled.kernel_net()
    out, work = np.zeros(3), np.zeros(n)
    calls = [0]

    def f(t, y):
        calls[0] += 1
        dy = np.zeros_like(y)
        k.rhs(
            t,
            y,
            dy,
            net,
            sim.tables.kernel_args,
            0.0,
            1.0,
            True,
            np.zeros(n),
            sim.charge_lag_s,
            out,
            work,
        )
        return dy

    from scipy.integrate import solve_ivp

    span = 0.02
    f(0.0, y0)  # compile (or load) the stand-alone right-hand side outside the timing
    calls[0] = 0
    t0 = time.perf_counter()
    solve_ivp(f, (0.0, span), y0, method="RK45", rtol=1e-6, atol=1e-8)
    python = (time.perf_counter() - t0) * 10.0 / span
    print(
        f"solve_ivp RK45, right-hand side called from Python: {python:.0f} s for 10 s (scaled from "
        f"{span} s, {calls[0]} calls); compiled RK4 is {python / wall:.0f}x faster"
    )

    workers = os.cpu_count() or 1
    cases = [(params, 10, Scenario(end_rpm=2000.0))] * (2 * workers)
    simulate_batch(cases[:workers], workers=workers)
    t0 = time.perf_counter()
    simulate_batch(cases, workers=workers)
    batch = time.perf_counter() - t0
    t0 = time.perf_counter()
    for p, g, s in cases[:2]:
        Simulator(p, g).run(s)
    serial = (time.perf_counter() - t0) * len(cases) / 2
    print(
        f"batch of {len(cases)} run-ups to 2000 rpm on {workers} processes: {batch:.2f} s "
        f"({len(cases) / batch:.2f} runs/s); serial {serial:.2f} s; ratio "
        f"{serial / batch:.2f}x"
    )


if __name__ == "__main__":
    main()
