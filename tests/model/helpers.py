"""Small builders for test networks written with literal quantities (no parameter set needed)."""

from __future__ import annotations

from torsion.model.linear import OperatingPoint, linearize
from torsion.model.modal import modal_analysis
from torsion.model.network import Network
from torsion.model.params import ParameterSet

EMPTY = ParameterSet({}, {}, "test")


def network(inertias: dict[str, float], elements: list[dict]) -> Network:
    data = {
        "network": {"name": "test"},
        "inertia": [{"name": n, "inertia": f"{j!r} kg m^2"} for n, j in inertias.items()],
        "element": elements,
    }
    return Network.from_dict(data, "test network")


def shaft(a: str, b: str, k: float, name: str | None = None, **extra) -> dict:
    return {
        "type": "shaft",
        "name": name or f"{a}-{b}",
        "from": a,
        "to": b,
        "stiffness": f"{k!r} Nm/rad",
        **extra,
    }


def modes(net: Network, torque: float = 0.0, speed: float = 0.0):
    return modal_analysis(linearize(net.resolve(EMPTY), OperatingPoint(speed, torque, 0.0)))


def dummy_engine_args():
    """Engine table arguments for kernel runs with the engine switched off."""
    import numpy as np
    from torsion.model.engine.kernel import EngineKernelArgs

    return tuple(
        EngineKernelArgs(
            angle_step=1.0,
            speed_grid=np.array([0.0, 1.0]),
            load_grid=np.array([0.0, 1.0]),
            cells=np.zeros((2, 2, 2, 4)),
            cell_kinematics=np.zeros((2, 8)),
            coefficients=np.zeros(9),
            speed_inv_step=np.ones(1),
        )
    )


def run_kernel(
    net: Network,
    y0,
    step: float,
    t_end: float,
    external=None,
    stuck: bool = True,
    decimate: int = 1,
):
    """Integrate a test network with the compiled kernel, no engine, constant external torques.

    Returns (rows, status, t_last, y_last); rows[:, 0] time, rows[:, 1:n+1] speeds.
    """
    import numpy as np
    from torsion.model import nonlinear_kernel as k
    from torsion.model.nonlinear import compile_network

    resolved = net.resolve(EMPTY)
    resolved.places.setdefault("engine_front", 0)
    c = compile_network(resolved, step)
    n = len(c.inertia)
    ext = np.zeros(n) if external is None else np.asarray(external, dtype=float)
    rows, status, t_last, y_last = k.integrate_all(
        np.asarray(y0, dtype=float),
        step,
        t_end,
        c.kernel_net(),
        dummy_engine_args(),
        out_dt=decimate * step,
        clutch_stuck0=stuck,
        external=ext,
    )
    return rows, status, t_last, y_last, c
