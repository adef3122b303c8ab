"""The kernel specialised to a network's topology: generated source, compiled and cached (issue 29).

The generic kernel (:mod:`torsion.model.nonlinear_kernel`) loops over each element type's rows
and gathers every inertia through the rows' index arrays (``net.shaft.idx[i, 0]``), sums the
torques in a buffer and builds each RK4 stage's state in another, so the compiler keeps every
value in memory. This module writes the right-hand side of one network **topology** as straight
Python source -- one block per element row, the inertias' indices as constants, the stage
state's angles and speeds and the torques as local variables (no gathers, no torque or stage
buffer) -- and compiles it with the generic integrator's own source
(:func:`~torsion.model.nonlinear_kernel.integrate`, copied unchanged: only its ``_stage_rhs``
and ``_sizes`` are this network's).

A call spills every live register, so the calls come first, while few values are live: the
engine's table look-ups, each damper's spring curve and friction tanh, each mesh's law
(:func:`torsion.model.elements.mesh.row_law`: one compiled copy for every mesh, not one inlined
per mesh, for the cold compile). The torques are then summed in the generic kernel's order.

The topology (:func:`topology`) is what the generated source depends on: the number of
inertias, each element row's inertias and which shafts have a cardan joint, not the parameter
values: the sixteen gears and both loads of the study's truck share one compiled kernel. The
source is written once to a file named by a hash of itself and of the element, engine and
kernel sources it inlines (:func:`kernel_module`), in the folder
:func:`torsion.deploy.generated_kernel_dir` gives, imported from there and compiled with
``cache=True``: a second process loads the compiled kernel from numba's cache. The parameters
stay in the ``net`` arrays.

The two kernels agree to rounding (``tests/model/test_specialised_kernel.py``). When no folder
is writable, the generic kernel runs.
"""

from __future__ import annotations

import hashlib
import importlib.util
import inspect
import os
import sys
from pathlib import Path

import numpy as np

from .elements import clutch, damper, road, shaft, tyre

# the version of the generated source's layout (part of the file's hash)
LAYOUT = 2
_MODULES: dict[tuple, object] = {}


def topology(net) -> tuple:
    """What the generated kernel of ``net`` (a :class:`~torsion.model.compiled_network.
    KernelNetwork`) depends on: the counts, each row's inertias and which shafts have a cardan
    joint (a non-zero angle)."""
    sp = net.shaft.par
    cardans = tuple(bool(sp[i, shaft.CARDAN_ANGLE] != 0.0) for i in range(sp.shape[0]))
    return (
        int(net.inertia.shape[0]),
        _pairs(net.shaft.idx),
        cardans,
        _pairs(net.mesh.idx),
        _pairs(net.damper.idx),
        _pairs(net.tyre.idx),
        tuple(int(a) for a in net.road_load.idx),
        _pairs(net.clutch.idx),
        (int(net.engine_idx[0]), int(net.engine_idx[1])),
    )


def _pairs(idx) -> tuple:
    return tuple((int(a), int(b)) for a, b in np.asarray(idx).reshape(-1, 2))


# ---- the generated right-hand side ----------------------------------------------------------
def _shaft_block(i: int, a: int, b: int, cardan: bool) -> list[str]:
    k, c = f"sp[{i}, {shaft.STIFFNESS}]", f"sp[{i}, {shaft.DAMPING}]"
    lines = [f"# shaft {i}: {a} -> {b}"]
    if cardan:
        lines += [
            f"delta, ratio = tabulated_cardan(th{a}, sp, {i})",
            f"rate = w{a} * ratio - w{b}",
            f"tq = {k} * (th{a} + delta - th{b}) + {c} * rate",
            f"T{a} -= tq * ratio",
        ]
    else:
        lines += [
            f"rate = w{a} - w{b}",
            f"tq = {k} * (th{a} - th{b}) + {c} * rate",
            f"T{a} -= tq",
        ]
    return [*lines, f"T{b} += tq", f"p_visc += {c} * rate * rate"]


