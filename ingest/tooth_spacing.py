"""Tooth-spacing (pitch) errors of a pulse wheel, and the engine orders they must not take.

Unequal tooth pitch makes false orders at multiples of the once-per-revolution order. Each
interval is divided by one revolution's mean interval centred on it (a revolution is the same
whatever the pitch errors); averaged per tooth over all revolutions this gives each tooth's
relative pitch (cf. Resor et al., JSV 286 (2005)). Vibration locked to the shaft angle (engine
orders) repeats every revolution as a pitch error does: :func:`engine_harmonics` and
:func:`inseparable_orders` say which harmonics of the pattern the engine orders fall on.
"""

from __future__ import annotations

import numpy as np

from .errors import IngestError
from .speed_kernels import kernel, numba_loaded

ENGINE_ORDER_STEP = 0.5  # a four-stroke engine excites every half order of its crankshaft
DEFAULT_MAX_ENGINE_ORDER = 12.0  # engine orders of interest: half orders up to this one
RATIO_UNCERTAINTY = 0.005  # relative: a ratio measured over a run (clutch slip, backlash)


def shaft_ratio_from_engine(
    edge_times_s: np.ndarray, teeth: int, engine_time_s: np.ndarray, engine_rpm: np.ndarray
) -> float | None:
    """This shaft's speed over the engine's: the median over the run of their ratio.

    Both speeds are means over the same windows of one shaft revolution (``teeth`` intervals:
    free of pitch errors, and of every vibration locked to the revolution, which an
    instantaneous engine speed is not). ``None`` without overlap.
    """
    times = np.asarray(edge_times_s, dtype=np.float64)
    if len(times) <= teeth + 1:
        return None
    rev_time = times[teeth:] - times[:-teeth]
    engine_time_s = np.asarray(engine_time_s, dtype=np.float64)
    engine_rpm = np.asarray(engine_rpm, dtype=np.float64)
    ok = np.isfinite(engine_rpm)
    if ok.sum() < 2:
        return None
    t_e, rpm_e = engine_time_s[ok], np.abs(engine_rpm[ok])
    start, end = times[:-teeth], times[teeth:]
    inside = (start >= t_e[0]) & (end <= t_e[-1])
    if not inside.any():
        return None
    # engine revolutions × 60 (rpm·s) by the trapezoidal integral, then its mean over each window
    turns = np.concatenate(([0.0], np.cumsum(0.5 * (rpm_e[1:] + rpm_e[:-1]) * np.diff(t_e))))
    engine = (np.interp(end[inside], t_e, turns) - np.interp(start[inside], t_e, turns)) / (
        rev_time[inside]
    )
    shaft = 60.0 / rev_time[inside]
    good = np.abs(engine) > 1.0
    if not good.any():
        return None
    return float(np.median(shaft[good] / np.abs(engine[good])))


def engine_harmonics(
    teeth: int,
    shaft_ratio: float,
    revolutions: float,
    max_engine_order: float = DEFAULT_MAX_ENGINE_ORDER,
) -> dict[int, float]:
    """Tooth-pattern harmonics an engine order of interest falls on: ``{harmonic: engine order}``.

    Engine half order ``k`` (0.5, 1, … ``max_engine_order``) turns at ``k × engine speed``,
    i.e. at shaft order ``k / shaft_ratio`` (``shaft_ratio`` = shaft speed / engine speed). The
    pitch-error pattern of a ``teeth`` wheel has harmonics ``m = 1 … teeth / 2`` of the shaft;
    averaged per tooth over ``revolutions`` revolutions, a vibration ``δ`` shaft orders off a
    harmonic leaks into it by ``|sin(π δ R) / (R sin(π δ))|``, so harmonics within
    ``δ < 1.5 / R`` of an engine order cannot be told from it; nor within the uncertainty of a
    measured ratio (``RATIO_UNCERTAINTY`` of the shaft order): they are returned.
    """
    if not shaft_ratio > 0:
        raise IngestError(f"shaft ratio must be positive, got {shaft_ratio!r}")
    base_tol = 1.5 / max(revolutions, 1.0)
    found: dict[int, float] = {}
    steps = int(np.floor(max_engine_order / ENGINE_ORDER_STEP + 1e-9))
    for j in range(1, steps + 1):
        k = j * ENGINE_ORDER_STEP
        shaft_order = k / shaft_ratio
        m = round(shaft_order)
        tol = max(base_tol, RATIO_UNCERTAINTY * shaft_order)
        if 1 <= m <= teeth // 2 and abs(shaft_order - m) < tol:
            found.setdefault(m, k)
    return found


