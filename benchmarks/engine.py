"""Cost of one compiled engine-torque evaluation, against the NumPy reference, in the same run.

Run: ``python benchmarks/engine.py`` from the repository root. Prints the table build time, the
cost of one :func:`model.engine.engine_torque` call measured over many calls inside an njit loop
(as a right-hand side would call it), and the NumPy reference's cost per point, called point by
point and vectorised over many points.
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np
from numba import njit

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from torsion.model import engine as eng

RPM = math.pi / 30.0


@njit(cache=True)
def _torque_loop(
    calls, angle_step, speed_grid, load_grid, cells, cell_kinematics, coefficients, inv_step
):
    """Sweep the crank angle and speed as a run-up would; return a checksum (keeps the work)."""
    total = 0.0
    theta = 0.0
    omega = 90.0
    for i in range(calls):
        theta += 0.0204  # about one RK4 step at 1000 rpm and h = 1/51 200 s
        omega = 70.0 + (i % 1000) * 0.13
        front, rear = eng.engine_torque(
            theta,
            omega,
            10.0,
            1.0,
            angle_step,
            speed_grid,
            load_grid,
            cells,
            cell_kinematics,
            coefficients,
            inv_step,
        )
        total += front + rear
    return total


def _best(func, repeats=5):
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        func()
        times.append(time.perf_counter() - start)
    return min(times)


def main():
    engine = eng.EngineParameters()
    start = time.perf_counter()
    tables = eng.build_engine_tables(engine)
    build_s = time.perf_counter() - start
    size_mb = (tables.gas.nbytes + tables.ring.nbytes + tables.kinematics.nbytes) / 1e6
    print(
        f"build_engine_tables: {build_s * 1e3:.0f} ms, tables {size_mb:.1f} MB "
        f"({tables.gas.shape[3]} angles x {tables.speed_grid.size} speeds x "
        f"{tables.load_grid.size} loads x 2 sections)"
    )

    args = tables.kernel_args
    start = time.perf_counter()
    _torque_loop(10, *args)
    print(f"first call (compile or cache load): {time.perf_counter() - start:.2f} s")

    calls = 2_000_000
    kernel_s = _best(lambda: _torque_loop(calls, *args)) / calls
    print(
        f"engine_torque (njit, inside an njit loop): {kernel_s * 1e6:.4f} us per call "
        f"({calls} calls, best of 5)"
    )

    rng = np.random.default_rng(0)
    n_points = 300
    theta = rng.uniform(0, 4 * math.pi, n_points)
    omega = rng.uniform(70, 210, n_points)
    points = list(zip(theta, omega, strict=True))

    def reference_point_by_point():
        for t, w in points:
            eng.engine_torque_reference(t, w, 10.0, 1.0, engine)

    point_s = _best(reference_point_by_point, repeats=3) / n_points
    n_vector = 20_000
    theta_v = rng.uniform(0, 4 * math.pi, n_vector)
    omega_v = rng.uniform(70, 210, n_vector)
    vector_s = (
        _best(lambda: eng.engine_torque_reference(theta_v, omega_v, 10.0, 1.0, engine), repeats=3)
        / n_vector
    )
    print(
        f"NumPy reference, one point per call: {point_s * 1e6:.1f} us per point "
        f"-> compiled kernel {point_s / kernel_s:,.0f}x faster"
    )
    print(
        f"NumPy reference, vectorised over {n_vector} points: {vector_s * 1e6:.2f} us per "
        f"point -> compiled kernel {vector_s / kernel_s:,.0f}x faster"
    )


if __name__ == "__main__":
    main()
