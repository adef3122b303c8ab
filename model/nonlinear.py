"""The nonlinear powertrain model: run-ups, steady speed and tip-in/tip-out in the time domain.

The study's 16-DOF nonlinear model (section "Nonlinear modeling of heavy-duty vehicle powertrain
system"; numerics after model-reconstruction.md section 4) built from the same network and
parameter set as the linear model: engine gas and inertia torque, Karnopp stick-slip clutch,
staged damper with spacer pin, gear meshes with time-varying stiffness, backlash and oil squeeze,
cardan joints, relaxation-length tyres and driving resistance. Integrated by fixed-step RK4 in a
compiled kernel (:mod:`model.nonlinear_kernel`); the step is derived from the network's highest
natural frequency with a margin and put on the 51.2 kHz grid of the test system.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from torsion.errors import TorsionError

from .errors import ParameterError
from .linear import RPM, OperatingPoint, linearize
from .modal import modal_analysis
from .network import ResolvedNetwork
from .params import ParameterSet
from .powertrain import Powertrain

SAMPLE_RATE_HZ = 51_200.0  # the test system's rate (LMS SCADAS, study "Experimental validation")
RK4_STABILITY = 2.785  # |h λ| limit of classical RK4 on the imaginary axis
STEP_MARGIN = 8.0  # h = RK4 limit / margin at the highest natural frequency
MESH_WAVE_SHARPNESS = 50.0  # tanh sharpness of the tooth-pair change, per mesh period
N_ENERGY = 6
ENERGY_NAMES = (
    "engine_work",
    "clutch_friction",
    "viscous_damping",
    "damper_hysteresis",
    "driving_resistance",
    "tyre_relaxation",
)


class SimulationError(TorsionError, RuntimeError):
    """The integration diverged; the message names the time and the element."""


@dataclass(frozen=True)
class Scenario:
    """What the driver does.

    ``kind``: ``run_up`` (from ``start_rpm`` the throttle ramps to ``throttle`` in ``ramp_s``
    and holds until ``end_rpm`` or ``end_time_s``), ``steady`` (a PI governor holds
    ``start_rpm`` at up to full throttle for ``end_time_s``), ``tip_in_out`` (throttle steps
    from the creep value to ``throttle`` at ``tip_in_s`` and back at ``tip_out_s``, each over
    ``ramp_s``).
    """

    kind: str = "run_up"
    throttle: float = 1.0
    start_rpm: float = 650.0
    end_rpm: float = 2000.0
    end_time_s: float = 20.0
    ramp_s: float = 1.5
    tip_in_s: float = 0.5
    tip_out_s: float = 3.0
    delay_s: float = 0.0  # run_up: steady creep before the throttle ramp starts

    def __post_init__(self) -> None:
        if self.kind not in ("run_up", "steady", "tip_in_out"):
            raise ParameterError(f"scenario {self.kind!r}: expected run_up, steady or tip_in_out")
        if not 0.0 <= self.throttle <= 1.0:
            raise ParameterError(f"throttle {self.throttle}: expected 0-1 (WOT = 1, POT = 0.5)")
        if self.start_rpm <= 0 or self.end_time_s <= 0 or self.ramp_s < 0:
            raise ParameterError("start rpm and end time must be positive, the ramp not negative")
        if self.kind == "run_up" and self.end_rpm <= self.start_rpm:
            raise ParameterError(f"end rpm {self.end_rpm} must exceed start rpm {self.start_rpm}")


THROTTLES = {"wot": 1.0, "pot": 0.5}


@dataclass
class SimulationResult:
    """Decimated output of one run. Speeds in rpm, each inertia in its own shaft."""

    time_s: np.ndarray
    speeds_rpm: dict[str, np.ndarray]  # inertia name -> speed
    places: dict[str, str]  # place name -> inertia name
    throttle: np.ndarray
    engine_torque_nm: np.ndarray
    clutch_torque_nm: np.ndarray
    damper_twist_deg: np.ndarray
    clutch_stuck: np.ndarray
    energy_j: dict[str, float]
    energy_balance: dict[str, float]
    step_s: float
    status: str
    gear: int | None
    load_kg: float
    scenario: Scenario
    wall_time_s: float = 0.0
    angles_rad: dict[str, np.ndarray] = field(default_factory=dict)  # every step, if asked
    metadata: dict[str, Any] = field(default_factory=dict)

    @property
    def rate_hz(self) -> float:
        return 1.0 / (self.time_s[1] - self.time_s[0]) if len(self.time_s) > 1 else math.nan

    def place(self, name: str) -> np.ndarray:
        return self.speeds_rpm[self.places.get(name, name)]

    def place_speeds(self) -> dict[str, np.ndarray]:
        """Speeds of the measurement places (flywheel, gearbox_input, …) in rpm."""
        wanted = ("flywheel", "gearbox_input", "gearbox_output", "middle_axle", "rear_axle")
        return {p: self.place(p) for p in wanted if p in self.places}


@dataclass
class CompiledNetwork:
    """The network packed into the kernel's plain arrays."""

    net: ResolvedNetwork
    inertia: np.ndarray
    shaft_idx: np.ndarray
    shaft_par: np.ndarray
    mesh_idx: np.ndarray
    mesh_par: np.ndarray
    damper_idx: np.ndarray
    damper_par: np.ndarray
    clutch_idx: np.ndarray
    clutch_par: np.ndarray
    tyre_idx: np.ndarray
    tyre_par: np.ndarray
    road_idx: np.ndarray
    road_par: np.ndarray
    engine_idx: np.ndarray
    element_of_state: dict[int, list[str]]

    def packed(self, without: tuple[int, ...] = ()) -> tuple[np.ndarray, np.ndarray]:
        """The kernel's element table: ints rows [kind, a, b], pars rows of values, by kind
        (clutch last); ``without`` leaves kinds out (the statics have no clutch and no road)."""
        from . import nonlinear_kernel as k

        groups = [
            (k.SHAFT, self.shaft_idx, self.shaft_par),
            (k.MESH, self.mesh_idx, self.mesh_par),
            (k.DAMPER, self.damper_idx, self.damper_par),
            (k.TYRE, self.tyre_idx, self.tyre_par),
            (k.ROAD, np.column_stack([self.road_idx, self.road_idx]), self.road_par),
            (k.ENGINE, self.engine_idx.reshape(1, 2), np.zeros((1, 0))),
            (k.CLUTCH, self.clutch_idx, self.clutch_par),
        ]
        ints, pars = [], []
        for kind, idx, par in groups:
            if kind in without:
                continue
            for row in range(len(idx)):
                ints.append([kind, idx[row][0], idx[row][1]])
                values = np.zeros(k.PAR_WIDTH)
                values[: par.shape[1]] = par[row]
                pars.append(values)
        return (
            np.array(ints, dtype=np.int64).reshape(-1, 3),
            np.array(pars, dtype=np.float64).reshape(-1, k.PAR_WIDTH),
        )

    def kernel_args(self, without: tuple[int, ...] = ()) -> tuple:
        """(inertia, ints, pars, n_tyres) for :func:`model.nonlinear_kernel.rhs`."""
        ints, pars = self.packed(without)
        return self.inertia, ints, pars, len(self.tyre_idx)

    def integrate_args(self) -> tuple:
        """(inertia, ints, pars, n_tyres, engine, clutch_row) for ``integrate``."""
        from . import nonlinear_kernel as k

        ints, pars = self.packed()
        rows = np.flatnonzero(ints[:, 0] == k.CLUTCH)
        return (
            self.inertia,
            ints,
            pars,
            len(self.tyre_idx),
            int(self.engine_idx[0]),
            int(rows[0]) if len(rows) else -1,
        )