# Leak of an engine order into the per-tooth pitch estimate (see :func:`inseparable_orders`):
# above LOCKED_LEAK the order is angle-locked to the pitch harmonic over the run (keeping the
# harmonic keeps the order whole), below SEPARATED_LEAK the estimate averages it out.
LOCKED_LEAK = 0.9
SEPARATED_LEAK = 0.1


def order_leak(delta_orders: float, revolutions: float) -> float:
    """Share of a vibration ``δ`` shaft orders off a pitch harmonic that the per-tooth average
    over ``revolutions`` revolutions takes for pitch error: ``|sin(π δ R) / (R sin(π δ))|``
    (the Dirichlet kernel; 1 when locked, ``δ = 0``)."""
    r = max(float(revolutions), 1.0)
    x = np.pi * float(delta_orders)
    if abs(np.sin(x)) < 1e-12:
        return 1.0
    return float(abs(np.sin(x * r) / (r * np.sin(x))))


def inseparable_orders(
    teeth: int,
    shaft_ratio: float,
    revolutions: float,
    max_engine_order: float = DEFAULT_MAX_ENGINE_ORDER,
) -> list[tuple[int, float, float, float]]:
    """Engine orders of interest this run cannot separate from a pitch harmonic of this shaft.

    ``[(harmonic m, engine order k, δ = shaft order − m, leak)]`` for the engine half orders
    ``k`` up to ``max_engine_order`` whose shaft order ``k / shaft_ratio`` lies next to a
    harmonic ``m ≤ teeth / 2`` with a leak (:func:`order_leak`) between ``SEPARATED_LEAK`` and
    ``LOCKED_LEAK``. An order locked to the harmonic (engine side, or a gear that maps it onto
    one exactly; also when ``δ`` is within the uncertainty of a measured ratio,
    ``RATIO_UNCERTAINTY`` of the shaft order) is kept whole by leaving the harmonic
    uncompensated; an order far enough off is averaged out of the estimate. In between neither
    is right: compensating removes the leaked share of the order, keeping the harmonic leaves
    its pitch error ``δ`` shaft orders from the order, which tracking over the same run cannot
    tell apart either.
    """
    if not shaft_ratio > 0:
        raise IngestError(f"shaft ratio must be positive, got {shaft_ratio!r}")
    found: list[tuple[int, float, float, float]] = []
    steps = int(np.floor(max_engine_order / ENGINE_ORDER_STEP + 1e-9))
    for j in range(1, steps + 1):
        k = j * ENGINE_ORDER_STEP
        shaft_order = k / shaft_ratio
        m = round(shaft_order)
        if not 1 <= m <= teeth // 2:
            continue
        delta = shaft_order - m
        if abs(delta) <= RATIO_UNCERTAINTY * shaft_order:
            continue  # locked to the harmonic within what the ratio is known to
        leak = order_leak(delta, revolutions)
        if SEPARATED_LEAK < leak < LOCKED_LEAK:
            found.append((m, k, delta, leak))
    return found


