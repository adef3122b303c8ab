"""Torsional networks: inertias joined by elements, described in TOML.

A driveline is a network of inertias (each in its own shaft's coordinate) joined by elements
(after Modelica's Mechanics.Rotational: components joined at flanges):

=============  ===========================================================================
type           properties (a parameter key or a literal quantity, e.g. ``"1e5 Nm/rad"``)
=============  ===========================================================================
shaft          stiffness [N m/rad]; damping [N m s/rad] or damping_ratio; cardan_angle [rad]
mesh           stiffness [N/m] on the line of action; base_radius_from and base_radius_to
               [m] (or ratio = to/from speed ratio); backlash; damping or damping_ratio;
               teeth_from; contact ratios
rigid_gear     a kinematic constraint: base_radius_from/base_radius_to or ratio
clutch         static_capacity [N m]; kinetic_ratio; stick_speed_band [rad/s]
damper         the staged clutch damper: pre/main/stop stiffness, drive/coast angles,
               hysteresis per stage, smoothing, viscous_damping
tyre           slip_stiffness [N], relaxation_length [m], radius [m], coordinate_ratio
ground_spring  ``at`` one inertia: stiffness [N m/rad], damping [N m s/rad]
road_load      ``at`` the vehicle inertia: mass, radius, coordinate_ratio, rolling resistance,
               drag coefficient, frontal area, air density, grade (driving resistance)
=============  ===========================================================================

Each type's schema (properties, SI units, required ones, defaults), checks and derived values are
its module's :class:`~torsion.model.elements.base.ElementType`, read from the registry
(:mod:`torsion.model.elements.registry`; the recipe of a new type: ``docs/model.md``).

Inertias give ``inertia`` [kg m²], or ``vehicle_mass`` + ``radius`` (+ ``coordinate_ratio``)
for a vehicle's translational mass seen at a shaft. Branches are the normal case; a user models
another driveline (a 4×2 tractor, a bus) by writing another network file. ``[places]`` names the
inertias the workbench's measurement places and excitations refer to.
"""

from __future__ import annotations

import re
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np

from .elements import registry
from .elements.laws import vehicle_equivalent_inertia
from .errors import NetworkError, ParameterError
from .params import ParameterSet
from .units import UnitError, quantity_to_si

# Every element type's schema (units, required, defaults), checks and derived values come from its
# module, through the registry (torsion.model.elements.registry).
# Element types attached to one inertia (``at``) rather than joining two.
SINGLE_NODE_TYPES = registry.single_node_types()
_INERTIA_PROPS = {
    "inertia": "kg*m^2",
    "vehicle_mass": "kg",
    "radius": "m",
    "coordinate_ratio": "",
}
# Compliant element types: each is one labelled spring in the linear model.
SPRING_TYPES = registry.spring_types()


@dataclass(frozen=True)
class InertiaSpec:
    name: str
    label: str
    props: dict[str, Any]


@dataclass(frozen=True)
class ElementSpec:
    type: str
    name: str
    label: str
    group: str
    nodes: tuple[str, ...]  # (from, to) or (at,) for a ground spring
    props: dict[str, Any]


@dataclass
class Inertia:
    """An inertia resolved to SI at one gear and load."""

    name: str
    label: str
    inertia: float  # kg m²
    index: int


_RESOLVE_CACHE: dict[tuple, ResolvedNetwork] = {}  # see Network.resolve


@dataclass
class Element:
    """An element resolved to SI at one gear and load: ``values`` holds its properties."""

    type: str
    name: str
    label: str
    group: str
    nodes: tuple[int, ...]
    values: dict[str, float] = field(default_factory=dict)

    def __getitem__(self, key: str) -> float:
        return self.values[key]