def _idx(rows: list, width: int = 2) -> np.ndarray:
    return (
        np.array(rows, dtype=np.int64).reshape(-1, width)
        if width > 1
        else np.array(rows, dtype=np.int64)
    )


def _par(rows: list, width: int) -> np.ndarray:
    return np.array(rows, dtype=np.float64).reshape(-1, width)


def compile_network(net: ResolvedNetwork, step_s: float) -> CompiledNetwork:
    inertia = np.array([i.inertia for i in net.inertias])
    attached: dict[int, list[str]] = {}
    shafts, shaft_par, meshes, mesh_par = [], [], [], []
    dampers, damper_par, clutches, clutch_par = [], [], [], []
    tyres, tyre_par, roads, road_par = [], [], [], []
    for e in net.elements:
        for node in e.nodes:
            attached.setdefault(node, []).append(e.name)
        v = e.values
        if e.type == "shaft":
            shafts.append(e.nodes)
            shaft_par.append([v["stiffness"], v["damping"], v.get("cardan_angle", 0.0)])
        elif e.type == "mesh":
            a, b = e.nodes
            m_eq = 1.0 / (
                v["base_radius_from"] ** 2 / inertia[a] + v["base_radius_to"] ** 2 / inertia[b]
            )
            half = 0.5 * v["backlash"]
            coef = v["oil_viscosity"] * v["squeeze_width"] * v["squeeze_length"] ** 3
            # Explicit RK4 is stable for a damper c on m_eq if h c / m_eq < 2.78: the squeeze film
            # floor is raised to keep c(h) below m_eq / h (reconstruction 4: clamp h >= ~10 µm).
            floor = (
                max(v["min_film_thickness"], (coef * step_s / m_eq) ** (1.0 / 3.0)) if coef else 0
            )
            eps = v["total_contact_ratio"]
            meshes.append(e.nodes)
            mesh_par.append(
                [
                    v["base_radius_from"],
                    v["base_radius_to"],
                    v["stiffness"],
                    v["damping"],
                    half,
                    v["teeth_from"],
                    eps,
                    MESH_WAVE_SHARPNESS,
                    10.0 / half if half > 0 else 0.0,
                    coef,
                    floor,
                ]
            )
        elif e.type == "damper":
            dampers.append(e.nodes)
            damper_par.append(
                [
                    v["pre_stiffness"],
                    v["main_stiffness"],
                    v["stop_stiffness"],
                    v["drive_pre_angle"],
                    v["drive_stop_angle"],
                    v["coast_pre_angle"],
                    v["coast_stop_angle"],
                    v["pre_hysteresis"],
                    v["main_hysteresis"],
                    v["stop_hysteresis"],
                    v["smoothing"],
                    v["viscous_damping"],
                    v["hysteresis_speed_scale"],
                ]
            )
        elif e.type == "clutch":
            clutches.append(e.nodes)
            clutch_par.append([v["static_capacity"], v["kinetic_ratio"], v["stick_speed_band"]])
        elif e.type == "tyre":
            tyres.append(e.nodes)
            tyre_par.append(
                [v["slip_stiffness"], v["relaxation_length"], v["radius"], v["coordinate_ratio"]]
            )
        elif e.type == "road_load":
            roads.append(e.nodes[0])
            road_par.append(
                [
                    v["mass"],
                    v["radius"],
                    v["coordinate_ratio"],
                    v["rolling_resistance"],
                    0.5 * v["air_density"] * v["drag_coefficient"] * v["frontal_area"],
                    math.cos(math.atan(v["grade"])),
                    math.sin(math.atan(v["grade"])),
                ]
            )
        elif e.type in ("rigid_gear", "ground_spring"):
            raise ParameterError(
                f"element {e.name!r}: the nonlinear simulation does not support {e.type} yet"
            )
    if len(clutches) > 1:
        raise ParameterError("the nonlinear simulation supports at most one clutch")
    if "engine_front" not in net.places:
        raise ParameterError(f"network {net.name!r}: [places] names no engine_front inertia")
    engine_idx = np.array(
        [net.places["engine_front"], net.places.get("engine_rear", net.places["engine_front"])],
        dtype=np.int64,
    )
    return CompiledNetwork(
        net,
        inertia,
        _idx(shafts),
        _par(shaft_par, 3),
        _idx(meshes),
        _par(mesh_par, 11),
        _idx(dampers),
        _par(damper_par, 13),
        _idx(clutches),
        _par(clutch_par, 3),
        _idx(tyres),
        _par(tyre_par, 4),
        np.array(roads, dtype=np.int64),
        _par(road_par, 7),
        engine_idx,
        attached,
    )