def estimate_tooth_spacing(
    edge_times_s: np.ndarray,
    teeth: int,
    weights: np.ndarray | None = None,
    keep_orders: tuple[float, ...] | None = None,
    keep_harmonics: tuple[int, ...] | None = None,
    allow_unmeasured: bool = False,
) -> np.ndarray | None:
    """Relative pitch of each tooth (mean 1) from edges whose tooth index is k mod ``teeth``.

    Each interval over the mean interval of the revolution centred on it, averaged per tooth.
    Returns None with fewer than three revolutions of usable intervals.

    Vibration locked to the shaft angle (engine orders on a crankshaft-speed shaft) repeats every
    revolution exactly as a pitch error does, so the two cannot be told apart from the run itself.
    ``keep_orders`` lists shaft orders (and their multiples) whose harmonics of the estimated
    pattern are left out of the compensation, so real vibration at those orders is not removed;
    the pitch errors' share at those orders then stays (for that, estimate the pattern on a
    segment without such vibration with ``calibration_s``, or give a measured ``tooth_spacing``).
    ``keep_harmonics`` lists harmonics of the pattern to leave out directly (see
    :func:`engine_harmonics`).
    """
    intervals = np.diff(edge_times_s)
    n, count = teeth, len(intervals)
    if count < 3 * n + n:
        return None
    if numba_loaded() and intervals.dtype == np.float64 and intervals.ndim == 1:
        # the same sums in one compiled pass (ingest.speed_kernels.tooth_sums)
        sums, counts = np.empty(n), np.empty(n, dtype=np.int64)
        use = weights is not None
        flags = np.ascontiguousarray(weights > 0) if use else np.ones(1, dtype=bool)
        kernel("tooth_sums")(intervals, int(n), flags, use, sums, counts)
    else:
        sums, counts = _tooth_sums(intervals, n, weights)
    return _spacing_from_sums(sums, counts, n, keep_orders, keep_harmonics, allow_unmeasured)


def _tooth_sums(intervals: np.ndarray, n: int, weights) -> tuple[np.ndarray, np.ndarray]:
    """Per tooth (interval index mod ``n``): the sum of each usable interval over the mean
    interval of the revolution centred on it, and their count (numpy)."""
    count = len(intervals)
    cumulative = np.concatenate(([0.0], np.cumsum(intervals)))
    # revolution time of the N intervals starting at interval i: exact whatever the pitch errors
    revolution = cumulative[n:] - cumulative[:-n]  # index i = window [i, i + n)
    k = np.arange(count)
    if n % 2:
        start = k - (n - 1) // 2
        valid = (start >= 0) & (start + n <= count)
        centred = np.where(valid, revolution[np.clip(start, 0, len(revolution) - 1)], np.nan)
    else:
        start = k - n // 2
        valid = (start >= 0) & (start + 1 + n <= count)
        a = revolution[np.clip(start, 0, len(revolution) - 1)]
        b = revolution[np.clip(start + 1, 0, len(revolution) - 1)]
        centred = np.where(valid, 0.5 * (a + b), np.nan)
    ratio = intervals * n / centred
    usable = valid & np.isfinite(ratio)
    if weights is not None:
        usable &= weights > 0
    tooth = k % n
    sums = np.bincount(tooth[usable], weights=ratio[usable], minlength=n)
    counts = np.bincount(tooth[usable], minlength=n)
    return sums, counts