@dataclass
class ResolvedNetwork:
    """The network with every property in SI at one gear and load."""

    name: str
    inertias: list[Inertia]
    elements: list[Element]
    places: dict[str, int]
    gear: int | None

    @property
    def inertia_names(self) -> list[str]:
        return [i.name for i in self.inertias]

    def index(self, name_or_place: str) -> int:
        if name_or_place in self.places:
            return self.places[name_or_place]
        for i in self.inertias:
            if i.name == name_or_place:
                return i.index
        raise NetworkError(
            f"network {self.name!r} has no inertia or place {name_or_place!r}; "
            f"inertias: {', '.join(self.inertia_names)}; places: {', '.join(self.places)}"
        )

    def element(self, name: str) -> Element:
        for e in self.elements:
            if e.name == name:
                return e
        raise NetworkError(f"network {self.name!r} has no element {name!r}")

    def elements_of(self, *types: str) -> list[Element]:
        return [e for e in self.elements if e.type in types]


class Network:
    """A torsional network description (TOML), resolved against a parameter set on demand."""

    def __init__(
        self,
        name: str,
        inertias: list[InertiaSpec],
        elements: list[ElementSpec],
        places: Mapping[str, str],
        meta: Mapping[str, Any],
        origin: str,
    ):
        self.name = name
        self.inertias = inertias
        self.elements = elements
        self.places = dict(places)
        self.meta = dict(meta)
        self.origin = origin
        self._validate()

    @classmethod
    def from_toml(cls, path: str | Path) -> Network:
        path = Path(path)
        try:
            data = tomllib.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            raise NetworkError(f"network file {path} does not exist") from None
        except tomllib.TOMLDecodeError as exc:
            raise NetworkError(f"{path}: malformed TOML: {exc}") from None
        return cls.from_dict(data, str(path))

    @classmethod
    def preset(cls, name: str) -> Network:
        files = resources.files("torsion.model.presets")
        candidate = files / f"{name}.network.toml"
        if not re.fullmatch(r"[A-Za-z0-9_]+", name) or not candidate.is_file():
            raise NetworkError(f"unknown network preset {name!r}")
        with resources.as_file(candidate) as path:
            return cls.from_toml(path)

    @classmethod
    def for_parameters(cls, params: ParameterSet) -> Network:
        """The network a parameter set names in ``[meta] network`` (a preset name or a path)."""
        ref = params.meta.get("network")
        if not ref:
            raise NetworkError(f'{params.origin}: [meta] names no network (network = "...")')
        candidate = Path(str(ref))
        if candidate.suffix == ".toml":
            if not candidate.is_absolute():
                candidate = Path(params.origin).parent / candidate
            return cls.from_toml(candidate)
        return cls.preset(str(ref))

    @classmethod
    def from_dict(cls, data: Mapping[str, Any], origin: str) -> Network:
        meta = dict(data.get("network", {}))
        name = str(meta.get("name", Path(origin).stem))
        inertias = []
        for n, raw in enumerate(data.get("inertia", []), start=1):
            where = f"{origin}: inertia #{n}"
            if not isinstance(raw, Mapping) or "name" not in raw:
                raise NetworkError(f"{where}: needs a name")
            props = {k: v for k, v in raw.items() if k not in ("name", "label")}
            unknown = set(props) - set(_INERTIA_PROPS)
            if unknown:
                raise NetworkError(f"{where} ({raw['name']}): unknown field(s) {sorted(unknown)}")
            if ("inertia" in props) == ("vehicle_mass" in props):
                raise NetworkError(
                    f"{where} ({raw['name']}): give either 'inertia' or 'vehicle_mass' + 'radius'"
                )
            inertias.append(InertiaSpec(str(raw["name"]), str(raw.get("label", "")), props))
        elements = [
            _element_spec(raw, f"{origin}: element #{n}", n)
            for n, raw in enumerate(data.get("element", []), start=1)
        ]
        places = {str(k): str(v) for k, v in data.get("places", {}).items()}
        return cls(name, inertias, elements, places, meta, origin)

    def _validate(self) -> None:
        names = [i.name for i in self.inertias]
        if not names:
            raise NetworkError(f"{self.origin}: the network has no inertias")
        dup = {n for n in names if names.count(n) > 1}
        if dup:
            raise NetworkError(f"{self.origin}: inertia name(s) used twice: {sorted(dup)}")
        enames = [e.name for e in self.elements]
        dup = {n for n in enames if enames.count(n) > 1}
        if dup:
            raise NetworkError(f"{self.origin}: element name(s) used twice: {sorted(dup)}")
        known = set(names)
        for e in self.elements:
            for node in e.nodes:
                if node not in known:
                    raise NetworkError(
                        f"{self.origin}: element {e.name!r} joins unknown inertia {node!r}"
                    )
            if len(e.nodes) == 2 and e.nodes[0] == e.nodes[1]:
                raise NetworkError(
                    f"{self.origin}: element {e.name!r} joins {e.nodes[0]} to itself"
                )
        for place, node in self.places.items():
            if node not in known:
                raise NetworkError(f"{self.origin}: place {place!r} names unknown inertia {node!r}")
        # Every inertia must be reachable: an isolated inertia is almost always a typo.
        adjacency = {n: set() for n in names}
        for e in self.elements:
            if len(e.nodes) == 2:
                adjacency[e.nodes[0]].add(e.nodes[1])
                adjacency[e.nodes[1]].add(e.nodes[0])
        seen, stack = set(), [names[0]]
        while stack:
            n = stack.pop()
            if n not in seen:
                seen.add(n)
                stack.extend(adjacency[n] - seen)
        lonely = [n for n in names if n not in seen]
        if lonely:
            raise NetworkError(
                f"{self.origin}: inertia(s) {lonely} are not connected to {names[0]} by any element"
            )

    # ---- resolution ------------------------------------------------------------------------
    def parameter_keys(self) -> set[str]:
        """Every parameter key the network refers to (strings that are not literal quantities)."""
        keys = set()
        for spec in [*self.inertias, *self.elements]:
            for v in spec.props.values():
                if isinstance(v, str) and not re.match(r"^\s*[-+.\d]", v):
                    keys.add(v)
        return keys

    def resolve(self, params: ParameterSet, gear: int | None = None) -> ResolvedNetwork:
        """Every property in SI for ``gear`` (per-gear parameters take that gear's value).

        Cached per parameter set: the values of the keys the network refers to and the gear
        (a sweep over gears and loads resolves each case once; the unit checks are the cost).
        Each call returns its own copy, so a caller may change it."""
        import dataclasses

        keys = sorted(self.parameter_keys())
        fingerprint = [gear]
        for key in keys:
            p = params._parameters.get(key)
            if p is None:
                fingerprint.append((key, None))
                continue
            value = p.value
            value = value.tobytes() if isinstance(value, np.ndarray) else float(value)
            fingerprint.append((key, p.si_unit, p.per, value))
        fingerprint = (self._fingerprint(), tuple(fingerprint))
        cache = _RESOLVE_CACHE
        hit = cache.get(fingerprint)
        if hit is None:
            hit = self._resolve(params, gear)
            if len(cache) >= 256:
                cache.pop(next(iter(cache)))
            cache[fingerprint] = hit
        return ResolvedNetwork(
            hit.name,
            list(hit.inertias),
            [dataclasses.replace(e, values=dict(e.values)) for e in hit.elements],
            dict(hit.places),
            hit.gear,
        )

    def _fingerprint(self) -> str:
        """The description's content (two Network objects read from one file are equal)."""
        if "_content" not in self.__dict__:
            specs = [
                (type(spec).__name__, repr(sorted(vars(spec).items(), key=lambda kv: kv[0])))
                for spec in [*self.inertias, *self.elements]
            ]
            self._content = repr((self.name, specs, sorted(self.places.items())))
        return self._content

    def _resolve(self, params: ParameterSet, gear: int | None = None) -> ResolvedNetwork:
        if gear is None and any(
            params.parameter(k).per == "gear" for k in self.parameter_keys() if k in params
        ):
            raise ParameterError("a gear is needed: this network has per-gear values (--gear N)")
        index = {spec.name: n for n, spec in enumerate(self.inertias)}
        inertias = []
        for n, spec in enumerate(self.inertias):
            where = f"{self.origin}: inertia {spec.name}"
            v = {
                k: _resolve(val, _INERTIA_PROPS[k], params, gear, where, k)
                for k, val in spec.props.items()
            }
            if "inertia" in v:
                value = v["inertia"]
            else:
                if "radius" not in v:
                    raise NetworkError(f"{where}: vehicle_mass needs 'radius'")
                value = vehicle_equivalent_inertia(
                    v["vehicle_mass"], v["radius"], v.get("coordinate_ratio", 1.0)
                )
            if not value > 0:
                raise ParameterError(f"{where}: inertia must be positive, found {value} kg m^2")
            inertias.append(Inertia(spec.name, spec.label, float(value), n))
        resolved = []
        for spec in self.elements:
            where = f"{self.origin}: element {spec.name}"
            kind = registry.element_type(spec.type, where)
            values = {
                k: _resolve(val, kind.properties[k].unit, params, gear, where, k)
                for k, val in spec.props.items()
            }
            for k, default in kind.defaults.items():
                values.setdefault(k, default)
            nodes = tuple(index[n] for n in spec.nodes)
            if kind.derive is not None:
                kind.derive(values, [inertias[n].inertia for n in nodes], where)
            resolved.append(Element(spec.type, spec.name, spec.label, spec.group, nodes, values))
        places = {p: index[n] for p, n in self.places.items()}
        return ResolvedNetwork(self.name, inertias, resolved, places, gear)


