"""The linearized powertrain: the network's elements linearized at an operating point.

The study's 15-DOF linear model (section "Mechanism of powertrain torsional resonance") is not a
second hand-typed matrix here: it is the linearization of the same network elements the nonlinear
simulation uses, at an operating point:

- clutch: stuck while the mean transmitted torque is below its static capacity (flywheel and disc
  merge into one coordinate, reported under the flywheel), slipping otherwise (no coupling);
- damper: the tangent stiffness of its staged spring curve at the twist that carries the mean
  torque (the main stage under drive load), its viscous damping, and its hysteresis as an
  equivalent loss factor at a stated twist amplitude (harmonic balance);
- meshes: the mean mesh stiffness along the line of action, teeth in contact (backlash closed);
- tyres: the spring limit C_κ r²/(σ n²) of the relaxation-length model, with its series damping
  C_κ r²/(|v| n²) at the operating vehicle speed;
- rigid gear pairs and a stuck clutch are kinematic constraints, eliminated by a transformation
  θ = T q, so every inertia keeps its own-shaft coordinate in the results.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .elements import damper as el_damper
from .elements import registry
from .elements.base import LinearContext
from .elements.laws import maxwell_complex_stiffness
from .errors import NetworkError
from .network import Element, ResolvedNetwork

RPM = 2.0 * math.pi / 60.0  # rad/s per rpm


@dataclass(frozen=True)
class OperatingPoint:
    """Where the model is linearized.

    ``engine_speed`` [rad/s]; ``torque`` [N m] the mean torque the clutch transmits (positive in
    drive); ``damper_twist_amplitude`` [rad] the oscillation amplitude at which the damper's
    hysteresis is turned into an equivalent loss factor (default 1.9 deg, the study's resonance,
    reconstruction 1.3).
    """

    engine_speed: float
    torque: float
    damper_twist_amplitude: float = math.radians(1.9)


@dataclass
class Spring:
    """One compliant element, linearized: deformation = ``coupling`` · θ (full coordinates)."""

    name: str
    label: str
    group: str
    type: str
    coupling: np.ndarray
    stiffness: float
    damping: float = 0.0  # parallel viscous, in the deformation's units
    loss_factor: float = 0.0  # hysteretic (frequency-independent) loss factor
    series_damping: float = math.inf  # Maxwell damper in series (tyres)

    def complex_stiffness(self, omega: float) -> complex:
        k = maxwell_complex_stiffness(self.stiffness, self.series_damping, omega)
        return k * (1.0 + 1j * self.loss_factor) + 1j * omega * self.damping

    def loss_factor_at(self, omega: float) -> float:
        """Total loss factor at ``omega`` (viscous, hysteretic and Maxwell parts)."""
        eta = self.loss_factor
        if omega > 0:
            eta += self.damping * omega / self.stiffness
            if not math.isinf(self.series_damping):
                eta += self.stiffness / (omega * self.series_damping)
        return eta


@dataclass
class LinearModel:
    """M q̈ + C q̇ + K q = Tᵀ f with θ = T q; every array in SI."""

    network: ResolvedNetwork
    operating_point: OperatingPoint
    transform: np.ndarray  # (n_inertias, n_coordinates)
    coordinate_names: list[str]
    mass: np.ndarray  # reduced, diagonal
    stiffness: np.ndarray
    damping: np.ndarray  # viscous only
    springs: list[Spring]
    speed_ratios: np.ndarray  # steady speed of each inertia / engine speed
    vehicle_speed: float  # m/s
    states: dict[str, str] = field(default_factory=dict)  # e.g. {"clutch": "stuck"}

    @property
    def inertia_names(self) -> list[str]:
        return self.network.inertia_names

    @property
    def spring_names(self) -> list[str]:
        return [s.name for s in self.springs]

    def coupling_matrix(self) -> np.ndarray:
        return np.array([s.coupling for s in self.springs])

    def dynamic_stiffness(self, omega: float) -> np.ndarray:
        """Z(ω) = −ω² M + Tᵀ (Σ k_j*(ω) b_j b_jᵀ) T, reduced coordinates, complex."""
        b = self.coupling_matrix() @ self.transform
        k = np.array([s.complex_stiffness(omega) for s in self.springs])
        return (b.T * k) @ b - omega**2 * self.mass


def _speed_ratios(net: ResolvedNetwork, engine: int) -> np.ndarray:
    """Steady-rotation speed of each inertia relative to the engine (kinematics only)."""
    n = len(net.inertias)
    ratios = np.full(n, np.nan)
    ratios[engine] = 1.0
    links: list[tuple[int, int, float]] = []
    for e in net.elements:
        if len(e.nodes) != 2:
            continue
        # shafts, damper, tyres and a clutch at steady speed: no relative rotation
        speed_ratio = registry.element_type(e.type).speed_ratio
        factor = 1.0 if speed_ratio is None else speed_ratio(e)
        links.append((e.nodes[0], e.nodes[1], factor))
    changed = True
    while changed:
        changed = False
        for a, b, f in links:
            if np.isnan(ratios[b]) and not np.isnan(ratios[a]):
                ratios[b], changed = ratios[a] * f, True
            elif np.isnan(ratios[a]) and not np.isnan(ratios[b]):
                ratios[a], changed = ratios[b] / f, True
    return ratios


def _constraint_transform(n: int, constraints: list[tuple[int, int, float, str]]):
    """T with θ = T q for constraints θ_b = f θ_a. Each group's master is its lowest index."""
    root = list(range(n))
    factor = [1.0] * n  # θ_i = factor_i θ_root_i

    def find(i: int) -> tuple[int, float]:
        f = 1.0
        while root[i] != i:
            f *= factor[i]
            i = root[i]
        return i, f

    for a, b, f_ab, name in constraints:
        ra, fa = find(a)
        rb, fb = find(b)
        if ra == rb:
            if not math.isclose(fb, f_ab * fa, rel_tol=1e-9):
                raise NetworkError(
                    f"rigid constraint {name!r} closes a loop with an inconsistent ratio "
                    f"({fb:.6g} vs {f_ab * fa:.6g})"
                )
            continue
        # θ_b = f_ab θ_a  =>  fb θ_rb = f_ab fa θ_ra
        if ra < rb:
            root[rb], factor[rb] = ra, f_ab * fa / fb
        else:
            root[ra], factor[ra] = rb, fb / (f_ab * fa)
    masters = sorted({find(i)[0] for i in range(n)})
    column = {m: c for c, m in enumerate(masters)}
    t = np.zeros((n, len(masters)))
    for i in range(n):
        r, f = find(i)
        t[i, column[r]] = f
    return t, masters


