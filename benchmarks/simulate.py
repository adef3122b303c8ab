"""Nonlinear simulation speed: a 10 s full-load WOT run-up of the 16-DOF truck in 10th gear.

Target (issue 3): at most 2 s wall on a 2-core machine once compiled. Prints the wall time, the
RK4 steps per second, the batch throughput on all cores, and the ratio against
``scipy.integrate.solve_ivp`` (RK45) on the same model written as a plain Python right-hand side
(the kernel's ``.py_func``), measured in the same run over a short span and scaled.

Run: python benchmarks/simulate.py
"""

from __future__ import annotations

import os
import time

import numpy as np
from torsion.model import nonlinear_kernel as k
from torsion.model.linear import RPM
from torsion.model.nonlinear import Scenario, Simulator, simulate_batch
from torsion.model.params import ParameterSet


def main() -> None:
    params = ParameterSet.preset().with_load("full")
    t0 = time.perf_counter()
    sim = Simulator(params, 10)
    setup = time.perf_counter() - t0
    scenario = Scenario(kind="run_up", throttle=1.0, end_rpm=1e9, end_time_s=10.0)
    sim.run(Scenario(end_time_s=0.01))  # compile / load the cache
    walls = []
    for _ in range(3):
        result = sim.run(scenario)
        walls.append(result.wall_time_s)
    wall = min(walls)
    steps = result.time_s[-1] / sim.step_s
    print(
        f"10 s run-up, 10th gear, full load, WOT: {wall:.2f} s wall (target <= 2 s), "
        f"step {sim.step_s:.3g} s, {steps / wall / 1e3:.0f} k RK4 steps/s; set-up "
        f"(network, engine tables) {setup:.2f} s; energy residual "
        f"{result.energy_balance['relative_residual']:.1e}"
    )

    # solve_ivp RK45 on the plain-Python right-hand side, over a short span, scaled to 10 s
    y0, _ = sim.initial_state(900 * RPM)
    n = len(sim.compiled.inertia)
    args = sim.compiled.kernel_args()
    out, work = np.zeros(3), np.zeros(n)
    calls = [0]

    def f(t, y):
        calls[0] += 1
        dy = np.zeros_like(y)
        k.rhs.py_func(
            t,
            y,
            dy,
            *args,
            0.0,
            1.0,
            True,
            np.zeros(n),
            sim.charge_lag_s,
            *sim.tables.kernel_args,
            out,
            work,
        )
        return dy

    from scipy.integrate import solve_ivp

    span = 0.02
    t0 = time.perf_counter()
    solve_ivp(f, (0.0, span), y0, method="RK45", rtol=1e-6, atol=1e-8)
    python = (time.perf_counter() - t0) * 10.0 / span
    print(
        f"solve_ivp RK45, plain Python right-hand side: {python:.0f} s for 10 s (scaled from "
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