def _resolve(
    raw: Any, si_unit: str, params: ParameterSet, gear: int | None, where: str, prop: str
) -> float:
    where = f"{where}, {prop}"
    if isinstance(raw, bool):
        raise NetworkError(f"{where}: expected a parameter key or a quantity, found a boolean")
    if isinstance(raw, int | float):
        if si_unit:
            raise NetworkError(f"{where}: {raw!r} has no unit; expected a quantity in {si_unit}")
        return float(raw)
    if not isinstance(raw, str):
        raise NetworkError(f"{where}: expected a parameter key or a quantity, found {raw!r}")
    if re.match(r"^\s*[-+.\d]", raw):
        try:
            value, _ = quantity_to_si(raw, si_unit)
        except UnitError as exc:
            raise NetworkError(f"{where}: {exc}") from None
        return value
    p = params.parameter(raw)
    from .units import same_dimension

    if not same_dimension(p.si_unit, si_unit):
        raise ParameterError(
            f"{p.origin}: key {raw!r} is in {p.si_unit or 'no unit'}, but {where} needs "
            f"{si_unit or 'a plain number'}"
        )
    value = params.value(raw, gear)
    if isinstance(value, np.ndarray):
        raise ParameterError(f"{where}: {raw!r} is a list; expected one value")
    return float(value)


