"""Compiled right-hand side and RK4 integrator of the nonlinear torsional network (numba).

The element laws live with their parameters, kernel slots and energy in one module per element
type (:mod:`torsion.model.elements.shaft`, ``mesh``, ``damper``, ``clutch``, ``tyre``, ``road``);
this module evaluates them grouped by type, each group a structure of arrays (``idx`` rows
[a, b], ``par`` rows of named slots), and integrates the network:

- the network is one named tuple ``net``, a
  :class:`~torsion.model.compiled_network.KernelNetwork` (``net.inertia``, one
  ``ElementRows(idx, par)`` per simulated element type: ``net.shaft``, ``net.mesh``, ...,
  ``net.engine_idx``, ``net.inv_inertia``; :meth:`~torsion.model.compiled_network.
  CompiledNetwork.kernel_net`), the engine tables a second, ``eng``
  (:class:`~torsion.model.engine.kernel.EngineKernelArgs`, ``EngineTables.kernel_args``): few
  arguments, no per-row views, no dispatch, no positions;
- the clutch comes last, because its stuck torque needs every other torque on its two inertias;
  its modes are :data:`~torsion.model.elements.clutch.STUCK`, ``SLIP_FORWARD``,
  ``SLIP_BACKWARD``; mode changes happen between steps, with sign-change capture (momentum
  conserved) so sticking does not rely on landing in the band;
- the engine torque comes from the compiled engine tables, the turbocharger's charge lag from two
  states;
- what is not physics is kept out of the right-hand side (issue 29): the cardan joints' lead,
  the meshes' stiffness wave and backlash ramps come from cubic tables of their laws (no sin,
  cos, exp or log1p per call; :func:`torsion.model.elements.shaft.tabulated_cardan`,
  ``mesh.tabulated_wave``, ``smooth.tabulated_ramp_step``), no division of loop invariants sits
  on the torques' critical path (reciprocals instead), and the integrator is compiled with
  fastmath's reassociation, contraction and reciprocals but not its no-NaN / no-inf
  assumptions (the divergence check needs them).

State y = [θ (n), ω (n), u (tyres), ω_charge, load, energies (6)]; the energies are integrated with
the motion so that the energy balance can be checked: engine work, clutch friction, viscous, mesh
and squeeze damping, damper hysteresis, driving resistance, tyre relaxation dissipation.

The simulator runs this integrator specialised to its network's topology
(:mod:`torsion.model.specialised_kernel`: a generated ``_stage_rhs`` and ``_sizes`` with this
module's integrator source); this generic kernel is the reference it is tested against and
the fallback without a writable cache folder.

Outputs come from the integrator's dense output, independent of the step: speeds and angles by
cubic Hermite interpolation between the step ends (states and their derivatives, which RK4 has at
hand), torques and throttle linearly. The integrator is resumable: it fills fixed-size output
buffers and returns when one is full, so a caller can stream long runs to disk in chunks.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from .elements import clutch, damper, mesh, road, shaft, tyre
from .elements.clutch import SLIP_BACKWARD, SLIP_FORWARD, STUCK
from .elements.jit import compile_laws
from .engine import engine_torque
from .engine.kernel import EngineKernelArgs

# the element modules' compiled laws become numba dispatchers before the kernel is typed
compile_laws()

N_ENERGY = 6  # engine work, clutch, viscous, hysteresis, resistance, tyre

# status codes
RUNNING, FINISHED_SPEED, FINISHED_TIME, DIVERGED = 0, 1, 2, 3

# Slots of the integrator's integer state (``ints``) ...
I_OUT, I_ANGLE, PHASE, STATUS, STEP, N_ROWS, N_ANGLES = 0, 1, 2, 3, 4, 5, 6
N_INTS = 7
# ... and of the scalars after the three state-sized blocks (left state, left and right
# derivative) of its float state (``carry``)
T_LEFT, T_RIGHT, MODE, INTEGRAL = 0, 1, 2, 3
THR_LEFT, THR_RIGHT, ENG_LEFT, ENG_RIGHT, CL_LEFT, CL_RIGHT, STUCK_LEFT = 4, 5, 6, 7, 8, 9, 10
SWAPPED = 11  # 1 when the left and right derivative blocks have swapped places
N_SCALARS = 12
# phases of a step: derivative at the current state, outputs inside the last step, the step
PH_DERIVATIVE, PH_OUTPUT, PH_STEP = 0, 1, 2
# jobs of the integrator's loop (one right-hand side each, except the outputs)
J_DERIVATIVE, J_BREAKOUT, J_OUTPUT, J_K2, J_K3, J_K4, J_CAPTURE = 0, 1, 2, 3, 4, 5, 6
ROW_EXTRA = 6  # columns of an output row besides the speeds: time, throttle, engine torque,
# clutch torque, damper twist, clutch stuck


@njit(cache=True, error_model="numpy", _nrt=False, inline="always")
def rhs(t, y, dy, net, eng, clutch_mode, throttle, engine_on, external, charge_lag, out, work):
    """dy/dt of the network; ``out`` receives [engine total, clutch torque, damper twist].
    ``work`` is a preallocated torque buffer of n values (no allocation per call)."""
    engine = EngineKernelArgs(*eng)  # a plain tuple of the engine tables too (tests)
    _rhs(t, y, dy, net, engine, clutch_mode, throttle, engine_on, external, charge_lag, out, work)


@njit(cache=True, error_model="numpy", _nrt=False, inline="always")
def _rhs(
    t,
    y,
    dy,
    net,
    eng,
    clutch_mode,
    throttle,
    engine_on,
    external,
    charge_lag,
    out,
    work,
):
    """:func:`rhs` with the engine tables as their named tuple."""
    inertia = net.inertia
    n = inertia.shape[0]
    nt = net.tyre.idx.shape[0]
    torque = work
    for j in range(n):
        torque[j] = external[j]
    lag_state = 2 * n + nt  # the speed the charge follows
    load_state = lag_state + 1  # the load (charge) fraction, following the throttle
    dy[lag_state] = 0.0
    dy[load_state] = 0.0
    p_visc = shaft.evaluate(y, n, net.shaft.idx, net.shaft.par, torque)
    p_visc += mesh.evaluate(y, n, net.mesh.idx, net.mesh.par, torque)
    v_damper, p_hyst, twist = damper.evaluate(y, n, net.damper.idx, net.damper.par, torque)
    p_visc += v_damper
    p_tyre = tyre.evaluate(y, dy, n, net.tyre.idx, net.tyre.par, torque)
    p_road = road.evaluate(y, n, net.road_load.idx, net.road_load.par, torque)
    p_engine = 0.0
    total_engine = 0.0
    if engine_on:
        # The turbocharger: the charge follows the demand with its time constant. The load
        # fraction lags the throttle (boost builds up after a tip-in), and the speed the charge is
        # calibrated at lags the engine speed, so the full-load curve's slope does not act as
        # negative damping on the shuffle mode.
        a = net.engine_idx[0]
        b = net.engine_idx[1]
        omega_charge = y[n + a]
        load = throttle
        if charge_lag > 0.0:
            omega_charge = y[lag_state]
            load = y[load_state]
            inv_lag = 1.0 / charge_lag  # a loop invariant: hoisted out of the integrator
            dy[lag_state] = (y[n + a] - omega_charge) * inv_lag
            dy[load_state] = (throttle - load) * inv_lag
        front, rear = engine_torque(
            y[a],
            omega_charge,
            0.0,
            load,
            eng.angle_step,
            eng.speed_grid,
            eng.load_grid,
            eng.cells,
            eng.cell_kinematics,
            eng.coefficients,
            eng.speed_inv_step,
        )
        torque[a] += front
        torque[b] += rear
        p_engine += front * y[n + a] + rear * y[n + b]
        total_engine = front + rear
    clutch_torque, p_clutch = clutch.evaluate(
        y, n, inertia, net.clutch.idx, net.clutch.par, torque, clutch_mode
    )
    for j in range(n):
        p_engine += external[j] * y[n + j]
        dy[j] = y[n + j]
        dy[n + j] = torque[j] * net.inv_inertia[j]
    base = 2 * n + nt + 2
    dy[base + 0] = p_engine
    dy[base + 1] = p_clutch
    dy[base + 2] = p_visc
    dy[base + 3] = p_hyst
    dy[base + 4] = p_road
    dy[base + 5] = p_tyre
    out[0] = total_engine
    out[1] = clutch_torque
    out[2] = twist


@njit(cache=True, error_model="numpy", _nrt=False, inline="always")
def _throttle_at(t, sched_t, sched_v):
    m = sched_t.shape[0]
    if t <= sched_t[0]:
        return sched_v[0]
    for i in range(1, m):
        if t <= sched_t[i]:
            w = (t - sched_t[i - 1]) / (sched_t[i] - sched_t[i - 1])
            return sched_v[i - 1] + w * (sched_v[i] - sched_v[i - 1])
    return sched_v[m - 1]


@njit(cache=True, error_model="numpy", _nrt=False, inline="always")
def _hermite(s, span, y0, f0, y1, f1):
    """Cubic Hermite interpolant at fraction s of a step of length span."""
    s2 = s * s
    s3 = s2 * s
    return (
        (2.0 * s3 - 3.0 * s2 + 1.0) * y0
        + (s3 - 2.0 * s2 + s) * span * f0
        + (-2.0 * s3 + 3.0 * s2) * y1
        + (s3 - s2) * span * f1
    )


@njit(cache=True, error_model="numpy", _nrt=False, inline="always")
def _stage_rhs(
    t, y, slope, coef, tmp, dy, net, eng, clutch_mode, throttle, engine_on, external, charge_lag,
    out, work,
):  # fmt: skip
    """:func:`_rhs` at the stage state y + ``coef`` ``slope`` (y itself for ``coef`` 0), built in
    ``tmp`` but for the energies, which no right-hand side reads. A kernel specialised to its
    network reads the stage state into its locals instead (no ``tmp``)."""
    src = y
    if coef != 0.0:
        for j in range(y.shape[0] - N_ENERGY):
            tmp[j] = y[j] + coef * slope[j]
        src = tmp
    _rhs(t, src, dy, net, eng, clutch_mode, throttle, engine_on, external, charge_lag, out, work)


@njit(cache=True, error_model="numpy", _nrt=False, inline="always")
def _sizes(net, y):
    """(inertias, state values, tyres): read from the arrays here; constants in a kernel
    specialised to its network (:mod:`torsion.model.specialised_kernel`)."""
    return net.inertia.shape[0], y.shape[0], net.tyre.idx.shape[0]


def new_state(y0: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """(y, carry, ints, scratch) for :func:`integrate`, starting at t = 0 from ``y0``."""
    ny = y0.shape[0]
    return (
        y0.astype(np.float64).copy(),
        np.zeros(3 * ny + N_SCALARS),
        np.zeros(N_INTS, np.int64),
        np.zeros((6, ny)),
    )


# No reference counting (``_nrt=False``): every function it calls is inlined into it and no array
# is allocated inside (the caller passes ``scratch``), so the arrays' reference-count updates,
# about 130 atomic operations per right-hand side, are not compiled in at all.
@njit(cache=True, error_model="numpy", _nrt=False, fastmath={"nsz", "arcp", "contract", "reassoc"})
def integrate(
    y,
    carry,
    ints,
    scratch,
    h,
    net,
    eng,
    clutch_stuck0,
    sched_t,
    sched_v,
    governor,
    engine_on,
    external,
    charge_lag,
    out_dt,
    rows,
    angle_dt,
    angle_idx,
    angles,
    end_speed,
    t_end,
    speed_limit,
    progress,
):
    """Fixed-step RK4 from the state (y, carry, ints) until the engine reaches ``end_speed`` or
    ``t_end``, or until an output buffer is full (then call again with the same state: y, carry,
    ints and scratch).

    Outputs: every ``out_dt`` a row of ``rows`` (time, ω of every inertia, throttle, engine
    torque, clutch torque, damper twist, clutch stuck flag); every ``angle_dt`` the angles of the
    ``angle_idx`` inertias in ``angles`` (for pulse trains). ``ints[N_ROWS]``, ``ints[N_ANGLES]``
    say how many were written by this call; ``ints[STATUS]`` is RUNNING when a buffer filled up.

    ``governor`` = [on, target speed rad/s, gain 1/(rad/s), integral gain 1/rad, offset]: when
    on, the throttle is a PI controller on engine speed (steady-speed runs). ``progress[0]`` is
    updated with the simulated time.

    The clutch's mode is fixed for a step. A stuck clutch breaks loose when the torque that keeps
    it stuck (from the step's first stage) exceeds the static capacity; a slipping one is captured
    when its relative speed changes sign during a step (or closes inside the Karnopp band), with
    momentum conserved, and stays stuck if it can carry the torque.
    """
    inertia = net.inertia
    engine = net.engine_idx[0]
    clutch_idx = net.clutch.idx
    clutch_par = net.clutch.par
    damper_idx = net.damper.idx
    n, ny, nt = _sizes(net, y)
    has_clutch = clutch_idx.shape[0] > 0
    has_damper = damper_idx.shape[0] > 0
    ca = clutch_idx[0, 0] if has_clutch else 0
    cb = clutch_idx[0, 1] if has_clutch else 0
    da = damper_idx[damper_idx.shape[0] - 1, 0] if has_damper else 0
    db = damper_idx[damper_idx.shape[0] - 1, 1] if has_damper else 0
    capacity = clutch_par[0, clutch.CAPACITY] if has_clutch else 0.0
    band = clutch_par[0, clutch.STICK_BAND] if has_clutch else 0.0
    energy_clutch = 2 * n + nt + 3
    sc = 3 * ny  # the scalars
    yl = carry[0:ny]
    # the derivatives at the step's ends swap blocks at every step instead of being copied
    swapped = carry[sc + SWAPPED] > 0.5
    fl = carry[2 * ny : 3 * ny] if swapped else carry[ny : 2 * ny]
    fr = carry[ny : 2 * ny] if swapped else carry[2 * ny : 3 * ny]
    k2 = scratch[0]
    k3 = scratch[1]
    k4 = scratch[2]
    tmp = scratch[3]
    out = scratch[4, :3]
    work = scratch[5, :n]
    n_rows = 0
    n_angles = 0
    n_out_rows = rows.shape[0]
    n_out_angles = angles.shape[1]
    n_ang = angle_idx.shape[0]
    t = carry[sc + T_RIGHT]
    mode = carry[sc + MODE]
    if ints[STEP] == 0 and ints[PHASE] == PH_DERIVATIVE:
        mode = STUCK
        if has_clutch and not clutch_stuck0:
            mode = SLIP_FORWARD if y[n + ca] >= y[n + cb] else SLIP_BACKWARD
    rel_before = 0.0
    status = ints[STATUS]
    # One call site of the (inlined) right-hand side: each pass of the loop is one job.
    job = J_DERIVATIVE if ints[PHASE] == PH_DERIVATIVE else J_OUTPUT
    thr = carry[sc + THR_RIGHT]
    while True:
        if job == J_OUTPUT:
            # ---- outputs inside the last step [t_left, t]
            tl = carry[sc + T_LEFT]
            span = t - tl
            limit = t + 1e-9 * h
            if status != RUNNING:  # resumed after the last row: the angles end with it
                limit = (ints[I_OUT] - 1) * out_dt + 1e-9 * h
            full = False
            while status == RUNNING:
                tau = ints[I_OUT] * out_dt
                if tau > limit:
                    break
                if n_rows == n_out_rows:
                    full = True
                    break
                s = (tau - tl) / span if span > 0.0 else 1.0
                rows[n_rows, 0] = tau
                for j in range(n):
                    rows[n_rows, 1 + j] = _hermite(
                        s, span, yl[n + j], fl[n + j], y[n + j], fr[n + j]
                    )
                rows[n_rows, n + 1] = carry[sc + THR_LEFT] + s * (
                    carry[sc + THR_RIGHT] - carry[sc + THR_LEFT]
                )
                rows[n_rows, n + 2] = carry[sc + ENG_LEFT] + s * (
                    carry[sc + ENG_RIGHT] - carry[sc + ENG_LEFT]
                )
                rows[n_rows, n + 3] = carry[sc + CL_LEFT] + s * (
                    carry[sc + CL_RIGHT] - carry[sc + CL_LEFT]
                )
                twist = 0.0
                if has_damper:
                    twist = _hermite(s, span, yl[da], fl[da], y[da], fr[da]) - _hermite(
                        s, span, yl[db], fl[db], y[db], fr[db]
                    )
                rows[n_rows, n + 4] = twist
                rows[n_rows, n + 5] = carry[sc + STUCK_LEFT]
                ints[I_OUT] += 1
                # stop at the first output row at or after the end (rows on a uniform grid)
                if rows[n_rows, 1 + engine] >= end_speed:
                    status = FINISHED_SPEED
                elif tau >= t_end - 1e-9 * out_dt:
                    status = FINISHED_TIME
                n_rows += 1
                if status != RUNNING:
                    limit = tau + 1e-9 * h  # the angles end with the last row
            if not full:
                while n_ang > 0:
                    tau = ints[I_ANGLE] * angle_dt
                    if tau > limit:
                        break
                    if n_angles == n_out_angles:
                        full = True
                        break
                    s = (tau - tl) / span if span > 0.0 else 1.0
                    for jj in range(n_ang):
                        j = angle_idx[jj]
                        angles[jj, n_angles] = _hermite(s, span, yl[j], fl[j], y[j], fr[j])
                    ints[I_ANGLE] += 1
                    n_angles += 1
            if full or status != RUNNING:  # full: the caller drains the buffers, calls again
                ints[PHASE] = PH_OUTPUT
                break
            # ---- the step starts: the current state becomes the left end
            for j in range(ny):
                yl[j] = y[j]
            fl, fr = fr, fl
            swapped = not swapped
            carry[sc + T_LEFT] = t
            carry[sc + THR_LEFT] = carry[sc + THR_RIGHT]
            carry[sc + ENG_LEFT] = carry[sc + ENG_RIGHT]
            carry[sc + CL_LEFT] = carry[sc + CL_RIGHT]
            carry[sc + STUCK_LEFT] = 1.0 if mode == STUCK else 0.0
            rel_before = y[n + ca] - y[n + cb] if has_clutch else 0.0
            job = J_K2
        # ---- one right-hand side, at the stage state y + coef * slope
        slope = fl
        coef = 0.0
        dst = fr
        te = t
        m = mode
        if job == J_DERIVATIVE:
            if governor[0] > 0.0:
                error = governor[1] - y[n + engine]
                thr = governor[4] + governor[2] * error + governor[3] * carry[sc + INTEGRAL]
                thr = min(max(thr, 0.0), 1.0)
            else:
                thr = _throttle_at(t, sched_t, sched_v)
            carry[sc + THR_RIGHT] = thr
        elif job == J_K2:
            coef = 0.5 * h
            dst = k2
            te = t + 0.5 * h
        elif job == J_K3:
            slope = k2
            coef = 0.5 * h
            dst = k3
            te = t + 0.5 * h
        elif job == J_K4:
            slope = k3
            coef = h
            dst = k4
            te = t + h
        elif job == J_CAPTURE:
            dst = k2
            m = STUCK
        _stage_rhs(
            te, y, slope, coef, tmp, dst, net, eng, m, thr, engine_on, external, charge_lag, out,
            work,
        )  # fmt: skip
        # ---- what follows it
        if job == J_DERIVATIVE and has_clutch and mode == STUCK and abs(out[1]) > capacity:
            # the stuck clutch breaks loose: the step's derivative again, slipping
            mode = SLIP_FORWARD if out[1] > 0.0 else SLIP_BACKWARD
            job = J_BREAKOUT
        elif job == J_DERIVATIVE or job == J_BREAKOUT:
            carry[sc + ENG_RIGHT] = out[0]
            carry[sc + CL_RIGHT] = out[1]
            if ints[STEP] == 0:  # the first point: a step of length zero
                for j in range(ny):
                    yl[j] = y[j]
                    fl[j] = fr[j]
                carry[sc + T_LEFT] = t
                carry[sc + THR_LEFT] = thr
                carry[sc + ENG_LEFT] = out[0]
                carry[sc + CL_LEFT] = out[1]
                carry[sc + STUCK_LEFT] = 1.0 if mode == STUCK else 0.0
            job = J_OUTPUT
        elif job == J_K2:
            job = J_K3
        elif job == J_K3:
            job = J_K4
        elif job == J_K4:
            sixth = h / 6.0
            for j in range(ny):
                y[j] += sixth * (fl[j] + 2.0 * k2[j] + 2.0 * k3[j] + k4[j])
            ints[STEP] += 1
            t = ints[STEP] * h
            if governor[0] > 0.0:
                carry[sc + INTEGRAL] += h * (governor[1] - y[n + engine])
            # ---- divergence
            # y − y is NaN (not 0) for a NaN or infinite y: one branch-free pass finds either,
            # an OR of flags rather than a chain of additions (it vectorises)
            # the speeds alone, one comparison each (false for NaN): a NaN or an infinity
            # anywhere in the state reaches the speeds through the torques within the step
            # after, and the powers integrated are finite while the speeds are
            diverged = False
            for j in range(n):
                diverged |= not abs(y[n + j]) <= speed_limit
            if diverged:
                status = DIVERGED
                ints[PHASE] = PH_DERIVATIVE
                break
            job = J_DERIVATIVE
            # ---- slip -> stick capture (between steps), momentum conserved
            if has_clutch and mode != STUCK:
                rel = y[n + ca] - y[n + cb]
                if rel * rel_before < 0.0 or (abs(rel) < band and abs(rel) < abs(rel_before)):
                    ja = inertia[ca]
                    jb = inertia[cb]
                    common = (ja * y[n + ca] + jb * y[n + cb]) / (ja + jb)
                    y[n + ca] = common
                    y[n + cb] = common
                    y[energy_clutch] += 0.5 * ja * jb / (ja + jb) * rel * rel
                    job = J_CAPTURE
        else:  # J_CAPTURE: stays stuck if the clutch can carry the torque
            if abs(out[1]) <= capacity:
                mode = STUCK
            else:
                mode = SLIP_FORWARD if out[1] > 0.0 else SLIP_BACKWARD
            job = J_DERIVATIVE
    carry[sc + T_RIGHT] = t
    carry[sc + SWAPPED] = 1.0 if swapped else 0.0
    carry[sc + MODE] = mode
    ints[STATUS] = status
    ints[N_ROWS] = n_rows
    ints[N_ANGLES] = n_angles
    progress[0] = t


class Derivative:
    """dy/dt of the network at rest in time, from Python, through :func:`integrate` (its
    first job is the derivative at the current state; an end time of zero stops it there).

    The statics of the initial state call it a few hundred times. Going through the integrator
    (the one specialised to ``net``'s topology, :mod:`torsion.model.specialised_kernel`, the
    simulator's) rather than a separately compiled :func:`rhs` means one compiled entry point:
    :func:`rhs` is inlined into :func:`integrate` and is not compiled on its own (about a third
    of the cold compile time, issue 16). The result is the same right-hand side call, bit for
    bit (in the generic kernel):
    ``rhs(0, y, dy, net, eng, STUCK, 0, engine_on, external, charge_lag, ...)``, with the
    clutch stuck (``clutch_stuck0``) and a closed throttle.
    """

    def __init__(self, ny: int, n_inertias: int):
        self.ny = ny
        self.kernel = (None, None)  # (the net, its integrator)
        self.carry = np.zeros(3 * ny + N_SCALARS)
        self.ints = np.zeros(N_INTS, np.int64)
        self.scratch = np.zeros((6, ny))
        self.rows = np.zeros((1, n_inertias + ROW_EXTRA))
        self.closed = (np.array([0.0]), np.array([0.0]))
        self.governor = np.zeros(5)
        self.no_angles = (np.zeros(0, np.int64), np.zeros((0, 1)))
        self.progress = np.zeros(1)

    def __call__(self, y, net, eng, engine_on, external, charge_lag) -> np.ndarray:
        """The derivative at ``y`` (a view valid until the next call)."""
        eng = EngineKernelArgs(*eng)  # one compiled signature, whatever tuple the caller gives
        self.carry[:] = 0.0
        self.ints[:] = 0
        if self.kernel[0] is not net:
            from .specialised_kernel import integrator

            self.kernel = (net, integrator(net))
        self.kernel[1](
            y,
            self.carry,
            self.ints,
            self.scratch,
            1.0,
            net,
            eng,
            True,
            self.closed[0],
            self.closed[1],
            self.governor,
            engine_on,
            external,
            charge_lag,
            1.0,
            self.rows,
            1.0,
            self.no_angles[0],
            self.no_angles[1],
            math.inf,
            0.0,
            math.inf,
            self.progress,
        )
        # the right end's derivative block (the blocks have not swapped: no step was taken)
        return self.carry[2 * self.ny : 3 * self.ny]


def integrate_all(
    y0,
    h,
    t_end,
    net,
    eng,
    *,
    out_dt=None,
    end_speed=math.inf,
    clutch_stuck0=True,
    throttle=None,
    governor=None,
    engine_on=False,
    external=None,
    charge_lag=0.0,
    speed_limit=1e9,
    specialised=False,
):
    """Plain-Python driver of :func:`integrate` for tests and small studies: runs to the end and
    returns (rows, status, t_last, y_last), rows every ``out_dt`` (default: every step);
    ``throttle`` = (schedule times, values), default closed. ``specialised``: the kernel
    generated for ``net``'s topology (:mod:`torsion.model.specialised_kernel`, as the
    simulator runs it) instead of this generic one."""
    n = net.inertia.shape[0]
    eng = EngineKernelArgs(*eng)  # one compiled signature, whatever tuple the caller gives
    throttle = throttle or (np.array([0.0]), np.array([0.0]))
    y, carry, ints, scratch = new_state(np.asarray(y0, dtype=float))
    out_dt = out_dt or h
    rows = np.zeros((4096, n + ROW_EXTRA))
    chunks = []

    def floats(values):
        return np.ascontiguousarray(values, dtype=np.float64)

    # the scalars as the simulator passes them: one compiled signature whatever the caller's types
    args = (
        float(h),
        net,
        eng,
        bool(clutch_stuck0),
        floats(throttle[0]),
        floats(throttle[1]),
        np.zeros(5) if governor is None else floats(governor),
        bool(engine_on),
        np.zeros(n) if external is None else floats(external),
        float(charge_lag),
        float(out_dt),
        rows,
        1.0,
        np.zeros(0, np.int64),
        np.zeros((0, 1)),
        float(end_speed),
        float(t_end),
        float(speed_limit),
        np.zeros(1),
    )
    kernel = integrate
    if specialised:
        from .specialised_kernel import integrator

        kernel = integrator(net)
    while True:
        kernel(y, carry, ints, scratch, *args)
        chunks.append(rows[: ints[N_ROWS]].copy())
        if ints[STATUS] != RUNNING:
            break
    return np.concatenate(chunks), int(ints[STATUS]), float(carry[3 * len(y) + T_RIGHT]), y