def _mesh_call(i: int, a: int, b: int, rows: int) -> list[str]:
    """Mesh row ``i``'s law (:func:`torsion.model.elements.mesh.row_law`, a call: one compiled
    copy for every mesh), made before the other rows' values are live."""
    return [
        f"# mesh {i}: {a} -> {b}, its law",
        f"taken{i}, given{i}, contact{i}, squeeze{i} = mesh_row(",
        f"    th{a}, th{b}, w{a}, w{b}, mp, {_row_index(i, rows, 'mp')}",
        ")",
    ]


def _mesh_block(i: int, a: int, b: int) -> list[str]:
    return [
        f"# mesh {i}: {a} -> {b}",
        f"p_mesh += contact{i}",
        f"p_mesh += squeeze{i}",
        f"T{a} -= taken{i}",
        f"T{b} += given{i}",
    ]


def _row_index(i: int, rows: int, par: str) -> str:
    """Row ``i`` of ``rows`` as an expression numba types as an integer, not as the literal
    ``i`` (a compiled law called with a literal is compiled again for each value)."""
    return f"{par}.shape[0] - {rows - i}"


def _damper_call(i: int, a: int, b: int, rows: int) -> list[str]:
    """Damper row ``i``'s calls (its spring curve and the friction's tanh): made before the
    other rows' values are live (a call spills every live register)."""
    return [
        f"# damper {i}: {a} -> {b}, its calls",
        f"phi{i} = th{a} - th{b}",
        f"rate{i} = w{a} - w{b}",
        f"spring{i}, _, height = spring(phi{i}, dp, {_row_index(i, rows, 'dp')})",
        f"x = rate{i} * dp[{i}, {damper.INV_SPEED_SCALE}]",
        "if x > 20.0:",
        "    sign = 1.0",
        "elif x < -20.0:",
        "    sign = -1.0",
        "else:",
        "    sign = math.tanh(x)",
        f"friction{i} = 0.5 * height * sign",
    ]


def _damper_block(i: int, a: int, b: int) -> list[str]:
    return [
        f"# damper {i}: {a} -> {b}",
        f"c = dp[{i}, {damper.VISCOUS_DAMPING}]",
        f"tq = spring{i} + friction{i} + c * rate{i}",
        f"T{a} -= tq",
        f"T{b} += tq",
        f"v_damper += c * rate{i} * rate{i}",
        f"p_hyst += friction{i} * rate{i}",
        f"twist = phi{i}",
    ]


def _tyre_block(i: int, a: int, b: int, n: int) -> list[str]:
    t = tyre
    return [
        f"# tyre {i}: {a} -> {b}",
        f"lever = tp[{i}, {t.LEVER}]",
        f"inv_sigma = tp[{i}, {t.INV_RELAXATION}]",
        f"u = y[{2 * n + i}] + coef * slope[{2 * n + i}]",
        f"v = w{b} * lever",
        f"force = tp[{i}, {t.FORCE_PER_SLIP}] * u",
        f"dy[{2 * n + i}] = lever * (w{a} - w{b}) - abs(v) * u * inv_sigma",
        f"T{a} -= force * lever",
        f"T{b} += force * lever",
        "p_tyre += force * abs(v) * u * inv_sigma",
    ]


def _road_block(i: int, a: int) -> list[str]:
    r = road
    return [
        f"# road load {i}: at {a}",
        f"lever = rp[{i}, {r.LEVER}]",
        f"v = w{a} * lever",
        f"rolling = rp[{i}, {r.ROLLING_FORCE}] * (2.0 * smooth_step(v, 100.0) - 1.0)",
        f"f = rolling + rp[{i}, {r.GRADE_FORCE}] + rp[{i}, {r.DRAG}] * v * abs(v)",
        f"T{a} -= f * lever",
        "p_road += f * v",
    ]