def _element_spec(raw: Any, where: str, n: int) -> ElementSpec:
    """One ``[[element]]`` table checked against its type's schema (the registry)."""
    kind = registry.element_type(raw.get("type") if isinstance(raw, Mapping) else None, where)
    ename = str(raw.get("name", f"{kind.name}{n}"))
    if kind.single_node:
        if "at" not in raw:
            raise NetworkError(f"{where} ({ename}): a {kind.name} needs 'at'")
        nodes = (str(raw["at"]),)
    else:
        if "from" not in raw or "to" not in raw:
            raise NetworkError(f"{where} ({ename}): needs 'from' and 'to' inertias")
        nodes = (str(raw["from"]), str(raw["to"]))
    props = {
        k: v
        for k, v in raw.items()
        if k not in ("type", "name", "label", "group", "from", "to", "at")
    }
    unknown = set(props) - set(kind.properties)
    if unknown:
        raise NetworkError(
            f"{where} ({ename}): unknown propert(ies) {sorted(unknown)} for a {kind.name}; "
            f"allowed: {', '.join(kind.properties)}"
        )
    missing = [p for p in kind.required if p not in props]
    if missing:
        raise NetworkError(f"{where} ({ename}): missing propert(ies) {missing}")
    if kind.check is not None:
        kind.check(props, f"{where} ({ename})")
    return ElementSpec(
        kind.name, ename, str(raw.get("label", "")), str(raw.get("group", kind.name)), nodes, props
    )