def highest_natural_frequency(train: Powertrain, gear: int | None) -> float:
    """Highest natural frequency [Hz] of the linearized network (peak mesh stiffness included)."""
    model = linearize(train.resolved(gear), OperatingPoint(1000 * RPM, 1000.0, 0.0))
    top = float(modal_analysis(model).frequencies_hz.max())
    peak = 1.0
    for e in train.resolved(gear).elements_of("mesh"):
        eps = e.values.get("total_contact_ratio", 0.0)
        if eps > 0:
            peak = max(peak, math.ceil(eps) / eps)
    return top * math.sqrt(peak)


def default_step(train: Powertrain, gear: int | None) -> float:
    """RK4 step: the stability limit at the highest natural frequency over a margin, put on the
    51.2 kHz sample grid (1/51200 s for the study's truck, about 9x below the limit)."""
    h_max = RK4_STABILITY / (2 * math.pi * highest_natural_frequency(train, gear)) / STEP_MARGIN
    divisions = max(1, math.ceil(1.0 / (h_max * SAMPLE_RATE_HZ)))
    return 1.0 / (SAMPLE_RATE_HZ * divisions)


class Simulator:
    """Builds the compiled arrays and the engine tables once; runs scenarios."""

    def __init__(
        self,
        params: ParameterSet,
        gear: int | None,
        step_s: float | None = None,
        pressure_table=None,
    ):
        """``pressure_table``: a measured cylinder-pressure table (``model.engine.
        load_pressure_table``, or a CSV path) instead of the Wiebe heat-release model."""
        from .engine import EngineParameters, build_engine_tables, load_pressure_table

        self.params = params
        self.gear = gear
        self.train = Powertrain(params)
        self.net = self.train.resolved(gear)
        self.step_s = step_s or default_step(self.train, gear)
        self.compiled = compile_network(self.net, self.step_s)
        self.engine = EngineParameters.from_params(params)
        if isinstance(pressure_table, str | os.PathLike):
            pressure_table = load_pressure_table(pressure_table)
        self.tables = build_engine_tables(self.engine, pressure_table)
        self.charge_lag_s = float(params.get("engine.charge_time_constant", 0.0))

    # ---- initial state --------------------------------------------------------------------
    def _speed_ratios(self) -> np.ndarray:
        model = linearize(self.net, OperatingPoint(1000 * RPM, 0.0, 0.0))
        return model.speed_ratios

    def resistance_force(self, vehicle_speed: float) -> float:
        """Driving resistance [N] at ``vehicle_speed`` [m/s] (rolling, grade, air drag)."""
        c = self.compiled
        force = 0.0
        for i in range(len(c.road_idx)):
            mass, _, _, f, drag, cos_grade, sin_grade = c.road_par[i]
            force += (
                f * mass * 9.80665 * cos_grade
                + mass * 9.80665 * sin_grade
                + drag * vehicle_speed * abs(vehicle_speed)
            )
        return force

    def initial_state(self, engine_speed: float) -> tuple[np.ndarray, float]:
        """Steady rotation at ``engine_speed`` [rad/s] with the springs preloaded by the torque
        that balances the driving resistance; returns (y0, engine torque)."""
        from scipy.optimize import least_squares

        from . import nonlinear_kernel as k

        c = self.compiled
        n, nt = len(c.inertia), len(c.tyre_idx)
        ratios = self._speed_ratios()
        omega = engine_speed * ratios
        vehicle = c.tyre_idx[0, 1] if nt else None
        forces = np.zeros(nt)
        torque0 = 0.0
        if nt:
            r, ratio = c.tyre_par[0, 2], c.tyre_par[0, 3]
            force = self.resistance_force(omega[vehicle] * r / ratio)
            forces[:] = force / nt  # equal slip on every tyre at steady state: equal forces
            torque0 = force * omega[vehicle] * r / ratio / engine_speed
            slip = forces / c.tyre_par[:, 0]  # u/σ = F/C
            # u̇ = 0: r ω_w / n − v = v u/σ  =>  the vehicle turns slightly slower than the wheels
            omega[vehicle] = omega[c.tyre_idx[0, 0]] / (1.0 + slip[0])
        y = np.zeros(2 * n + nt + 2 + N_ENERGY)
        y[n : 2 * n] = omega
        y[2 * n : 2 * n + nt] = forces * c.tyre_par[:, 1] / c.tyre_par[:, 0]
        y[2 * n + nt] = engine_speed  # the turbocharger-lagged speed the charge follows
        # Statics: a stuck clutch is a rigid link (its two sides one body), the engine's front
        # section is the angle reference, the vehicle is held by the tyre forces set above.
        linked = {int(b): int(a) for a, b in c.clutch_idx}
        free = [j for j in range(n) if j not in (c.engine_idx[0], vehicle) and j not in linked]
        external = np.zeros(n)
        external[c.engine_idx[0]] += 0.5 * torque0
        external[c.engine_idx[1]] += 0.5 * torque0
        dy = np.zeros_like(y)
        out = np.zeros(3)
        statics = y.copy()
        statics[n : 2 * n] = 0.0  # no damping torques at rest relative to the steady rotation
        statics_args = c.kernel_args(without=(k.CLUTCH, k.ROAD))

        def residual(theta_free):
            state = statics.copy()
            state[free] = theta_free
            for b, a in linked.items():
                state[b] = state[a]
            k.rhs.py_func(
                0.0,
                state,
                dy,
                *statics_args,
                0.0,
                0.0,
                False,
                np.zeros(n),
                0.0,
                *self.tables.kernel_args,
                out,
                np.zeros(n),
            )
            net = dy[n : 2 * n] * c.inertia + external
            for b, a in linked.items():
                net[a] += net[b]
            return net[free] * 1e-3

        guess = self._static_guess(engine_speed, torque0, vehicle)[free]
        solution = least_squares(
            residual, guess, method="trf", x_scale="jac", xtol=1e-15, ftol=1e-15, gtol=1e-15
        )
        if np.max(np.abs(solution.fun)) > 1e-6:
            raise SimulationError(
                f"no static equilibrium found for the initial state at "
                f"{engine_speed / RPM:.0f} rpm (largest torque residual "
                f"{1e3 * np.max(np.abs(solution.fun)):.3g} N m)"
            )
        y[free] = solution.x
        for b, a in linked.items():
            y[b] = y[a]
        return y, torque0

    def _static_guess(self, engine_speed: float, torque: float, vehicle: int | None) -> np.ndarray:
        """Angles of the linear statics (damper at its secant stiffness, vehicle held), with every
        loaded mesh moved across its backlash: a start inside the Newton basin of the statics."""
        from .linear import damper_operating_twist

        c = self.compiled
        n = len(c.inertia)
        model = linearize(self.net, OperatingPoint(engine_speed, torque, 0.0))
        stiffness = []
        for spring in model.springs:
            k = spring.stiffness
            if spring.type == "damper":
                twist = damper_operating_twist(self.net.element(spring.name), torque)
                k = torque / twist if abs(twist) > 1e-12 else k
            stiffness.append(k)
        b = model.coupling_matrix() @ model.transform
        k_red = (b.T * np.array(stiffness)) @ b
        force = np.zeros(n)
        force[c.engine_idx[0]] += 0.5 * torque
        force[c.engine_idx[1]] += 0.5 * torque
        f_red = model.transform.T @ force
        keep = np.ones(k_red.shape[0], dtype=bool)
        if vehicle is not None:
            keep[np.argmax(np.abs(model.transform[vehicle]))] = False
        q = np.zeros(k_red.shape[0])
        q[keep] = np.linalg.lstsq(k_red[np.ix_(keep, keep)], f_red[keep], rcond=None)[0]
        theta = model.transform @ q
        # backlash: shift everything behind each loaded mesh by half the play
        adjacency: dict[int, set[int]] = {j: set() for j in range(n)}
        meshes = set()
        for e in self.net.elements:
            if len(e.nodes) == 2 and e.type != "tyre":
                adjacency[e.nodes[0]].add(e.nodes[1])
                adjacency[e.nodes[1]].add(e.nodes[0])
                if e.type == "mesh":
                    meshes.add(e.name)
        for name in meshes:
            e = self.net.element(name)
            a, b_node = e.nodes
            half = 0.5 * e.values.get("backlash", 0.0)
            if half <= 0:
                continue
            behind, stack = set(), [b_node]
            while stack:
                node = stack.pop()
                if node in behind:
                    continue
                behind.add(node)
                stack.extend(m for m in adjacency[node] if not (node == b_node and m == a))
            if a in behind:
                continue  # a loop: leave it to the solver
            sign = 1.0 if torque >= 0 else -1.0
            theta[list(behind)] -= sign * half / e.values["base_radius_to"]
        return theta - theta[c.engine_idx[0]]

    def throttle_for_torque(self, engine_speed: float, torque: float) -> float:
        from scipy.optimize import brentq

        from .engine import mean_brake_torque

        def f(thr):
            return float(mean_brake_torque(engine_speed, thr, self.engine)) - torque

        if f(0.0) >= 0:
            return 0.0
        if f(1.0) <= 0:
            return 1.0
        return brentq(f, 0.0, 1.0, xtol=1e-6)

    # ---- run --------------------------------------------------------------------------------
    def run(
        self,
        scenario: Scenario,
        rate_hz: float | None = 5120.0,
        record_angles: Sequence[str] = (),
        progress: Callable[[float, float], None] | None = None,
    ) -> SimulationResult:
        import threading
        import time

        from . import nonlinear_kernel as k

        c = self.compiled
        n, nt = len(c.inertia), len(c.tyre_idx)
        start = scenario.start_rpm * RPM
        y0, torque0 = self.initial_state(start)
        creep = self.throttle_for_torque(start, torque0)
        y0[2 * n + nt + 1] = creep  # the charge (load fraction) at steady creep
        target = scenario.throttle
        if scenario.kind == "run_up":
            delay = max(scenario.delay_s, 0.0)
            sched_t = np.array([0.0, delay, delay + max(scenario.ramp_s, 1e-9)])
            sched_v = np.array([creep, creep, target])
            end_speed, t_end = scenario.end_rpm * RPM, scenario.end_time_s
        elif scenario.kind == "tip_in_out":
            r = max(scenario.ramp_s, 1e-9)
            sched_t = np.array(
                [
                    scenario.tip_in_s,
                    scenario.tip_in_s + r,
                    scenario.tip_out_s,
                    scenario.tip_out_s + r,
                ]
            )
            sched_v = np.array([creep, target, target, creep])
            end_speed, t_end = math.inf, scenario.end_time_s
        else:
            sched_t, sched_v = np.array([0.0]), np.array([creep])
            end_speed, t_end = math.inf, scenario.end_time_s
        governor = np.zeros(5)
        if scenario.kind == "steady":
            # PI on engine speed: full throttle per 50 rpm of error, integral time 0.5 s
            gain = 1.0 / (50.0 * RPM)
            governor[:] = [1.0, start, gain, gain / 0.5, creep]
        decimate = max(1, round(1.0 / (rate_hz * self.step_s))) if rate_hz else 1
        angle_idx = np.array([self.net.index(a) for a in record_angles], dtype=np.int64)
        limit = (
            10.0
            * max(scenario.end_rpm, scenario.start_rpm)
            * RPM
            * max(1.0, np.max(np.abs(self._speed_ratios())))
        )
        status_box = np.zeros(1)
        done = threading.Event()

        def report():
            while not done.wait(0.25):
                progress(float(status_box[0]), t_end)

        reporter = None
        if progress is not None:
            reporter = threading.Thread(target=report, daemon=True)
            reporter.start()
        t0 = time.perf_counter()
        try:
            rows, angles, n_rows, status, t_last, y_last = k.integrate(
                y0,
                self.step_s,
                t_end,
                end_speed,
                decimate,
                *c.integrate_args(),
                True,
                sched_t,
                sched_v,
                governor,
                True,
                np.zeros(n),
                self.charge_lag_s,
                *self.tables.kernel_args,
                angle_idx,
                limit,
                status_box,
            )
        finally:
            done.set()
        wall = time.perf_counter() - t0
        if progress is not None:
            progress(float(t_last), t_end)
        if status == k.DIVERGED:
            bad = [
                j
                for j in range(n)
                if not math.isfinite(y_last[j])
                or not math.isfinite(y_last[n + j])
                or abs(y_last[n + j]) > limit
            ]
            where = bad[0] if bad else 0
            elements = ", ".join(c.element_of_state.get(where, [])) or "?"
            raise SimulationError(
                f"the simulation diverged at t = {t_last:.6f} s: {self.net.inertias[where].name} "
                f"({self.net.inertias[where].label}) left the physical range; elements attached: "
                f"{elements}. Reduce the step (now {self.step_s:.3g} s) or check their parameters."
            )
        rows = rows[:n_rows]
        to_rpm = 1.0 / RPM
        names = self.net.inertia_names
        energies = y_last[2 * n + nt + 2 :]
        energy = dict(zip(ENERGY_NAMES, (float(e) for e in energies), strict=True))
        balance = self.energy_balance(y0, y_last, energy)
        result = SimulationResult(
            time_s=rows[:, 0],
            speeds_rpm={name: rows[:, 1 + j] * to_rpm for j, name in enumerate(names)},
            places={p: names[i] for p, i in self.net.places.items()},
            throttle=rows[:, n + 1],
            engine_torque_nm=rows[:, n + 2],
            clutch_torque_nm=rows[:, n + 3],
            damper_twist_deg=np.degrees(rows[:, n + 4]),
            clutch_stuck=rows[:, n + 5] > 0.5,
            energy_j=energy,
            energy_balance=balance,
            step_s=self.step_s,
            status={k.FINISHED_SPEED: "end speed reached", k.FINISHED_TIME: "end time reached"}.get(
                status, "stopped"
            ),
            gear=self.gear,
            load_kg=self.train.vehicle_mass(),
            scenario=scenario,
            wall_time_s=wall,
            angles_rad={
                name: angles[j, : round(t_last / self.step_s) + 1]
                for j, name in enumerate(record_angles)
            },
            metadata={
                "creep_throttle": creep,
                "initial_torque_nm": torque0,
                "network": self.net.name,
            },
        )
        return result

    # ---- energy ---------------------------------------------------------------------------
    def potential_energy(self, y: np.ndarray) -> float:
        """Stored energy of every spring, from closed forms (damper: quadrature of its curve)."""
        from scipy.integrate import quad

        from . import nonlinear_kernel as k

        c = self.compiled
        n = len(c.inertia)
        energy = 0.0
        for (a, b), (stiffness, _, beta) in zip(c.shaft_idx, c.shaft_par, strict=True):
            delta, _ = k.cardan_offset.py_func(y[a], beta)
            energy += 0.5 * stiffness * (y[a] + delta - y[b]) ** 2
        for (a, b), p in zip(c.mesh_idx, c.mesh_par, strict=True):
            delta = p[0] * y[a] - p[1] * y[b]
            half = p[4]
            kmesh, _ = k._mesh_stiffness.py_func(y[a], p[5], p[6], p[2], p[7])
            if half > 0:
                fb = k._smooth_ramp.py_func(delta - half, p[8]) - k._smooth_ramp.py_func(
                    -delta - half, p[8]
                )
            else:
                fb = delta
            energy += 0.5 * kmesh * fb * fb
        for (a, b), p in zip(c.damper_idx, c.damper_par, strict=True):
            phi = y[a] - y[b]
            energy += quad(
                lambda x, p=p: k._damper_torque.py_func(x, p)[0], 0.0, phi, epsabs=1e-9, limit=200
            )[0]
        for i, p in enumerate(c.tyre_par):
            u = y[2 * n + i]
            energy += 0.5 * p[0] / p[1] * u * u
        return energy

    def kinetic_energy(self, y: np.ndarray) -> float:
        n = len(self.compiled.inertia)
        return float(0.5 * np.sum(self.compiled.inertia * y[n : 2 * n] ** 2))

    def energy_balance(self, y0: np.ndarray, y1: np.ndarray, energy: dict[str, float]) -> dict:
        kinetic = self.kinetic_energy(y1) - self.kinetic_energy(y0)
        potential = self.potential_energy(y1) - self.potential_energy(y0)
        dissipated = sum(v for key, v in energy.items() if key != "engine_work")
        work = energy["engine_work"]
        residual = work - (kinetic + potential + dissipated)
        return {
            "engine_work_j": work,
            "kinetic_change_j": kinetic,
            "potential_change_j": potential,
            "dissipated_j": dissipated,
            "residual_j": residual,
            "relative_residual": residual / abs(work) if work else math.nan,
        }


def simulate(
    params: ParameterSet, gear: int | None, scenario: Scenario, **kwargs
) -> SimulationResult:
    """One run of ``scenario`` in ``gear`` with ``params`` (load in ``vehicle.mass``)."""
    step = kwargs.pop("step_s", None)
    return Simulator(params, gear, step).run(scenario, **kwargs)


def _batch_one(args):
    params, gear, scenario, kwargs = args
    return simulate(params, gear, scenario, **kwargs)


def simulate_batch(
    cases: Sequence[tuple[ParameterSet, int | None, Scenario]], workers: int | None = None, **kwargs
) -> list[SimulationResult]:
    """Run many cases in parallel on all cores (a process pool; the kernel is cached on disk)."""
    workers = workers or os.cpu_count() or 1
    jobs = [(p, g, s, kwargs) for p, g, s in cases]
    if workers == 1 or len(jobs) == 1:
        return [_batch_one(j) for j in jobs]
    with ProcessPoolExecutor(max_workers=min(workers, len(jobs))) as pool:
        return list(pool.map(_batch_one, jobs))