def _engine_call(a: int, n: int, nt: int) -> list[str]:
    """The engine torque (its table look-ups are calls): first, like the dampers' calls."""
    lag, load = 2 * n + nt, 2 * n + nt + 1
    return [
        "# the engine, its calls",
        f"dy[{lag}] = 0.0",
        f"dy[{load}] = 0.0",
        "front = 0.0",
        "rear = 0.0",
        "total_engine = 0.0",
        "if engine_on:",
        f"    omega_charge = w{a}",
        "    load = throttle",
        "    if charge_lag > 0.0:",
        f"        omega_charge = y[{lag}] + coef * slope[{lag}]",
        f"        load = y[{load}] + coef * slope[{load}]",
        "        inv_lag = 1.0 / charge_lag",
        f"        dy[{lag}] = (w{a} - omega_charge) * inv_lag",
        f"        dy[{load}] = (throttle - load) * inv_lag",
        "    front, rear = engine_torque(",
        f"        th{a}, omega_charge, 0.0, load, eng.angle_step, eng.speed_grid, eng.load_grid,",
        "        eng.cells, eng.cell_kinematics, eng.coefficients, eng.speed_inv_step,",
        "    )",
        "    total_engine = front + rear",
    ]


def _engine_block(a: int, b: int) -> list[str]:
    return [
        "# the engine",
        "if engine_on:",
        f"    T{a} += front",
        f"    T{b} += rear",
        f"    p_engine += front * w{a} + rear * w{b}",
    ]


def _clutch_block(a: int, b: int) -> list[str]:
    c = clutch
    return [
        f"# clutch: {a} -> {b}",
        "if clutch_mode == 0.0:  # stuck",
        f"    clutch_torque = cp[0, {c.SHARE_TO}] * T{a} - cp[0, {c.SHARE_FROM}] * T{b}",
        "else:",
        f"    clutch_torque = cp[0, {c.CAPACITY}] * cp[0, {c.KINETIC_RATIO}] * clutch_mode",
        f"    p_clutch += clutch_torque * (w{a} - w{b})",
        f"T{a} -= clutch_torque",
        f"T{b} += clutch_torque",
    ]


def _loads(states, n: int) -> list[str]:
    """The stage state's angles and speeds of the inertias ``states`` into their locals."""
    lines = []
    for j in states:
        lines += [
            f"th{j} = y[{j}] + coef * slope[{j}]",
            f"w{j} = y[{n + j}] + coef * slope[{n + j}]",
        ]
    return lines


