"""Modal-analysis speed: one 15-DOF solve, and a sweep over 16 gears x 2 loads.

Targets (issue 2): a modal solve of the 15-DOF truck in under 1 ms; the 16 x 2 sweep in under
0.1 s. The baseline, measured in the same run, is the state-space eigenproblem a general tool
solves (openTorsion-style: a 30 x 30 non-symmetric eig returning every mode twice, then sorted),
with the same energy post-processing.

When ``opentorsion`` is importable (it is not a dependency: ``pip install opentorsion`` into a
development venv), one solve is also compared with openTorsion's
``Assembly.undamped_modal_analysis`` on the same model (our reduced M and K handed to an openTorsion
assembly; its solve computes eigenvalues and vectors only, no energies, damping or kinds); target
(issue 16): no slower than it. Otherwise that line says why it is skipped.

Run: python benchmarks/modal.py
"""

from __future__ import annotations

import math
import time

import numpy as np
from torsion.model.linear import RPM, linearize
from torsion.model.modal import modal_analysis
from torsion.model.params import ParameterSet
from torsion.model.powertrain import Powertrain, gear_sweep


def best_of(fn, repeat: int = 7, number: int = 200) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        for _ in range(number):
            fn()
        times.append((time.perf_counter() - t0) / number)
    return min(times)


def state_space_baseline(model):
    m, k = model.mass, model.stiffness
    n = len(m)
    a = np.block([[np.zeros((n, n)), np.eye(n)], [-np.linalg.solve(m, k), np.zeros((n, n))]])
    lam, vec = np.linalg.eig(a)
    order = np.argsort(np.abs(lam.imag))
    lam, vec = lam[order][::2], vec[:n, order][:, ::2]  # drop the conjugate twins
    full = model.transform @ vec.real
    b = model.coupling_matrix()
    kk = np.array([s.stiffness for s in model.springs])
    strain = 0.5 * kk[:, None] * (b @ full) ** 2
    return np.abs(lam.imag) / (2 * math.pi), strain / np.maximum(strain.sum(axis=0), 1e-300)


def opentorsion_line(model, solve: float) -> None:
    try:
        import opentorsion as ot
    except ImportError:
        print(
            "openTorsion comparison skipped: opentorsion is not installed (pip install opentorsion)"
        )
        return
    n = len(model.mass)
    # an openTorsion assembly of the right size, then our reduced matrices: the same model
    shafts = [ot.Shaft(i, i + 1, k=1.0, I=0.0) for i in range(n - 1)]
    disks = [ot.Disk(i, I=1.0) for i in range(n)]
    assembly = ot.Assembly(shafts, disk_elements=disks)
    assembly.M = np.array(model.mass, dtype=float)
    assembly.K = np.array(model.stiffness, dtype=float)
    lam, _ = assembly.undamped_modal_analysis()
    theirs = np.sort(np.sqrt(np.abs(lam.real))) / (2 * math.pi)
    ours = np.sort(modal_analysis(model).frequencies_hz)
    flexible = ours > 1e-6
    agree = np.max(np.abs(theirs[flexible] / ours[flexible] - 1))
    other = best_of(assembly.undamped_modal_analysis)
    print(
        f"openTorsion undamped_modal_analysis on the same M, K: {other * 1e3:.3f} ms; ours "
        f"{solve * 1e3:.3f} ms: {other / solve:.2f}x (target >= 1); frequencies agree to "
        f"{agree:.1e}"
    )


def main() -> None:
    params = ParameterSet.preset()
    train = Powertrain(params)
    op = train.operating_point(1000 * RPM)
    net = train.resolved(10)
    model = linearize(net, op)
    modal_analysis(model)

    solve = best_of(lambda: modal_analysis(model))
    full = best_of(lambda: modal_analysis(linearize(net, op)), number=100)
    baseline = best_of(lambda: state_space_baseline(model))
    print(
        f"modal solve, 15-DOF truck (eigen + energy + damping + kinds): {solve * 1e3:.3f} ms "
        f"(target < 1 ms); baseline state-space eig: {baseline * 1e3:.3f} ms; "
        f"ratio {baseline / solve:.1f}x"
    )
    print(f"linearize + modal solve: {full * 1e3:.3f} ms")
    opentorsion_line(model, solve)

    gear_sweep(params, ["full", "empty"])
    times = []
    for _ in range(5):
        t0 = time.perf_counter()
        rows = gear_sweep(params, ["full", "empty"])
        times.append(time.perf_counter() - t0)
    sweep = min(times)
    t0 = time.perf_counter()
    for load in ("full", "empty"):
        t = Powertrain(params.with_load(load))
        for gear in range(1, 17):
            state_space_baseline(t.linear_model(gear, t.operating_point(1000 * RPM)))
    base_sweep = time.perf_counter() - t0
    print(
        f"sweep 16 gears x 2 loads ({len(rows)} cases, parameters resolved per case): "
        f"{sweep * 1e3:.1f} ms (target < 100 ms); baseline {base_sweep * 1e3:.1f} ms; "
        f"ratio {base_sweep / sweep:.2f}x"
    )


if __name__ == "__main__":
    main()
