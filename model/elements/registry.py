"""The registry of element types: one :class:`~torsion.model.elements.base.ElementType` per
type name, in the order the network file's documentation lists them.

A new element type is a module with its ``ELEMENT`` (schema and units, NumPy law,
linearisation, kernel slots and row, compiled law, energy) and one line in :data:`MODULES`
below; ``docs/model.md`` ("A new element") says what else a simulated one needs.
"""

from __future__ import annotations

from torsion.model.errors import NetworkError

from . import clutch, damper, ground_spring, mesh, rigid_gear, road, shaft, tyre
from .base import ElementType

MODULES = (shaft, mesh, rigid_gear, clutch, damper, tyre, ground_spring, road)
ELEMENT_TYPES: dict[str, ElementType] = {}


def register(element: ElementType) -> ElementType:
    """Add ``element`` to the registry (its name must be new)."""
    if element.name in ELEMENT_TYPES:
        raise ValueError(f"element type {element.name!r} is registered twice")
    ELEMENT_TYPES[element.name] = element
    return element


def unregister(name: str) -> None:
    """Remove a registered type (tests register purpose-made ones)."""
    ELEMENT_TYPES.pop(name, None)


def element_type(name: str, where: str = "") -> ElementType:
    """The registered type ``name``; a :class:`NetworkError` naming ``where`` if none."""
    try:
        return ELEMENT_TYPES[name]
    except (KeyError, TypeError):
        raise NetworkError(
            f"{where}: unknown type {name!r}; expected one of {', '.join(ELEMENT_TYPES)}"
        ) from None


def spring_types() -> tuple[str, ...]:
    """The compliant types: each is one labelled spring in the linear model."""
    return tuple(name for name, e in ELEMENT_TYPES.items() if e.is_spring)


def single_node_types() -> tuple[str, ...]:
    """The types attached ``at`` one inertia rather than joining two."""
    return tuple(name for name, e in ELEMENT_TYPES.items() if e.single_node)


for _module in MODULES:
    register(_module.ELEMENT)