def rhs_source(topo: tuple) -> str:
    """``_stage_rhs`` (the generic kernel's signature) for topology ``topo``.

    The calls come first (the engine's table look-ups, the dampers' spring curve and tanh),
    while few values are live, their results kept in locals; then the other inertias' states
    are read and the torques summed in the generic kernel's order (each inertia's external
    torque, shafts, meshes, dampers, tyres, road loads, engine, clutch), so that the sums are
    the generic kernel's."""
    n, shafts, cardans, meshes, dampers, tyres, roads, clutches, engine = topo
    nt = len(tyres)
    body = ["sp = net.shaft.par", "mp = net.mesh.par", "dp = net.damper.par"]
    body += ["tp = net.tyre.par", "rp = net.road_load.par", "cp = net.clutch.par"]
    body += ["inv = net.inv_inertia"]
    early = sorted({engine[0], *(j for pair in dampers + meshes for j in pair)})
    body += _loads(early, n)
    body += _engine_call(engine[0], n, nt)
    for i, (a, b) in enumerate(dampers):
        body += _damper_call(i, a, b, len(dampers))
    for i, (a, b) in enumerate(meshes):
        body += _mesh_call(i, a, b, len(meshes))
    body += _loads([j for j in range(n) if j not in early], n)
    body += [f"T{j} = external[{j}]" for j in range(n)]
    body += ["p_visc = 0.0", "p_mesh = 0.0", "v_damper = 0.0", "p_hyst = 0.0", "twist = 0.0"]
    body += ["p_tyre = 0.0", "p_road = 0.0", "p_engine = 0.0"]
    body += ["clutch_torque = 0.0", "p_clutch = 0.0"]
    for i, ((a, b), cardan) in enumerate(zip(shafts, cardans, strict=True)):
        body += _shaft_block(i, a, b, cardan)
    for i, (a, b) in enumerate(meshes):
        body += _mesh_block(i, a, b)
    body.append("p_visc += p_mesh")
    for i, (a, b) in enumerate(dampers):
        body += _damper_block(i, a, b)
    body.append("p_visc += v_damper")
    for i, (a, b) in enumerate(tyres):
        body += _tyre_block(i, a, b, n)
    for i, a in enumerate(roads):
        body += _road_block(i, a)
    body += _engine_block(*engine)
    for a, b in clutches:
        body += _clutch_block(a, b)
    body += [f"p_engine += external[{j}] * w{j}" for j in range(n)]
    for j in range(n):
        body += [f"dy[{j}] = w{j}", f"dy[{n + j}] = T{j} * inv[{j}]"]
    base = 2 * n + nt + 2
    for k, name in enumerate(("p_engine", "p_clutch", "p_visc", "p_hyst", "p_road", "p_tyre")):
        body.append(f"dy[{base + k}] = {name}")
    body += ["out[0] = total_engine", "out[1] = clutch_torque", "out[2] = twist"]
    head = (
        '@njit(cache=True, error_model="numpy", _nrt=False, inline="always")\n'
        "def _stage_rhs(t, y, slope, coef, tmp, dy, net, eng, clutch_mode, throttle, engine_on,"
        " external, charge_lag, out, work):\n"
    )
    return head + "".join(f"    {line}\n" for line in body)


_HEADER = '''"""Generated by torsion.model.specialised_kernel (layout {layout}) for the topology
{topo!r}
Do not edit: the file is named by the hash of its content and of the sources it inlines."""

import math

import numpy as np
from numba import njit

from torsion.model import nonlinear_kernel as _generic  # compiles the element laws first
from torsion.model.elements.clutch import SLIP_BACKWARD, SLIP_FORWARD, STUCK
from torsion.model.elements import clutch
from torsion.model.elements.damper import spring
from torsion.model.elements.mesh import row_law as mesh_row
from torsion.model.elements.shaft import tabulated_cardan
from torsion.model.elements.smooth import smooth_step, tabulated_ramp_step
from torsion.model.engine import engine_torque
from torsion.model.nonlinear_kernel import (
    CL_LEFT, CL_RIGHT, DIVERGED, ENG_LEFT, ENG_RIGHT, FINISHED_SPEED, FINISHED_TIME, I_ANGLE,
    I_OUT, INTEGRAL, J_BREAKOUT, J_CAPTURE, J_DERIVATIVE, J_K2, J_K3, J_K4, J_OUTPUT, MODE,
    N_ANGLES, N_ROWS, PH_DERIVATIVE, PH_OUTPUT, PHASE, RUNNING, STATUS, STEP, STUCK_LEFT,
    SWAPPED, T_LEFT, T_RIGHT, THR_LEFT, THR_RIGHT, _hermite, _throttle_at,
)


@njit(cache=True, error_model="numpy", _nrt=False, inline="always")
def _sizes(net, y):
    return {n}, {ny}, {nt}


'''


def module_source(topo: tuple) -> str:
    """The generated module of topology ``topo``: its ``_sizes``, its ``_rhs`` and the generic
    integrator's source."""
    from . import nonlinear_kernel as generic

    n, nt = topo[0], len(topo[5])
    ny = 2 * n + nt + 2 + generic.N_ENERGY
    header = _HEADER.format(layout=LAYOUT, topo=topo, n=n, ny=ny, nt=nt)
    integrate = inspect.getsource(generic.integrate.py_func)
    return header + rhs_source(topo) + "\n\n" + integrate