def damper_operating_twist(e: Element, torque: float) -> float:
    """Twist [rad] of the staged damper spring that carries ``torque`` [N m] (static curve):
    :func:`torsion.model.elements.damper.operating_twist`."""
    return el_damper.operating_twist(e, torque)


def damper_stage(e: Element, twist: float) -> str:
    return el_damper.stage(e, twist)


def linearize(net: ResolvedNetwork, op: OperatingPoint) -> LinearModel:
    """The linear model of ``net`` at operating point ``op``: every element linearised by its
    type's hooks (:class:`torsion.model.elements.base.ElementType`): kinematic constraints
    first, then one spring per compliant element."""
    n = len(net.inertias)
    engine = net.places.get("engine_front", 0)
    constraints: list[tuple[int, int, float, str]] = []
    springs: list[Spring] = []
    states: dict[str, str] = {}
    for e in net.elements:
        constraint = registry.element_type(e.type).constraint
        if constraint is not None:
            factor, state = constraint(e, op.torque)
            if state is not None:
                states[e.name] = state
            if factor is not None:
                constraints.append((e.nodes[0], e.nodes[1], factor, e.name))
    ratios = _speed_ratios(net, engine)
    vehicle_speed = _vehicle_speed(net, op.engine_speed, ratios, 0.0)
    context = LinearContext(op.torque, op.damper_twist_amplitude, vehicle_speed, ratios)
    for e in net.elements:
        kind = registry.element_type(e.type)
        if kind.linearize is None:
            continue
        linear = kind.linearize(e, context)
        coupling = np.zeros(n)
        for node, coefficient in linear.coupling.items():
            coupling[node] = coefficient
        springs.append(
            Spring(
                e.name,
                e.label,
                e.group,
                e.type,
                coupling,
                linear.stiffness,
                linear.damping,
                linear.loss_factor,
                linear.series_damping,
            )
        )
        if linear.state is not None:
            states[e.name] = linear.state
    t, masters = _constraint_transform(n, constraints)
    inertia = np.array([i.inertia for i in net.inertias])
    b = np.array([s.coupling for s in springs]) @ t
    k = np.array([s.stiffness for s in springs])
    c = np.array([s.damping for s in springs])
    mass = (t.T * inertia) @ t
    return LinearModel(
        network=net,
        operating_point=op,
        transform=t,
        coordinate_names=[net.inertias[m].name for m in masters],
        mass=mass,
        stiffness=(b.T * k) @ b,
        damping=(b.T * c) @ b,
        springs=springs,
        speed_ratios=ratios,
        vehicle_speed=float(vehicle_speed),
        states=states,
    )