def _spacing_from_sums(sums, counts, n, keep_orders, keep_harmonics, allow_unmeasured):
    """The relative pitch per tooth from :func:`_tooth_sums`, the harmonics ``keep_orders``
    and ``keep_harmonics`` left out (see :func:`estimate_tooth_spacing`); None when a tooth
    has fewer than three ratios (without ``allow_unmeasured``) or none has."""
    measured = counts >= 3
    if not measured.any() or (not allow_unmeasured and not measured.all()):
        return None
    if measured.all():
        spacing = sums / counts
        spacing = spacing / spacing.mean()
    else:
        # the pitches of a missing-tooth gap are not measured one by one: they are taken as
        # nominal, the measured teeth relative to their own mean (a bias common to every
        # ratio, e.g. from the acceleration, must not pile up on the gap)
        spacing = np.ones(n)
        measured_ratio = sums[measured] / counts[measured]
        spacing[measured] = measured_ratio / measured_ratio.mean()
    if keep_orders or keep_harmonics:
        pattern = np.fft.rfft(spacing - 1.0)
        harmonics = np.arange(len(pattern))
        for order in keep_orders or ():
            if order <= 0:
                raise IngestError(f"keep_orders must be positive shaft orders, got {order!r}")
            multiple = harmonics / order
            pattern[(harmonics > 0) & (np.abs(multiple - np.round(multiple)) < 1e-9)] = 0.0
        for m in keep_harmonics or ():
            if 0 < m < len(pattern):
                pattern[m] = 0.0
        spacing = 1.0 + np.fft.irfft(pattern, n)
    return spacing


def _engine_keep(
    times: np.ndarray,
    teeth: int,
    keep_orders,
    shaft_ratio: float | None,
    engine_speed,
    max_engine_order: float,
    warnings: list[str],
) -> tuple[int, ...] | None:
    """Harmonics of the pitch pattern the engine orders fall on (None: not known or overridden)."""
    if keep_orders:
        return None  # the user's override
    if shaft_ratio is None and engine_speed is not None:
        shaft_ratio = shaft_ratio_from_engine(times, teeth, engine_speed[0], engine_speed[1])
        if shaft_ratio is None:
            warnings.append(
                "no overlap with the engine speed: its orders cannot be mapped onto this shaft, "
                "and the tooth-spacing estimate may take them for pitch errors (give keep_orders)"
            )
            return None
    if shaft_ratio is None:
        return None
    revolutions = (len(times) - 1) / teeth
    found = engine_harmonics(teeth, shaft_ratio, revolutions, max_engine_order)
    # each tooth's pitch is averaged over the revolutions whose centred window fits: one less
    clashes = inseparable_orders(teeth, shaft_ratio, max(revolutions - 1.0, 1.0), max_engine_order)
    if clashes:
        # only what cannot be separated: orders locked to a harmonic (kept whole) or far
        # enough off it (averaged out) are the compensation working as designed
        pairs = "; ".join(
            f"engine order {k:g} = shaft order {m + d:.4g}, next to pitch harmonic {m} "
            f"({leak:.0%} of it would be taken for pitch error)"
            for m, k, d, leak in clashes
        )
        warnings.append(
            f"engine orders this run cannot separate from tooth-pitch harmonics of this shaft "
            f"(speed {shaft_ratio:.4g} x engine, {teeth}-tooth wheel, {revolutions:.0f} "
            f"revolutions): {pairs}. Those harmonics are left uncompensated, so their pitch "
            f"errors stay next to the orders; give a measured tooth_spacing, or a calibration_s "
            f"window without engine vibration, to separate them"
        )
    return tuple(sorted(found))


ALIGN_MIN_CORRELATION = 0.5  # below it a measured spacing is not placed by the data alone


def measured_positions(values, teeth: int, missing: int = 0) -> np.ndarray:
    """A measured tooth spacing as the relative pitch (mean 1) of each of the ``teeth``
    positions from the reference tooth: ``teeth`` values as they are, or on a missing-tooth
    wheel ``teeth - missing`` values, the last the gap, shared evenly by its positions."""
    values = np.asarray(values, dtype=np.float64)
    if values.ndim != 1 or not np.all(np.isfinite(values)) or not np.all(values > 0):
        raise IngestError("tooth_spacing must be positive numbers, one per tooth pitch")
    if len(values) == teeth:
        positions = values.copy()
    elif missing and len(values) == teeth - missing:
        positions = np.empty(teeth)
        positions[: teeth - missing - 1] = values[:-1]
        positions[teeth - missing - 1 :] = values[-1] / (missing + 1)
    else:
        counts = f"{teeth} or {teeth - missing}" if missing else f"{teeth}"
        raise IngestError(
            f"tooth_spacing holds {len(values)} pitches; the wheel has {counts} "
            f"({teeth} teeth{f', {missing} missing' if missing else ''})"
        )
    return positions / positions.mean()