# the sources a generated kernel inlines besides its own file: a change of any gives a new file
_INLINED = (
    "nonlinear_kernel.py",
    "specialised_kernel.py",
    "elements/shaft.py",
    "elements/mesh.py",
    "elements/damper.py",
    "elements/tyre.py",
    "elements/road.py",
    "elements/clutch.py",
    "elements/smooth.py",
    "engine/kernel.py",
)


def _source_hash(text: str) -> str:
    digest = hashlib.sha256(text.encode())
    here = Path(__file__).resolve().parent
    for name in _INLINED:
        digest.update(name.encode())
        digest.update((here / name).read_bytes())
    return digest.hexdigest()[:20]


def kernel_module(net):
    """The compiled module of ``net``'s topology (``integrate``, ``_rhs``), generated and
    written on first need, or None when no folder for it is writable (the generic kernel
    then runs)."""
    topo = topology(net)
    module = _MODULES.get(topo)
    if module is not None:
        return module
    from torsion.deploy import generated_kernel_dir

    folder = generated_kernel_dir()
    if folder is None:
        return None
    text = module_source(topo)
    if not _defines_integrate(text):
        return None
    family = f"torsion_kernel_{hashlib.sha256(repr(topo).encode()).hexdigest()[:12]}"
    name = f"{family}_{_source_hash(text)}"
    path = folder / f"{name}.py"
    try:
        if not path.is_file():
            _write_once(path, text)
            _drop_older(folder, family, name)
        spec = importlib.util.spec_from_file_location(name, path)
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    except (OSError, ImportError, SyntaxError):
        # the file could not be written or read back (a full disk, a folder cleaned under
        # this process): the generic kernel runs, with the same numbers
        sys.modules.pop(name, None)
        return None
    _MODULES[topo] = module
    return module


def _defines_integrate(text: str) -> bool:
    """Whether the generated ``text`` parses and defines ``integrate`` (``inspect`` reads the
    generic integrator's source from its file: a file changed on disk since its import, by an
    upgrade under a running process, gives other lines; the generic kernel then runs)."""
    import ast

    try:
        tree = ast.parse(text)
    except SyntaxError:
        return False
    return any(isinstance(n, ast.FunctionDef) and n.name == "integrate" for n in tree.body)


def _drop_older(folder: Path, family: str, keep: str) -> None:
    """Remove the kernels of the same topology generated from older sources (their files and
    numba's cache of them): an upgrade or an edit of an element leaves no stale kernel behind."""
    for old in [*folder.glob(f"{family}_*.py"), *folder.glob(f"__pycache__/{family}_*")]:
        if not old.name.startswith(keep):
            old.unlink(missing_ok=True)


def _write_once(path: Path, text: str) -> None:
    """Write ``path`` unless it exists: a temporary file hard-linked into place, so that a
    second process writing the same file neither overwrites it (numba's cache is keyed by the
    file's modification time) nor sees it half written."""
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    partial.write_text(text, encoding="utf-8")
    try:
        os.link(partial, path)
    except FileExistsError:
        pass
    finally:
        partial.unlink(missing_ok=True)


def integrator(net):
    """The integrator for ``net``: the specialised one (:func:`kernel_module`), else the
    generic :func:`torsion.model.nonlinear_kernel.integrate`."""
    module = kernel_module(net)
    if module is None:
        from .nonlinear_kernel import integrate

        return integrate
    return module.integrate


def kernel_loaded() -> bool:
    """Whether this process has an integrator compiled or loaded from numba's cache: one
    generated for a topology (:func:`kernel_module`) or the generic one (a worker's warm-up
    asks, so that it simulates only when nothing is loaded yet)."""
    from . import nonlinear_kernel

    modules = [*_MODULES.values(), nonlinear_kernel]
    return any(getattr(getattr(m, "integrate", None), "signatures", None) for m in modules)
