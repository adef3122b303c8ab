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
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from torsion.errors import TorsionError

# CompiledNetwork, compile_network and the statics' solvers lived here: importable from here still
from .compiled_network import CompiledNetwork, KernelNetwork, compile_network  # noqa: F401
from .elements import registry
from .elements import road as el_road
from .elements import tyre as el_tyre
from .errors import ParameterError
from .linear import RPM, OperatingPoint, linearize
from .modal import modal_analysis
from .params import ParameterSet
from .powertrain import Powertrain
from .statics import STATICS_TOLERANCE, damped_gauss_newton, scipy_statics

SAMPLE_RATE_HZ = 51_200.0  # the test system's rate (LMS SCADAS, study "Experimental validation")
RK4_STABILITY = 2.785  # |h λ| limit of classical RK4 on the imaginary axis
STEP_MARGIN = 4.0  # h = RK4 limit / margin at the highest natural frequency
N_ENERGY = 6
ENERGY_NAMES = (
    "engine_work",
    "clutch_friction",
    "viscous_damping",
    "damper_hysteresis",
    "driving_resistance",
    "tyre_relaxation",
)


class SimulationError(TorsionError, ValueError):
    """The integration diverged (or found no initial state); the message names the time and the
    element. A TorsionError (and a ValueError, like the other package errors), so the command
    line prints it as a one-line error."""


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
    angles_rad: dict[str, np.ndarray] = field(default_factory=dict)  # at angle_rate_hz, if asked
    angle_rate_hz: float = SAMPLE_RATE_HZ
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


ENERGY_TOLERANCE = 0.05  # relative energy residual beyond which a run is unstable
_STATUS = {1: "end speed reached", 2: "end time reached"}


@dataclass
class SimulationChunk:
    """A piece of a streamed run (:meth:`Simulator.stream`): output rows [time, ω of every
    inertia (rad/s), throttle, engine torque, clutch torque, damper twist (rad), clutch stuck]
    and the recorded angles from sample ``angle_start`` on at ``angle_rate_hz``."""

    rows: np.ndarray
    names: list[str]
    angle_start: int
    angle_rate_hz: float
    angles_rad: dict[str, np.ndarray]

    @property
    def time_s(self) -> np.ndarray:
        return self.rows[:, 0]

    def speed_rpm(self, inertia: str) -> np.ndarray:
        return self.rows[:, 1 + self.names.index(inertia)] / RPM

    def column(self, offset: int) -> np.ndarray:
        """The column ``offset`` after the speeds: 0 throttle, 1 engine torque, 2 clutch torque,
        3 damper twist [rad], 4 clutch stuck."""
        return self.rows[:, 1 + len(self.names) + offset]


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


def stability_step(train: Powertrain, gear: int | None) -> float:
    """The RK4 stability limit [s] at the highest natural frequency of the network."""
    return RK4_STABILITY / (2 * math.pi * highest_natural_frequency(train, gear))


def grid_step(h_max: float) -> float:
    """The largest multiple or submultiple of the 51.2 kHz sample period not above ``h_max``
    (outputs on the test system's grid then fall on step ends)."""
    period = 1.0 / SAMPLE_RATE_HZ
    if h_max >= period:
        return period * math.floor(h_max / period)
    return period / math.ceil(period / h_max)


def default_step(train: Powertrain, gear: int | None) -> float:
    """RK4 step chosen for accuracy, not stability: the stability limit at the highest natural
    frequency over :data:`STEP_MARGIN` (|h λ| <= 0.7 at the highest mode), put on the 51.2 kHz
    grid (1/25600 s for the study's truck). Justified by step halving
    (``tests/model/test_step.py``, :func:`torsion.workflow.step_check.step_convergence`): the
    tracked orders 3, 6 and 9 and the gear-mesh order at the gearbox input agree with a
    half-step run within 0.5 %. Outputs do not need the step: they come from the dense output."""
    return grid_step(stability_step(train, gear) / STEP_MARGIN)