def _roll_correlations(folded: np.ndarray, positions: np.ndarray, keep) -> np.ndarray:
    """Correlation coefficient of the run's per-tooth pattern ``folded`` (interval index mod
    teeth) with ``np.roll(positions, r)`` for every roll ``r``, the harmonics ``keep`` (engine
    orders: vibration in the run's pattern) left out of both."""
    teeth = len(positions)
    a, b = np.fft.rfft(folded - folded.mean()), np.fft.rfft(positions - positions.mean())
    for m in keep or ():
        if 0 < m < len(a):
            a[m] = b[m] = 0.0
    a[0] = b[0] = 0.0
    # sum_i a[i] b[(i - r) mod n] for every r, by the circular cross-correlation theorem
    corr = np.fft.irfft(a * np.conj(b), teeth)
    weight = np.ones(len(a))
    weight[1 : (teeth + 1) // 2] = 2.0  # rfft bins stand for two of the full spectrum
    norm = np.sqrt(np.sum(weight * np.abs(a) ** 2) * np.sum(weight * np.abs(b) ** 2)) / teeth
    return corr / norm if norm > 0 else np.zeros(teeth)


def align_measured(
    positions: np.ndarray,
    times: np.ndarray,
    weights: np.ndarray | None,
    reference: int | None,
    keep_harmonics,
    warnings: list[str],
    allow_unmeasured: bool = False,
) -> np.ndarray:
    """The measured ``positions`` (from :func:`measured_positions`) placed on the edges: the
    pitch of interval ``j`` is ``result[j % teeth]``.

    With a ``reference`` (the index of the edge of the first tooth: after a missing-tooth gap,
    or at an index pulse) the pattern starts there, and a warning says when the run's own
    pattern fits another roll clearly better (a spacing measured from another tooth, or of
    another wheel). Without one it is placed where it correlates best with the run's pattern
    (the harmonics ``keep_harmonics``, which carry engine orders, left out); a correlation below
    ``ALIGN_MIN_CORRELATION`` cannot place it, and the run's estimate is used instead (None)."""
    teeth = len(positions)
    run = estimate_tooth_spacing(times, teeth, weights, allow_unmeasured=allow_unmeasured)
    corr = _roll_correlations(run, positions, keep_harmonics) if run is not None else None
    if reference is not None:
        roll = int(reference) % teeth
        if corr is not None:
            best = int(np.argmax(corr))
            if best != roll and corr[best] > max(2.0 * corr[roll], ALIGN_MIN_CORRELATION):
                warnings.append(
                    f"the measured tooth_spacing fits this run best {(best - roll) % teeth} "
                    f"teeth on from the reference (correlation {corr[best]:.2f} against "
                    f"{corr[roll]:.2f}): check that it starts at the first tooth after the "
                    "gap or the index pulse, and that it is this wheel's"
                )
        return np.roll(positions, roll)
    if corr is None:
        warnings.append(
            "the measured tooth_spacing cannot be placed on this wheel without a reference "
            "(too few revolutions): not used"
        )
        return None
    best = int(np.argmax(corr))
    if corr[best] < ALIGN_MIN_CORRELATION:
        warnings.append(
            f"the measured tooth_spacing matches this run's tooth pattern at best by "
            f"{corr[best]:.2f} (below {ALIGN_MIN_CORRELATION:g}), so it cannot be placed on a "
            "wheel without a reference mark: the spacing estimated from the run is used instead "
            "(give an index channel, or check that the spacing is this wheel's)"
        )
        return None
    return np.roll(positions, best)
