"""The Vold-Kalman path's automatic settings: which engine half orders are tracked jointly with
the requested ones, the band caps between them, and the band set per sample from the resonance
passage (``4 / τ``, wider at a fast peak with the neighbours held stiff), and the clustered solve
(close orders jointly, far ones apart). Used by :func:`~.track.track_run` with
``method="vkf"``; the model equation and bandwidth definition are :mod:`.vkf`'s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from .fluctuation import speed_trend
from .vkf import VoldKalmanResult, vold_kalman

if TYPE_CHECKING:
    from .track import _Context


CLUSTER_GAP_ENGINE_ORDERS = 1.0  # orders this far apart (engine orders) are solved apart


def vkf_clustered(
    ctx: _Context,
    x: np.ndarray,
    joint: tuple[float, ...],
    bandwidth_hz: float | np.ndarray | None,
    bandwidth_fraction: float | None,
) -> VoldKalmanResult:
    """The requested orders by Vold-Kalman, each cluster of close orders solved jointly.

    Orders (requested and jointly tracked neighbours) closer than one engine order form a
    cluster that shares one solve; clusters further apart hardly couple (the band caps keep
    each band within an engine order), so they are solved apart, each at the sample rate its
    own top frequency needs: the cost grows with the cluster size cubed, not the order count.
    """
    s = ctx.settings
    orders = s.orders
    everything = (*orders, *joint)
    gap = CLUSTER_GAP_ENGINE_ORDERS * (ctx.vkf_plan.engine_ratio if ctx.vkf_plan else 1.0)
    by_value = sorted(range(len(everything)), key=lambda i: everything[i])
    clusters: list[list[int]] = [[by_value[0]]]
    for i in by_value[1:]:
        if everything[i] - everything[clusters[-1][-1]] < gap - 1e-9:
            clusters[-1].append(i)
        else:
            clusters.append([i])
    band_all = None
    if bandwidth_hz is not None:
        band_all = np.broadcast_to(
            np.asarray(bandwidth_hz, dtype=float).reshape(
                (-1, 1) if np.ndim(bandwidth_hz) == 1 else np.shape(bandwidth_hz)
            ),
            (len(everything), ctx.n),
        )
    n = ctx.n
    env = np.empty((len(orders), n), dtype=complex)
    bands = np.full(len(orders), np.nan)
    decimation = 1
    for members in clusters:
        kept = [i for i in members if i < len(orders)]
        if not kept:
            continue
        members = kept + [i for i in members if i >= len(orders)]
        vk = vold_kalman(
            x,
            ctx.fs,
            ctx.angle_rev,
            tuple(everything[i] for i in members),
            None if band_all is None else band_all[members],
            bandwidth_fraction,
            s.filter_order,
        ).take(range(len(kept)))
        env[kept], bands[kept] = vk.envelope, vk.bandwidth_hz
        decimation = max(decimation, vk.decimation)
    return VoldKalmanResult(orders, env, ctx.angle_rev, bands, s.filter_order, decimation)


ENGINE_ORDER_STEP = 0.5  # a four-stroke engine excites every half order of its crankshaft
ENGINE_CHANNELS = ("flywheel", "engine", "engine_speed")
# Cap of the automatic band, in spacings to the nearest engine half order: when the neighbours
# are tracked jointly they are modelled, so not let in, and the band may go past them (three
# spacings, the cap of any other tracked order: a narrow resonance crossed fast needs the width,
# e.g. 60 rpm wide at 750 rpm and 405 rpm/s: -9 % at 3, -13 % at 2 spacings; the neighbours'
# leak stays below 0.1 % either way); only half way to them when they are not (attenuated
# about 8 times at their frequency, s = 2).
JOINT_CAP_SPACINGS = 3.0
ALONE_CAP_SPACINGS = 1.0


@dataclass
class VkfPlan:
    """What the automatic Vold-Kalman settings of a run are built from (see ``vkf_plan``).

    ``half_order`` is the spacing of the engine's half orders in orders of the reference
    (0.5 × engine speed / reference speed); ``joint`` the adjacent half orders tracked jointly
    with the requested ones; ``cap_orders[i]`` the largest full band of requested order ``i``,
    in orders of the reference (× reference rev/s gives Hz along the run).
    """

    engine_ratio: float
    half_order: float
    joint: tuple[float, ...]
    cap_orders: tuple[float, ...]
    distinguishable: bool


def _engine_ratio(ctx: _Context) -> float:
    """Engine speed / reference speed over the run (1 when the reference is the engine)."""
    run = ctx.run
    name = next((c for c in ENGINE_CHANNELS if c in run.speeds_rpm), ctx.reference)
    if name == ctx.reference:
        return 1.0
    engine = speed_trend(run.speeds_rpm[name], ctx.fs, ctx.settings.trend_cutoff_hz)
    ratio = np.abs(engine) / ctx.ref_rpm
    ratio = ratio[np.isfinite(ratio)]
    return float(np.median(ratio)) if len(ratio) else 1.0


def _nearest_half_order_distance(order: float, half: float) -> float:
    """Distance (orders) from ``order`` to the nearest other engine half order ``m × half``."""
    m = order / half
    lattice = [j * half for j in (math.floor(m) - 1, math.floor(m), math.ceil(m), math.ceil(m) + 1)]
    # within a tenth of a spacing of a half order, the order is that half order (the measured
    # engine ratio is a median, never exact)
    gaps = [abs(order - x) for x in lattice if x > 0 and abs(order - x) > 0.1 * half]
    return min(gaps) if gaps else half


def vkf_plan(ctx: _Context) -> VkfPlan:
    """Neighbours to track jointly and the band caps, from the engine's half orders.

    Every engine half order ``m / 2`` of the engine turns at ``m / 2 × engine speed`` on every
    shaft (on a shaft turning ``i`` times slower it is that shaft's order ``i m / 2``); as an
    order of the reference it is ``m / 2 × engine_ratio``. The automatic band of a requested
    order is capped by the distance ``d`` to the nearest such half order, requested or not, so
    that a neighbour is not let in: ``3 d`` when the neighbours are tracked jointly, ``d``
    otherwise (``JOINT_CAP_SPACINGS``, ``ALONE_CAP_SPACINGS``). The adjacent half orders
    (``o ± half``) are tracked jointly when the run's sweep leaves them distinguishable: the
    narrowest band that follows an order sweeping at ``α`` Hz/s is ``sqrt(α)`` (it crosses one
    band in one filter time), and it must fit between neighbours at the lowest speed,
    ``sqrt(α) ≤ half × rev/s``.
    """
    s = ctx.settings
    ratio = _engine_ratio(ctx)
    half = ENGINE_ORDER_STEP * ratio
    rev_min = ctx.rpm_min / 60.0
    alpha = max(s.orders) * abs(ctx.sweep) / 60.0
    distinguishable = math.sqrt(alpha) <= half * rev_min
    joint: list[float] = []
    if s.joint_neighbours and distinguishable:
        top_hz = 0.45 * ctx.information_rate_hz  # no neighbour beyond a channel's own rate
        for o in s.orders:
            for nb in (o - half, o + half):
                nb = round(nb, 9)
                if nb <= 0 or nb * ctx.rpm_max / 60.0 >= top_hz:
                    continue
                if any(abs(nb - p) < 1e-6 for p in (*s.orders, *joint)):
                    continue
                joint.append(nb)
    tracked = (*s.orders, *joint)
    spacings = JOINT_CAP_SPACINGS if joint else ALONE_CAP_SPACINGS
    caps = []
    for o in s.orders:
        others = min((abs(o - p) for p in tracked if p != o), default=math.inf)
        nearest = _nearest_half_order_distance(o, half)
        caps.append(min(0.5 * o, 3.0 * others, spacings * nearest))
    return VkfPlan(ratio, half, tuple(sorted(joint)), tuple(caps), distinguishable)


def vkf_auto_bandwidth(
    ctx: _Context, fluctuation: np.ndarray
) -> tuple[VoldKalmanResult, np.ndarray]:
    """Vold-Kalman with a bandwidth set from the run, per sample: wide only where a peak is.

    1. **Along the run**: ``4 / τ`` for the resonance passage, ``τ`` half the time the envelope
       spends above −3 dB of its peak (first pass with ``4 sqrt(order sweep rate in Hz/s)``, at
       least 2 Hz); the band is widened and the filter run again (at most twice) until it covers
       it. Caps: half the order frequency, three times the spacing to the nearest other tracked
       order, and the spacings to the nearest engine half order (:func:`vkf_plan`).
    2. **At the peak** (:func:`_widen_at_peaks`): a narrow resonance crossed fast needs more
       than those caps allow; the band is widened to ``PEAK_BAND_TAU / τ`` inside a window of a
       few ``τ`` around each peak (up to ``PEAK_CAP_ORDERS`` order frequencies), and the jointly
       tracked neighbours are held stiff in the same window, so that they neither take the
       passage's spectrum (it spreads over ``1 / (2π τ)`` Hz) nor leak into the wider band.

    The jointly tracked neighbours keep their own capped first-pass band elsewhere. Returns the
    result of the requested orders and their band (Hz, shape ``(K, N)``).
    """
    s, plan = ctx.settings, ctx.vkf_plan
    assert plan is not None
    orders = s.orders
    rev_hz = np.maximum(ctx.ref_rpm / 60.0, 1e-6)
    k = len(orders)
    cap = np.array(plan.cap_orders)[:, None] * rev_hz[None, :]
    alpha = np.array(orders) * abs(ctx.sweep) / 60.0  # order frequency rate, Hz/s
    start = np.maximum(4.0 * np.sqrt(alpha), 2.0)
    band = np.minimum(start[:, None], cap)
    joint = plan.joint
    if joint:
        j_alpha = np.array(joint) * abs(ctx.sweep) / 60.0
        # the narrowest band that follows a sweeping order (module doc of vkf_plan): a
        # neighbour takes only its own line, not the requested order's fast passage
        j_start = np.maximum(np.sqrt(j_alpha), 2.0)
        j_caps = [min(0.5 * o, _nearest_half_order_distance(o, plan.half_order)) for o in joint]
        j_band = np.minimum(j_start[:, None], np.array(j_caps)[:, None] * rev_hz[None, :])
    else:
        j_band = np.zeros((0, len(rev_hz)))

    def solve(b: np.ndarray, jb: np.ndarray) -> VoldKalmanResult:
        return vkf_clustered(ctx, fluctuation, joint, np.vstack([b, jb]), None)

    result = solve(band, j_band)
    for _ in range(2):
        wider = False
        new_band = band.copy()
        for i in range(k):
            amp = result.amplitude_rpm[i]
            target = _band_for_envelope(amp, ctx.fs)
            if target is None:
                continue
            here = float(np.median(band[i]))
            if target > 1.1 * here:
                proposed = np.minimum(np.maximum(band[i], target), cap[i])
                if np.any(proposed > 1.05 * band[i]):
                    new_band[i] = proposed
                    wider = True
        if not wider:
            break
        band = new_band
        result = solve(band, j_band)
    if not joint:
        return result, band  # unmodelled neighbours: the caps hold at the peak too
    peak_cap = _peak_caps(ctx) * rev_hz[None, :]
    spacing = np.array([min(abs(o - j) for j in joint) for o in orders])[:, None] * rev_hz
    for _ in range(PEAK_PASSES):
        widened = _widen_at_peaks(result.amplitude_rpm, band, j_band, (peak_cap, spacing), ctx.fs)
        if widened is None:
            break
        band, j_band = widened
        result = solve(band, j_band)
    return result, band


# A resonance crossed at a steady sweep has the complex envelope P / (1 + j t / τ) (one degree
# of freedom; t from the peak, τ half the −3 dB passage time), whose spectrum is the one-sided
# exponential 2π τ P exp(−2π τ |f|). The filter's envelope low-pass 1 / (1 + (2 f / B)⁴) (s = 2,
# module doc of .vkf) keeps P (1 − L(π τ B)) of the peak, L(λ) = ∫ e^(−x) x⁴ / (λ⁴ + x⁴) dx:
# L(4) = 3.9 %, L(5) = 2.1 %, L(6) = 1.2 %, L(8) = 0.5 %.
# The passage seen through the band is broadened (τ is measured on the filtered envelope), so
# the fixed point of B = c / τ_measured sits below c / τ: c = 8 / π (L = 0.5 % nominal) lands
# within about 1 % of the true peak.
PEAK_BAND_TAU = 8.0 / math.pi
# The band at a peak may reach one order frequency: the envelope then low-passes at half of it,
# so what sits at zero frequency (trend residue) or at twice the order frequency is still
# divided by 17 (H at twice the cutoff), and only inside the peak's window.
PEAK_CAP_ORDERS = 1.0
PEAK_WINDOW_TAU = 3.0  # the band is wide within this many τ of the peak (then tapers as long)
PEAK_PASSES = 3  # re-estimates of τ from the sharper envelope (the first is filter-broadened)
# A peak whose τ is under this many periods of the band is the filter's own noise (the
# envelope cannot change faster than about 1 / (π B)): a resonance resolves (τ B above 1.5 in
# the first pass of every analytic run-up, noise about 0.3).
RESOLVED_TAU_BAND = 0.8
# Around a peak the jointly tracked neighbours are held stiff (full band STIFF_BAND_HZ): a
# neighbour that may bend takes the part of the passage's one-sided spectrum that falls in its
# band (e^(−2π τ f) at the half-order spacing f: 12 % of a 60 rpm wide peak crossed at 405 rpm/s
# with a 4 Hz neighbour band, 1 % at 0.1 Hz). The window is long (the passage's 1 / t tails
# pull a free neighbour at the window's ends too: 4 % lost at 5 τ, 1 % at 20 τ); a neighbour
# that is constant or changes slowly there (the engine half orders) is modelled as before.
STIFF_WINDOW_TAU = 20.0
NEIGHBOUR_REACH = -math.log(0.005)
STIFF_BAND_HZ = 0.1


def _peak_caps(ctx: _Context) -> np.ndarray:
    """Largest full band at a peak, in orders of the reference, per requested order: one order
    frequency, and three times the spacing to another requested order (neighbours are held
    stiff there, so the half-order spacing no longer caps it)."""
    s = ctx.settings
    caps = []
    for o in s.orders:
        others = min((abs(o - p) for p in s.orders if p != o), default=math.inf)
        caps.append(min(PEAK_CAP_ORDERS * o, 3.0 * others))
    return np.array(caps)[:, None]


def _widen_at_peaks(
    amp: np.ndarray,
    band: np.ndarray,
    j_band: np.ndarray,
    limits: tuple[np.ndarray, np.ndarray],
    rate_hz: float,
) -> tuple[np.ndarray, np.ndarray] | None:
    """Bands widened around each requested order's peak and neighbours stiffened there, or
    ``None`` when every peak is already covered (within 5 %) and far enough from the
    neighbours. ``limits`` = (largest band at a peak, distance to the nearest jointly tracked
    neighbour), both Hz of shape ``(K, N)``."""
    peak_cap, spacing_hz = limits
    t = None
    new_band, new_j = band.copy(), j_band.copy()
    changed = False
    for i in range(band.shape[0]):
        passage = _peak_passage(amp[i], rate_hz)
        if passage is None:
            continue
        at, tau = passage
        here = float(band[i, at])
        if tau * here < RESOLVED_TAU_BAND:
            continue  # narrower than the filter resolves: its noise, not a resonance
        wider = min(PEAK_BAND_TAU / tau, float(peak_cap[i, at])) > 1.05 * here
        # the passage's spectrum at the neighbours' lines, e^(−2π τ d): below 0.5 % they
        # take nothing worth a solve (a broad or slow passage)
        near = 2.0 * math.pi * tau * float(spacing_hz[i, at]) < NEIGHBOUR_REACH
        loose = bool(np.any(new_j[:, at] > STIFF_BAND_HZ / 0.95))
        if not (wider or (near and loose)):
            continue
        if t is None:
            t = np.arange(band.shape[1]) / rate_hz
        centre = at / rate_hz
        weight = _window(t, centre, PEAK_WINDOW_TAU * tau + 1.0 / here)
        wide = np.minimum(PEAK_BAND_TAU / tau, peak_cap[i])
        new_band[i] = np.maximum(band[i], band[i] + (wide - band[i]) * weight)
        j_weight = _window(t, centre, STIFF_WINDOW_TAU * tau + 1.0 / here)
        new_j = np.minimum(new_j, new_j + (STIFF_BAND_HZ - new_j) * j_weight[None, :])
        changed = True
    return (new_band, new_j) if changed else None


def _window(t: np.ndarray, centre: float, inner: float) -> np.ndarray:
    """1 within ``inner`` of ``centre``, a raised-cosine taper to 0 over as long again."""
    dist = np.abs(t - centre)
    taper = np.clip((2.0 * inner - dist) / inner, 0.0, 1.0)
    return np.where(dist <= inner, 1.0, 0.5 - 0.5 * np.cos(np.pi * taper))


def _peak_passage(amp: np.ndarray, rate_hz: float) -> tuple[int, float] | None:
    """Sample of the main peak of an envelope and ``τ`` (s), half its −3 dB duration; ``None``
    when no peak stands out (at least twice the median) or it has no −3 dB side."""
    n = len(amp)
    edge = max(1, n // 50)  # the ends of a Vold-Kalman envelope are less certain
    core = amp[edge : n - edge]
    if len(core) < 3:
        return None
    i = int(np.argmax(core))
    if core[i] < 2.0 * np.median(core):
        return None  # no resonance standing out of the envelope: keep the band
    level = core[i] / math.sqrt(2.0)
    left = np.flatnonzero(core[i::-1] < level)
    right = np.flatnonzero(core[i:] < level)
    sides = [int(s[0]) for s in (left, right) if len(s)]
    if not sides:
        return None
    duration_s = (sum(sides) if len(sides) == 2 else 2 * sides[0]) / rate_hz
    return i + edge, max(0.5 * duration_s, 1e-9)


def _band_for_envelope(amp: np.ndarray, rate_hz: float) -> float | None:
    """``4 / τ`` (Hz) for the main peak of an envelope, ``τ`` = half its −3 dB duration."""
    passage = _peak_passage(amp, rate_hz)
    return None if passage is None else 4.0 / passage[1]