def solve_statics(
    residual: Callable[[np.ndarray], np.ndarray],
) -> Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]:
    """The statics solver of :meth:`Simulator.initial_state`: :func:`damped_gauss_newton`
    (numpy, no scipy import: a light start of every simulation), and where it does not reach
    :data:`STATICS_TOLERANCE`, scipy's ``least_squares`` from the same start: trust-region
    reflective with Jacobian scaling, then Levenberg-Marquardt, then dogbox (trf can stall
    between a damper stage and a loaded mesh's backlash: 6th gear, full load, softer
    half-shafts). Returns a function of the start giving (x, residual(x))."""

    def solve(guess: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        x, fun = damped_gauss_newton(residual, guess)
        if np.all(np.isfinite(fun)) and np.max(np.abs(fun)) <= STATICS_TOLERANCE:
            return x, fun
        return scipy_statics(residual, guess)

    return solve


@dataclass
class _Run:
    """One run's state between :meth:`Simulator.stream`'s steps: the initial state y0, its
    engine torque and creep throttle, the integrator's state (y, carry, ints, scratch) and its
    other arguments (``settings``), the output buffers, the recorded angles' names and rate,
    the speed ratios, the speed limit, the end time and the progress box."""

    y0: np.ndarray
    torque0: float
    creep: float
    y: np.ndarray
    carry: np.ndarray
    ints: np.ndarray
    scratch: np.ndarray
    settings: tuple
    rows: np.ndarray
    angles: np.ndarray
    record: list[str]
    angle_rate_hz: float
    ratios: np.ndarray
    limit: float
    t_end: float
    progress: np.ndarray


class Simulator:
    """Builds the compiled arrays and the engine tables once; runs scenarios."""

    def __init__(
        self,
        params: ParameterSet,
        gear: int | None,
        step_s: float | None = None,
        pressure_table=None,
        cylinder_gas_scale=None,
    ):
        """``pressure_table``: a measured cylinder-pressure table (``model.engine.
        load_pressure_table``, or a CSV path) instead of the Wiebe heat-release model;
        ``cylinder_gas_scale``: one factor per cylinder on its gas torque (cylinder-to-cylinder
        variation, :func:`model.engine.build_engine_tables`)."""
        from .engine import EngineParameters, build_engine_tables, load_pressure_table

        self.params = params
        self.gear = gear
        self.train = Powertrain(params)
        self.net = self.train.resolved(gear)
        h_default = default_step(self.train, gear)
        self.step_s = step_s or h_default
        # The squeeze film floor keeps h c / m_eq <= 1 at the default step (and at any larger
        # step), and does not change for smaller steps: a step-halving run integrates the same
        # equations (reconstruction 4 regularises the film by the step).
        self.floor_step_s = max(h_default, self.step_s)
        self.compiled = compile_network(self.net, self.floor_step_s)
        self.engine = EngineParameters.from_params(params)
        if isinstance(pressure_table, str | os.PathLike):
            pressure_table = load_pressure_table(pressure_table)
        self.tables = build_engine_tables(
            self.engine, pressure_table, cylinder_gas_scale=cylinder_gas_scale
        )
        self.charge_lag_s = float(params.get("engine.charge_time_constant", 0.0))

    # ---- initial state --------------------------------------------------------------------
    def _speed_ratios(self) -> np.ndarray:
        model = linearize(self.net, OperatingPoint(1000 * RPM, 0.0, 0.0))
        return model.speed_ratios

    def resistance_force(self, vehicle_speed: float) -> float:
        """Driving resistance [N] at ``vehicle_speed`` [m/s] (rolling, grade, air drag)."""
        par = self.compiled.rows["road_load"].par
        return sum(el_road.force(par, i, vehicle_speed) for i in range(len(par)))

    def initial_state(self, engine_speed: float) -> tuple[np.ndarray, float]:
        """Steady rotation at ``engine_speed`` [rad/s] with the springs preloaded by the torque
        that balances the driving resistance; returns (y0, engine torque)."""
        from . import nonlinear_kernel as k

        c = self.compiled
        n, nt = len(c.inertia), len(c.tyre_idx)
        ratios = self._speed_ratios()
        omega = engine_speed * ratios
        vehicle = c.tyre_idx[0, 1] if nt else None
        forces = np.zeros(nt)
        torque0 = 0.0
        if nt:
            r = c.tyre_par[0, el_tyre.RADIUS]
            ratio = c.tyre_par[0, el_tyre.COORDINATE_RATIO]
            force = self.resistance_force(omega[vehicle] * r / ratio)
            forces[:] = force / nt  # equal slip on every tyre at steady state: equal forces
            torque0 = force * omega[vehicle] * r / ratio / engine_speed
            slip = forces / c.tyre_par[:, el_tyre.SLIP_STIFFNESS]  # u/σ = F/C
            # u̇ = 0: r ω_w / n − v = v u/σ  =>  the vehicle turns slightly slower than the wheels
            omega[vehicle] = omega[c.tyre_idx[0, 0]] / (1.0 + slip[0])
        y = np.zeros(2 * n + nt + 2 + N_ENERGY)
        y[n : 2 * n] = omega
        y[2 * n : 2 * n + nt] = (
            forces
            * c.tyre_par[:, el_tyre.RELAXATION_LENGTH]
            / c.tyre_par[:, el_tyre.SLIP_STIFFNESS]
        )
        y[2 * n + nt] = engine_speed  # the turbocharger-lagged speed the charge follows
        # Statics: a stuck clutch is a rigid link (its two sides one body), the engine's front
        # section is the angle reference, the vehicle is held by the tyre forces set above.
        linked = {int(b): int(a) for a, b in c.clutch_idx}
        free = [j for j in range(n) if j not in (c.engine_idx[0], vehicle) and j not in linked]
        external = np.zeros(n)
        external[c.engine_idx[0]] += 0.5 * torque0
        external[c.engine_idx[1]] += 0.5 * torque0
        statics = y.copy()
        statics[n : 2 * n] = 0.0  # no damping torques at rest relative to the steady rotation
        statics_net = c.kernel_net(without=("clutch", "road_load"))
        engine_args = self.tables.kernel_args
        zeros = np.zeros(n)
        derivative = k.Derivative(len(y), n)

        def residual(theta_free):
            state = statics.copy()
            state[free] = theta_free
            for b, a in linked.items():
                state[b] = state[a]
            dy = derivative(state, statics_net, engine_args, False, zeros, 0.0)
            net = dy[n : 2 * n] * c.inertia + external
            for b, a in linked.items():
                net[a] += net[b]
            return net[free] * 1e-3

        guess = self._static_guess(engine_speed, torque0, vehicle)[free]
        x, fun = solve_statics(residual)(guess)
        if np.max(np.abs(fun)) > STATICS_TOLERANCE:
            raise SimulationError(
                f"no static equilibrium found for the initial state at "
                f"{engine_speed / RPM:.0f} rpm (largest torque residual "
                f"{1e3 * np.max(np.abs(fun)):.3g} N m)"
            )
        y[free] = x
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
        from torsion.numerics import brentq

        from .engine import mean_brake_torque

        known: dict[float, float] = {}  # an engine cycle costs ~5 ms: the ends are not redone

        def f(thr):
            if thr not in known:
                known[thr] = float(mean_brake_torque(engine_speed, thr, self.engine)) - torque
            return known[thr]

        if f(0.0) >= 0:
            return 0.0
        if f(1.0) <= 0:
            return 1.0
        return brentq(f, 0.0, 1.0, xtol=1e-6)

    # ---- run --------------------------------------------------------------------------------
    def _schedule(self, scenario: Scenario, creep: float):
        """(throttle schedule times, values, end speed rad/s, end time s, governor)."""
        target = scenario.throttle
        start = scenario.start_rpm * RPM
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
        return sched_t, sched_v, end_speed, t_end, governor

    def stream(
        self,
        scenario: Scenario,
        sink: Callable[[SimulationChunk], None],
        rate_hz: float | None = 5120.0,
        record_angles: Sequence[str] = (),
        progress: Callable[[float, float], None] | None = None,
        angle_rate_hz: float = SAMPLE_RATE_HZ,
        chunk_s: float = 1.0,
    ) -> SimulationResult:
        """Run ``scenario`` and hand the outputs to ``sink`` in chunks of about ``chunk_s``
        seconds (bounded memory for any duration). Output rows every 1/``rate_hz`` (every step
        if None) and the angles of ``record_angles`` every 1/``angle_rate_hz``, interpolated from
        the integrator's dense output (cubic Hermite), so neither is tied to the step. Returns
        the result with the last row only in its arrays (the sink has the rest)."""
        import threading

        from . import nonlinear_kernel as k

        run = self._prepare(scenario, rate_hz, record_angles, angle_rate_hz, chunk_s)
        done = threading.Event()

        def report():
            while not done.wait(0.25):
                progress(float(run.progress[0]), run.t_end)

        if progress is not None:
            threading.Thread(target=report, daemon=True).start()
        try:
            wall, last = self._integrate_chunks(run, sink)
        finally:
            done.set()
        status = int(run.ints[k.STATUS])
        y = run.y
        t_last = float(run.carry[3 * len(y) + k.T_RIGHT])
        if progress is not None:
            progress(t_last, run.t_end)
        if status == k.DIVERGED:
            self._diverged(y, t_last, run.limit)
        n, nt = len(self.compiled.inertia), len(self.compiled.tyre_idx)
        energy = dict(zip(ENERGY_NAMES, (float(e) for e in y[2 * n + nt + 2 :]), strict=True))
        return self._result(
            last if last is not None else np.zeros((0, n + k.ROW_EXTRA)),
            {name: np.zeros(0) for name in record_angles},
            energy,
            self.energy_balance(run.y0, y, energy),
            status,
            scenario,
            wall,
            (run.creep, run.torque0, angle_rate_hz),
        )

    def _prepare(self, scenario, rate_hz, record_angles, angle_rate_hz, chunk_s) -> _Run:
        """The initial state, the throttle schedule, the output buffers and the integrator's
        state of a run (:meth:`stream`)."""
        from . import nonlinear_kernel as k

        c = self.compiled
        n, nt = len(c.inertia), len(c.tyre_idx)
        start = scenario.start_rpm * RPM
        y0, torque0 = self.initial_state(start)
        creep = self.throttle_for_torque(start, torque0)
        y0[2 * n + nt + 1] = creep  # the charge (load fraction) at steady creep
        sched_t, sched_v, end_speed, t_end, governor = self._schedule(scenario, creep)
        out_dt = 1.0 / rate_hz if rate_hz else self.step_s
        angle_idx = np.array([self.net.index(a) for a in record_angles], dtype=np.int64)
        angle_dt = 1.0 / angle_rate_hz
        rows = np.zeros((max(16, math.ceil(chunk_s / out_dt)), n + k.ROW_EXTRA))
        angles = np.zeros((len(angle_idx), max(16, math.ceil(chunk_s / angle_dt))))
        ratios = self._speed_ratios()
        limit = (
            10.0
            * max(scenario.end_rpm, scenario.start_rpm)
            * RPM
            * max(1.0, np.max(np.abs(ratios)))
        )
        y, carry, ints, scratch = k.new_state(y0)
        progress = np.zeros(1)
        # integrate's arguments after its state (y, carry, ints, scratch)
        settings = (
            self.step_s,
            c.kernel_net(),
            self.tables.kernel_args,
            True,
            sched_t,
            sched_v,
            governor,
            True,
            np.zeros(n),
            self.charge_lag_s,
            out_dt,
            rows,
            angle_dt,
            angle_idx,
            angles,
            end_speed,
            t_end,
            limit,
            progress,
        )
        return _Run(
            y0, torque0, creep, y, carry, ints, scratch, settings, rows, angles,
            list(record_angles), angle_rate_hz, ratios, limit, t_end, progress,
        )  # fmt: skip

    def _integrate_chunks(self, run: _Run, sink) -> tuple[float, np.ndarray | None]:
        """Call the integrator until the run ends, each filled buffer a chunk to ``sink``;
        returns (the integrator's wall time [s], the last output row)."""
        import time

        from . import nonlinear_kernel as k
        from .specialised_kernel import integrator

        integrate = integrator(run.settings[1])  # generated for the network's topology
        wall = 0.0
        names = self.net.inertia_names
        last = None
        y, carry, ints = run.y, run.carry, run.ints
        while True:
            t0 = time.perf_counter()
            integrate(y, carry, ints, run.scratch, *run.settings)
            wall += time.perf_counter() - t0
            n_rows, n_angles = int(ints[k.N_ROWS]), int(ints[k.N_ANGLES])
            if n_rows or n_angles:
                chunk = SimulationChunk(
                    run.rows[:n_rows].copy(),
                    names,
                    int(ints[k.I_ANGLE]) - n_angles,
                    run.angle_rate_hz,
                    {name: run.angles[j, :n_angles].copy() for j, name in enumerate(run.record)},
                )
                if n_rows:
                    last = chunk.rows[-1:]
            if ints[k.STATUS] != k.DIVERGED:
                # an unstable run can reach the end speed before the kernel's speed limit
                # (issue 15): the energy balance tells, and nothing unphysical is handed on
                self._check_physical(run.y0, y, float(carry[3 * len(y) + k.T_RIGHT]), run.ratios)
            if n_rows or n_angles:
                sink(chunk)
            if ints[k.STATUS] != k.RUNNING:
                return wall, last

    def _check_physical(self, y0: np.ndarray, y: np.ndarray, t: float, ratios) -> None:
        """Stop a run whose energy balance fails: the integration is unstable.

        Engine work must equal the change of kinetic and potential energy plus what the
        elements dissipated (a stable run: a relative residual of 1e-5 or less). Beyond
        :data:`ENERGY_TOLERANCE` of the largest of these terms the run is unstable; the error
        names the time and the inertia moving most against the rigid-body motion (kinetic
        energy of its deviation), with the elements attached to it.
        """
        c = self.compiled
        n, nt = len(c.inertia), len(c.tyre_idx)
        energy = dict(zip(ENERGY_NAMES, (float(e) for e in y[2 * n + nt + 2 :]), strict=True))
        balance = self.energy_balance(y0, y, energy)
        terms = [
            float(balance[key])
            for key in ("engine_work_j", "kinetic_change_j", "potential_change_j", "dissipated_j")
        ]
        scale = max(abs(v) for v in terms)
        residual = float(balance["residual_j"])
        speeds = y[n : 2 * n]
        if math.isfinite(residual) and np.all(np.isfinite(speeds)):
            if abs(residual) <= ENERGY_TOLERANCE * scale or scale == 0.0:
                return
        inertia = np.asarray(c.inertia, dtype=np.float64)
        r = np.asarray(ratios, dtype=np.float64)
        finite = np.where(np.isfinite(speeds), speeds, 0.0)
        rigid = float(np.sum(inertia * r * finite) / np.sum(inertia * r * r))
        deviation = 0.5 * inertia * (finite - r * rigid) ** 2
        deviation[~np.isfinite(speeds)] = np.inf
        where = int(np.argmax(deviation))
        elements = ", ".join(c.element_of_state.get(where, [])) or "?"
        body = self.net.inertias[where]
        share = abs(residual) / scale if scale else math.inf
        raise SimulationError(
            f"the simulation became unstable at t = {t:.6f} s: the energy balance fails by "
            f"{100 * share:.3g} % (engine work {terms[0]:.4g} J against kinetic + potential + "
            f"dissipated {terms[1] + terms[2] + terms[3]:.4g} J); {body.name} ({body.label}) "
            f"moves most against the rest of the driveline, at {speeds[where] / RPM:.0f} rpm; "
            f"elements attached: {elements}. Reduce the step (now {self.step_s:.3g} s) or "
            "check their parameters."
        )

    def _diverged(self, y_last: np.ndarray, t_last: float, limit: float) -> None:
        n = len(self.compiled.inertia)
        bad = [
            j
            for j in range(n)
            if not math.isfinite(y_last[j])
            or not math.isfinite(y_last[n + j])
            or abs(y_last[n + j]) > limit
        ]
        where = bad[0] if bad else 0
        elements = ", ".join(self.compiled.element_of_state.get(where, [])) or "?"
        inertia = self.net.inertias[where]
        raise SimulationError(
            f"the simulation diverged at t = {t_last:.6f} s: {inertia.name} ({inertia.label}) "
            f"left the physical range; elements attached: {elements}. Reduce the step (now "
            f"{self.step_s:.3g} s) or check their parameters."
        )

    def _result(
        self, rows, angles, energy, balance, status, scenario, wall, start
    ) -> SimulationResult:
        """The result of a run; ``start`` = (creep throttle, initial torque [N m], angle rate
        [Hz])."""
        from . import nonlinear_kernel as k

        creep, torque0, angle_rate = start

        n = len(self.compiled.inertia)
        names = self.net.inertia_names
        to_rpm = 1.0 / RPM
        return SimulationResult(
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
            angles_rad=angles,
            angle_rate_hz=angle_rate,
            metadata={
                "creep_throttle": creep,
                "initial_torque_nm": torque0,
                "network": self.net.name,
            },
        )

    def run(
        self,
        scenario: Scenario,
        rate_hz: float | None = 5120.0,
        record_angles: Sequence[str] = (),
        progress: Callable[[float, float], None] | None = None,
        angle_rate_hz: float = SAMPLE_RATE_HZ,
    ) -> SimulationResult:
        """Run ``scenario``: output rows every 1/``rate_hz`` s (every step if None), the angles
        of ``record_angles`` every 1/``angle_rate_hz`` s (the pickups' 51.2 kHz by default), both
        interpolated from the integrator's dense output. For long runs see :meth:`stream`."""
        chunks: list[SimulationChunk] = []
        summary = self.stream(
            scenario, chunks.append, rate_hz, record_angles, progress, angle_rate_hz, chunk_s=2.0
        )
        rows = np.concatenate([ch.rows for ch in chunks]) if chunks else np.zeros((0, 1))
        angles = {
            name: np.concatenate([ch.angles_rad[name] for ch in chunks]) if chunks else np.zeros(0)
            for name in record_angles
        }
        result = self._result(
            rows,
            angles,
            summary.energy_j,
            summary.energy_balance,
            {v: k for k, v in _STATUS.items()}.get(summary.status, -1),
            scenario,
            summary.wall_time_s,
            (
                summary.metadata["creep_throttle"],
                summary.metadata["initial_torque_nm"],
                angle_rate_hz,
            ),
        )
        return result

    # ---- energy ---------------------------------------------------------------------------
    def potential_energy(self, y: np.ndarray) -> float:
        """Stored energy of every spring, from closed forms (damper: quadrature of its curve): each
        element type's ``energy`` (:class:`torsion.model.elements.base.ElementType`)."""
        c = self.compiled
        n = len(c.inertia)
        total = 0.0
        for kind, rows in c.rows.items():
            energy = registry.element_type(kind).energy
            if energy is not None:
                total += energy(y, rows, n)
        return total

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


def warm_kernel() -> None:
    """Compile, or load from numba's cache, the integrator and the element and engine functions
    it calls, through a 10 ms run-up of the preset in 10th gear (the statics evaluate the
    right-hand side through the same integrator: one compiled signature)."""
    Simulator(ParameterSet.preset().with_load("full"), 10).run(
        Scenario(kind="run_up", end_time_s=0.01)
    )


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
    # imported here: multiprocessing is a fifth of a simulation's start-up imports (issue 29)
    from concurrent.futures import ProcessPoolExecutor

    from torsion.deploy import close_pool, pool_worker_start

    # workers ignore Ctrl-C (this process decides) and end with it
    pool = ProcessPoolExecutor(
        max_workers=min(workers, len(jobs)),
        initializer=pool_worker_start,
        initargs=(os.getpid(),),
    )
    try:
        results = list(pool.map(_batch_one, jobs))
    except BaseException as exc:
        close_pool(pool, interrupted=isinstance(exc, KeyboardInterrupt))
        raise
    close_pool(pool, interrupted=False)
    return results