def _vehicle_speed(net: ResolvedNetwork, engine_speed, ratios: np.ndarray, default):
    """The vehicle speed [m/s] the elements set at ``engine_speed`` (the last tyre's), or
    ``default`` if none does."""
    speed = default
    for e in net.elements:
        hook = registry.element_type(e.type).vehicle_speed
        if hook is not None:
            speed = hook(e, engine_speed, ratios)
    return speed


@dataclass
class LinearSweep:
    """The linear models of one network at many operating points with the same constraints
    (clutch state), as arrays: what :func:`linearize` gives point by point, for a forced-response
    sweep without a Python loop. ``points`` index the sweep's operating points; per spring and
    point: ``stiffness``, parallel viscous ``damping``, hysteretic ``loss_factor`` and Maxwell
    ``series_damping`` (inf where none), shape (n_points, n_springs)."""

    network: ResolvedNetwork
    points: np.ndarray
    transform: np.ndarray  # (n_inertias, n_coordinates)
    mass: np.ndarray  # reduced
    coupling: np.ndarray  # (n_springs, n_coordinates): deformation = coupling · q
    stiffness: np.ndarray
    damping: np.ndarray
    loss_factor: np.ndarray
    series_damping: np.ndarray

    def complex_stiffness(self, omega: np.ndarray) -> np.ndarray:
        """k_j*(ω) per point and spring (:meth:`Spring.complex_stiffness`, vectorised)."""
        w = np.asarray(omega, dtype=float)[:, None]
        k, cs = self.stiffness, self.series_damping
        finite = np.isfinite(cs)
        z = 1j * w * np.where(finite, cs, 1.0)
        maxwell = np.where(finite, k * z / (k + z), k + 0j)
        return maxwell * (1.0 + 1j * self.loss_factor) + 1j * w * self.damping

    def dynamic_stiffness(self, omega: np.ndarray) -> np.ndarray:
        """Z(ω_p) = −ω_p² M + Bᵀ diag(k*(ω_p)) B per point, (n_points, m, m) complex."""
        w = np.asarray(omega, dtype=float)
        b = self.coupling
        z = (b.T * self.complex_stiffness(w)[:, None, :]) @ b
        return z - (w**2)[:, None, None] * self.mass


def damper_operating_twists(e: Element, torques: np.ndarray) -> np.ndarray:
    """:func:`damper_operating_twist` for many torques at once:
    :func:`torsion.model.elements.damper.operating_twists`."""
    return el_damper.operating_twists(e, torques)


def linearize_sweep(
    net: ResolvedNetwork,
    engine_speeds: np.ndarray,
    torques: np.ndarray,
    damper_twist_amplitude: float = math.radians(1.9),
) -> list[LinearSweep]:
    """The linear models of ``net`` at the operating points (``engine_speeds`` [rad/s],
    ``torques`` [N m]), grouped by clutch state (stuck points share one constraint transform):
    the same laws as :func:`linearize`, which gives each group's structure; the damper's tangent
    stiffness and hysteresis and the tyres' series damping are evaluated per point."""
    speeds = np.asarray(engine_speeds, dtype=float)
    torques = np.broadcast_to(np.asarray(torques, dtype=float), speeds.shape)
    # a clutch is stuck while the mean torque is below its static capacity (as in linearize)
    states = np.array(
        [np.abs(torques) < e["static_capacity"] for e in net.elements_of("clutch")]
    ).reshape(-1, len(speeds))
    keys = np.packbits(states, axis=0).T if len(states) else np.zeros((len(speeds), 1))
    groups = []
    for key in np.unique(keys, axis=0):
        points = np.flatnonzero(np.all(keys == key, axis=1))
        first = points[0]
        op = OperatingPoint(float(speeds[first]), float(torques[first]), damper_twist_amplitude)
        model = linearize(net, op)
        p = len(points)
        k = np.tile([sp.stiffness for sp in model.springs], (p, 1))
        c = np.tile([sp.damping for sp in model.springs], (p, 1))
        eta = np.tile([sp.loss_factor for sp in model.springs], (p, 1))
        cs = np.tile([sp.series_damping for sp in model.springs], (p, 1))
        vehicle_speed = _vehicle_speed(net, speeds[points], model.speed_ratios, np.zeros(p))
        by_name = {e.name: e for e in net.elements}
        columns = {"stiffness": k, "loss_factor": eta, "series_damping": cs}
        for j, spring in enumerate(model.springs):
            e = by_name[spring.name]
            sweep = registry.element_type(e.type).sweep
            if sweep is None:
                continue
            varying = sweep(e, torques[points], vehicle_speed, damper_twist_amplitude)
            for name, values in varying.items():
                columns[name][:, j] = values
        groups.append(
            LinearSweep(
                net,
                points,
                model.transform,
                model.mass,
                model.coupling_matrix() @ model.transform,
                k,
                c,
                eta,
                cs,
            )
        )
    return groups
