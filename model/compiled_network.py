"""The network packed for the compiled kernel: named tuples of plain arrays.

:func:`compile_network` packs a resolved network by its element types' registered hooks
(:mod:`torsion.model.elements.registry`): each simulated type gives a row of named slots
(``ElementType.kernel_row``), and the rows of one type become one
:class:`~torsion.model.elements.base.ElementRows` (``idx``, ``par``) of :class:`KernelNetwork`,
the kernel's ``net`` (numba types a named tuple's fields by name, at no cost per access).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from .elements import registry
from .elements.base import ElementRows
from .errors import ParameterError
from .network import ResolvedNetwork


class KernelNetwork(NamedTuple):
    """The kernel's network (:mod:`torsion.model.nonlinear_kernel`): the inertias [kg m²], one
    :class:`ElementRows` per simulated element type (the field is the type's name), the engine's
    front and rear inertias, and 1/inertia."""

    inertia: np.ndarray
    shaft: ElementRows
    mesh: ElementRows
    damper: ElementRows
    tyre: ElementRows
    road_load: ElementRows
    clutch: ElementRows
    engine_idx: np.ndarray
    inv_inertia: np.ndarray


# the simulated element types, in the order the kernel's right-hand side evaluates them
KERNEL_GROUPS = tuple(f for f in KernelNetwork._fields if f in registry.ELEMENT_TYPES)


@dataclass
class CompiledNetwork:
    """The network packed into the kernel's plain arrays: one :class:`ElementRows` per
    simulated element type in ``rows``, ``par`` rows in the named slots of that type's module
    (:mod:`torsion.model.elements`). ``<type>_idx`` and ``<type>_par`` name a type's arrays
    (``tyre_idx``, ``damper_par``, ...; ``road_idx``, ``road_par`` for ``road_load``)."""

    net: ResolvedNetwork
    inertia: np.ndarray
    rows: dict[str, ElementRows]
    engine_idx: np.ndarray
    element_of_state: dict[int, list[str]]

    def __getattr__(self, name: str):
        kind, _, part = name.rpartition("_")
        kind = {"road": "road_load"}.get(kind, kind)  # road_idx, road_par as before
        rows = self.__dict__.get("rows", {})
        if part in ("idx", "par") and kind in rows:
            return getattr(rows[kind], part)
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def kernel_net(self, without: tuple[str, ...] = ()) -> KernelNetwork:
        """The kernel's ``net`` (see :mod:`torsion.model.nonlinear_kernel`); ``without`` switches
        element types off (the statics have no ``"clutch"`` and no ``"road_load"``): their rows
        stay, zeroed, so that the network keeps its topology and its specialised kernel
        (:mod:`torsion.model.specialised_kernel`). A zeroed row of these types adds a torque and
        a power of exactly zero (no capacity, no shares; no lever, no force)."""
        groups = {}
        for kind, rows in self.rows.items():
            if kind in without:
                rows = ElementRows(rows.idx, np.zeros_like(rows.par))
            groups[kind] = rows
        return KernelNetwork(
            inertia=self.inertia,
            engine_idx=self.engine_idx,
            inv_inertia=1.0 / self.inertia,
            **groups,
        )


def compile_network(net: ResolvedNetwork, step_s: float) -> CompiledNetwork:
    """Pack ``net`` for the kernel; ``step_s`` sets the meshes' squeeze-film floor (the largest
    step the floor keeps stable, see :func:`torsion.model.elements.mesh.film_floor`)."""
    inertia = np.array([i.inertia for i in net.inertias])
    attached: dict[int, list[str]] = {}
    groups: dict[str, tuple[list, list]] = {kind: ([], []) for kind in KERNEL_GROUPS}
    for e in net.elements:
        for node in e.nodes:
            attached.setdefault(node, []).append(e.name)
        kind = registry.element_type(e.type)
        if kind.kernel_row is None:
            raise ParameterError(f"element {e.name!r}: {kind.not_simulated}")
        if kind.name not in groups:
            raise ParameterError(
                f"element {e.name!r}: type {kind.name!r} has a kernel row but no field in "
                "torsion.model.compiled_network.KernelNetwork (and no call in the kernel)"
            )
        nodes, rows = groups[e.type]
        nodes.append(e.nodes[0] if kind.single_node else e.nodes)
        rows.append(kind.kernel_row(e.values, [inertia[n] for n in e.nodes], step_s))
    if len(groups["clutch"][0]) > 1:
        raise ParameterError("the nonlinear simulation supports at most one clutch")
    if "engine_front" not in net.places:
        raise ParameterError(f"network {net.name!r}: [places] names no engine_front inertia")
    engine_idx = np.array(
        [net.places["engine_front"], net.places.get("engine_rear", net.places["engine_front"])],
        dtype=np.int64,
    )
    packed = {}
    for name, (nodes, rows) in groups.items():
        kind = registry.element_type(name)
        if kind.single_node:
            idx = np.array(nodes, dtype=np.int64)
        else:
            idx = np.array(nodes, dtype=np.int64).reshape(-1, 2)
        par = np.ascontiguousarray(np.array(rows, dtype=np.float64).reshape(-1, kind.width))
        packed[name] = ElementRows(idx, par)
    return CompiledNetwork(net, inertia, packed, engine_idx, attached)
