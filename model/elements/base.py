"""What an element type is: the component record every element module registers.

An element module (``shaft``, ``mesh``, ``damper``, ...) describes one type of network element
by an :class:`ElementType`: its parameter schema with SI units and defaults, the checks and
derived values of its resolved properties, its linearisation at an operating point, its kernel
row (named slots) and its stored energy. The registry (:mod:`torsion.model.elements.registry`)
holds one per type; the network's validation and resolution, the linear model and the kernel's
packing read it, so a new element is one module plus its registration.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np
from torsion.model.errors import NetworkError, ParameterError


@dataclass(frozen=True)
class Property:
    """One property of an element in a network file: its SI unit ("" for a plain number),
    whether the file must give it, and the value it takes otherwise (None: none)."""

    unit: str
    required: bool = False
    default: float | None = None


@dataclass(frozen=True)
class LinearContext:
    """What an element's linearisation sees: the mean transmitted ``torque`` [N m] (positive in
    drive), the damper's twist amplitude [rad] for its equivalent loss factor, the vehicle speed
    [m/s] and the steady speed ratio of every inertia to the engine."""

    torque: float
    damper_twist_amplitude: float
    vehicle_speed: float
    speed_ratios: np.ndarray


@dataclass(frozen=True)
class LinearSpring:
    """An element linearised as one spring: deformation = Σ ``coupling[node]`` θ_node (full
    coordinates), its stiffness, parallel viscous damping, hysteretic loss factor and Maxwell
    series damping (inf: none), and a state to report (``None``: none)."""

    coupling: dict[int, float]
    stiffness: float
    damping: float = 0.0
    loss_factor: float = 0.0
    series_damping: float = math.inf
    state: str | None = None


class ElementRows(NamedTuple):
    """The kernel's rows of one element type: ``idx`` the inertias of each row ([a, b], or a for
    a single-node type), ``par`` the rows of named slots (the type module's slot constants)."""

    idx: np.ndarray
    par: np.ndarray


@dataclass(frozen=True)
class ElementType:
    """One element type (a component), as its module registers it.

    Hooks (all optional; ``values`` are the resolved SI properties, ``where`` names the file
    and element for error messages, ``inertias`` the resolved inertias [kg m²] of the nodes):

    - ``check(props, where)``: checks of the file's properties beyond the schema;
    - ``derive(values, inertias, where)``: checks and derived values (e.g. damping from a
      damping ratio), in place;
    - ``speed_ratio(values)``: ω_to/ω_from at steady rotation (default 1, no relative speed);
    - ``vehicle_speed(values, nodes, engine_speed, speed_ratios)``: the vehicle speed [m/s]
      this element sets (the tyres);
    - ``constraint(values, torque)``: (θ_to/θ_from or None, state or None) of a kinematic
      link at the mean ``torque`` (a rigid gear, a stuck clutch);
    - ``linearize(values, nodes, context)``: its :class:`LinearSpring` (a compliant type);
    - ``sweep(values, torques, vehicle_speeds, amplitude)``: the spring's ``stiffness``,
      ``loss_factor`` and/or ``series_damping`` at many operating points (arrays), where they
      vary with the point (a forced-response sweep); missing columns are constant;
    - ``kernel_row(values, inertias, step_s)``: its row of ``width`` named slots in the
      compiled kernel (``None``: not simulated, :attr:`not_simulated` says why);
    - ``energy(y, rows, n)``: stored energy [J] of all rows of the type at state y.
    """

    name: str
    summary: str  # the properties in one line, for the network file's documentation
    properties: dict[str, Property]
    single_node: bool = False  # attached ``at`` one inertia instead of joining ``from``, ``to``
    check: Callable[..., None] | None = None
    derive: Callable[..., None] | None = None
    speed_ratio: Callable[..., float] | None = None
    vehicle_speed: Callable[..., Any] | None = None
    constraint: Callable[..., tuple[float | None, str | None]] | None = None
    linearize: Callable[..., LinearSpring] | None = None
    sweep: Callable[..., dict[str, np.ndarray]] | None = None
    kernel_row: Callable[..., list[float]] | None = None
    width: int = 0
    energy: Callable[..., float] | None = None
    not_simulated: str = ""
    defaults: dict[str, float] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        defaults = {k: p.default for k, p in self.properties.items() if p.default is not None}
        object.__setattr__(self, "defaults", defaults)

    @property
    def required(self) -> list[str]:
        return [k for k, p in self.properties.items() if p.required]

    @property
    def is_spring(self) -> bool:
        return self.linearize is not None

    def units(self) -> dict[str, str]:
        return {k: p.unit for k, p in self.properties.items()}


# ---- derived values several types share -----------------------------------------------------
def check_positive_stiffness(values: dict[str, float], where: str) -> None:
    if not values["stiffness"] > 0:
        raise ParameterError(f"{where}: stiffness must be positive, found {values['stiffness']}")


def damping_from_ratio(values: dict[str, float], mass: Callable[[], float], where: str) -> None:
    """``damping`` = 2 ζ √(k m) from a ``damping_ratio`` ζ (removed from ``values``), m the
    reduced inertia or mass ``mass()`` the element's spring sees; then ``damping`` 0 if none."""
    if "damping_ratio" in values:
        zeta = values.pop("damping_ratio")
        if "damping" in values:
            raise NetworkError(f"{where}: give 'damping' or 'damping_ratio', not both")
        values["damping"] = 2.0 * zeta * math.sqrt(values["stiffness"] * mass())
    values.setdefault("damping", 0.0)


def check_one_radius_or_ratio(props: dict[str, Any], where: str) -> None:
    """A gear pair gives its second base radius or its ratio, exactly one."""
    if ("ratio" in props) == ("base_radius_to" in props):
        raise NetworkError(f"{where}: give exactly one of 'ratio' and 'base_radius_to'")
    if "base_radius_to" in props and "base_radius_from" not in props:
        raise NetworkError(f"{where}: 'base_radius_to' needs 'base_radius_from'")


def derive_gear_radii(values: dict[str, float], where: str) -> None:
    """The second base radius from ``ratio`` (ω_from/ω_to = r_to/r_from), and ``ratio`` from the
    two radii; both radii positive."""
    if "ratio" in values:
        if not values["ratio"] > 0:
            raise ParameterError(f"{where}: ratio must be positive, found {values['ratio']}")
        if "base_radius_from" not in values:
            values["base_radius_from"] = 1.0
        values["base_radius_to"] = values["base_radius_from"] * values["ratio"]
    for key in ("base_radius_from", "base_radius_to"):
        if not values[key] > 0:
            raise ParameterError(f"{where}: {key} must be positive, found {values[key]} m")
    values["ratio"] = values["base_radius_to"] / values["base_radius_from"]


def gear_speed_ratio(values: dict[str, float]) -> float:
    """ω_to/ω_from of a gear pair."""
    return 1.0 / values["ratio"]


def two_node_coupling(nodes: tuple[int, ...]) -> dict[int, float]:
    """Deformation θ_from − θ_to."""
    return {nodes[0]: 1.0, nodes[1]: -1.0}
