"""Compiled kernels of edges -> speed, used once numba is loaded (a pulse signal's edges load it).

Each computes, in one pass and without numpy temporaries, the same floating-point operations in
the same order as the numpy code it stands in for, so its numbers are the same to the last bit
(``tests/ingest/test_speed_kernels.py`` compares them on random and adversarial inputs):

- :func:`spline_at`: ``ingest.speed.natural_spline`` (scipy's ``CubicSpline(bc_type="natural")``):
  the tridiagonal system solved as LAPACK's ``gtsv`` solves it (partial pivoting: the natural
  end rows are not always dominant), the sorted outputs of each piece evaluated in the back
  substitution's pass;
- :func:`interval_speeds`: the intervals' middles and point speeds of ``_resampled_speed``;
- :func:`median_of`: ``np.median`` (the middle element, or the mean of the two middle ones,
  found by a histogram selection on a copy; NaN when any value is NaN), also of absolute
  deviations;
- :func:`tooth_sums`: the per-tooth sums and counts of ``estimate_tooth_spacing``;
- :func:`snr_spread`: the pitch-normalised intervals and the median absolute deviation of their
  second differences of ``diagnostics.timing_snr_db``.

An ingest without pulse trains never compiles nor imports them (:mod:`ingest.lazy_jit`); the
numpy paths stay for it.
"""

from __future__ import annotations

import sys

import numpy as np

from torsion.vocabulary import rpm_from_rad_s

from .lazy_jit import compiled

USE_KERNELS = True  # False: the numpy paths even with numba loaded (the tests compare both)


def numba_loaded() -> bool:
    """True when numba is imported already (then the compiled kernels cost no import) and
    :data:`USE_KERNELS` is set."""
    return USE_KERNELS and "numba" in sys.modules


def kernel(name: str):
    """The compiled kernel ``name`` of this module (compiled or loaded from the cache on first
    use, with the helpers it calls)."""
    function = globals()[name]
    helpers = _HELPERS.get(name, ())
    return compiled(getattr(function, "py_func", function), helpers)


def spline_at(x, y, at, lo, hi, first, rate, to_rpm, out):
    """``out[j]``: the natural cubic spline through ``(x, y)`` at ``min(max(at[j], lo), hi)``
    (``lo``/``hi`` = -inf/inf: no clipping), as ``ingest.speed.natural_spline`` computes it.
    ``at`` is sorted, so each piece is evaluated as soon as its slopes are known, in the back
    substitution's pass (whose divisions' latency the evaluation fills). With
    ``rate > 0`` the outputs are the grid ``at[j] = (first + j) / rate`` (``at`` written, as
    ``np.arange(first, first + len(at)) / rate``); ``to_rpm``: ``out`` in rpm
    (``torsion.vocabulary.rpm_from_rad_s``, compiled with it: the same arithmetic). Returns
    False (``out`` unfinished) when the system is singular (``gtsv``'s ``info > 0``)."""
    n = x.shape[0]
    dx = np.empty(n - 1)
    slope = np.empty(n - 1)
    # the tridiagonal system of CubicSpline with natural ends: diagonal d, super du, sub dl;
    # each row built just before it is eliminated
    d = np.empty(n)
    du = np.empty(n - 1)
    dl = np.empty(n - 1)
    b = np.empty(n)
    dx[0] = x[1] - x[0]
    slope[0] = (y[1] - y[0]) / dx[0]
    d[0], du[0] = 2 * dx[0], dx[0]
    b[0] = -0.0 + 3 * (y[1] - y[0])
    # LAPACK's dgtsv for one right-hand side: Gaussian elimination with partial pivoting (a
    # row interchange where the natural end's row is not dominant), dl becoming the second
    # superdiagonal
    for i in range(n - 1):
        if i + 1 < n - 1:  # row i + 1, an inner row
            dx[i + 1] = x[i + 2] - x[i + 1]
            slope[i + 1] = (y[i + 2] - y[i + 1]) / dx[i + 1]
            d[i + 1] = 2 * (dx[i] + dx[i + 1])
            b[i + 1] = 3 * (dx[i + 1] * slope[i] + dx[i] * slope[i + 1])
            du[i + 1] = dx[i]
            dl[i] = dx[i + 1]
        else:  # the last row, natural end
            d[n - 1] = 2 * dx[n - 2]
            b[n - 1] = 0.0 + 3 * (y[n - 1] - y[n - 2])
            dl[n - 2] = dx[n - 2]
        if abs(d[i]) >= abs(dl[i]):
            if d[i] == 0.0:
                return False
            fact = dl[i] / d[i]
            d[i + 1] = d[i + 1] - fact * du[i]
            b[i + 1] = b[i + 1] - fact * b[i]
            dl[i] = 0.0
        else:
            fact = d[i] / dl[i]
            d[i] = dl[i]
            temp = d[i + 1]
            d[i + 1] = du[i] - fact * temp
            if i < n - 2:
                dl[i] = du[i + 1]
                du[i + 1] = -fact * dl[i]
            du[i] = temp
            temp = b[i]
            b[i] = b[i + 1]
            b[i + 1] = temp - fact * b[i + 1]
    if d[n - 1] == 0.0:
        return False
    s = b
    s[n - 1] = b[n - 1] / d[n - 1]
    if rate > 0.0:  # the grid first: a loop of divisions alone runs in vector registers
        for j in range(at.shape[0]):
            at[j] = (first + j) / rate
    j = at.shape[0] - 1  # the last output not evaluated yet
    for i in range(n - 2, -1, -1):
        if i == n - 2:
            s[i] = (b[i] - du[i] * s[i + 1]) / d[i]
        else:
            s[i] = (b[i] - du[i] * s[i + 1] - dl[i] * s[i + 2]) / d[i]
        # Hermite coefficients (highest power first: c0 h^3 + c1 h^2 + s h + y), as in
        # natural_spline
        t = (s[i] + s[i + 1] - 2 * slope[i]) / dx[i]
        c1 = (slope[i] - s[i]) / dx[i] - t
        c0 = t / dx[i]
        xi, yi, si = x[i], y[i], s[i]
        while j >= 0:  # the outputs in this piece: at or after x[i] (all the rest in piece 0)
            a = at[j]
            a = lo if a < lo else a  # np.clip(at, lo, hi)
            a = hi if a > hi else a
            if i > 0 and a < xi:
                break
            h = a - xi
            h2 = h * h
            value = yi + si * h + c1 * h2 + c0 * (h2 * h)
            out[j] = rpm_from_rad_s(value) if to_rpm else value
            j -= 1
    return True


def interval_speeds(times, spacing, use_spacing, teeth, scale, middle, values):
    """The middles of the edge intervals and the speeds there to fourth order, as
    ``ingest.speed._resampled_speed`` and ``_point_values`` compute them: each interval's mean
    speed ``scale * spacing[j % teeth] / interval`` (``scale`` without ``use_spacing``), less
    a 24th of its second difference (the ends kept). Returns the shortest interval."""
    count = times.shape[0] - 1
    shortest = np.inf
    tooth = 0  # j % teeth
    for j in range(count):
        interval = times[j + 1] - times[j]
        shortest = interval if interval < shortest else shortest
        pitch = scale * spacing[tooth] if use_spacing else scale
        tooth = tooth + 1 if tooth + 1 < teeth else 0
        middle[j] = 0.5 * (times[j] + times[j + 1])
        values[j] = pitch / interval  # the means, corrected below
    if count >= 3:
        before, here = values[0], values[1]
        for j in range(1, count - 1):
            after = values[j + 1]
            values[j] = here - (after - 2.0 * here + before) / 24.0
            before, here = here, after
    return shortest


def _select(a, lo, hi, k):
    """Rearranges ``a[lo:hi]`` so that ``a[k]`` holds the element of rank ``k`` (quickselect,
    median-of-three pivot; no NaN)."""
    hi -= 1
    while hi > lo:
        mid = (lo + hi) >> 1
        if a[mid] < a[lo]:
            a[mid], a[lo] = a[lo], a[mid]
        if a[hi] < a[lo]:
            a[hi], a[lo] = a[lo], a[hi]
        if a[hi] < a[mid]:
            a[hi], a[mid] = a[mid], a[hi]
        pivot = a[mid]
        i, j = lo, hi
        while i <= j:
            while a[i] < pivot:
                i += 1
            while a[j] > pivot:
                j -= 1
            if i <= j:
                a[i], a[j] = a[j], a[i]
                i += 1
                j -= 1
        if k <= j:
            hi = j
        elif k >= i:
            lo = i
        else:
            return


RANK_BINS = 1024  # buckets of the histogram selection (_rank)


def _rank(work, n, k0, k1):
    """The elements of rank ``k0`` and ``k1`` (``k0 <= k1 <= k0 + 1``) of ``work[:n]`` (no NaN;
    ``work`` rearranged): a histogram of the values' range finds the buckets holding those
    ranks, their elements are kept and bucketed again, until a few are left to sort (a
    quickselect when the buckets cannot split them). Branch-light where a quickselect's
    comparisons are coin tosses (noise)."""
    counts = np.empty(RANK_BINS, dtype=np.int64)
    while n > 48:
        lo = hi = work[0]
        for i in range(1, n):
            v = work[i]
            lo = v if v < lo else lo
            hi = v if v > hi else hi
        if lo == hi:
            return lo, lo
        scale = RANK_BINS / (hi - lo)
        if not (scale < np.inf and scale > 0.0):  # a range too wide or too narrow to bucket
            break
        counts[:] = 0
        for i in range(n):
            b = int((work[i] - lo) * scale)
            b = b if b < RANK_BINS else RANK_BINS - 1
            counts[b] += 1
        first, passed = 0, 0
        while passed + counts[first] <= k0:
            passed += counts[first]
            first += 1
        last, through = first, passed + counts[first]
        while through <= k1:
            last += 1
            through += counts[last]
        m = 0
        for i in range(n):
            v = work[i]
            b = int((v - lo) * scale)
            b = b if b < RANK_BINS else RANK_BINS - 1
            if first <= b <= last:
                work[m] = v
                m += 1
        if m == n:  # every value in the buckets of the two ranks
            break
        n, k0, k1 = m, k0 - passed, k1 - passed
    if n > 48:
        _select(work, 0, n, k1)
        upper = work[k1]
        lower = upper
        if k0 < k1:  # the largest of the lower part: the element of rank k1 - 1
            lower = work[0]
            for i in range(1, k1):
                lower = work[i] if work[i] > lower else lower
        return lower, upper
    for i in range(1, n):  # insertion sort of the few left
        v = work[i]
        j = i - 1
        while j >= 0 and work[j] > v:
            work[j + 1] = work[j]
            j -= 1
        work[j + 1] = v
    return work[k0], work[k1]


def _median_in_place(work, n):
    """``np.median(work[:n])`` (no NaN), ``work`` rearranged."""
    half = n // 2
    if n % 2:
        return _rank(work, n, half, half)[1]
    lower, upper = _rank(work, n, half - 1, half)
    return (lower + upper) / 2.0


def median_of(values, centre, absolute, work):
    """``np.median(values)``, or with ``absolute`` ``np.median(np.abs(values - centre))``
    (float64, at least one value; NaN when one is NaN); ``work``: scratch, as long."""
    n = values.shape[0]
    nan = False
    if absolute:  # two loops without a branch (they vectorise), the NaN test after
        for i in range(n):
            v = values[i]
            nan |= v != v
            work[i] = abs(v - centre)
    else:
        for i in range(n):
            v = values[i]
            nan |= v != v
            work[i] = v
    if nan:
        return np.nan
    return _median_in_place(work, n)


def ranks_of(values, n, k0, k1, work):
    """The elements of rank ``k0`` and ``k1`` (``k0 <= k1 <= k0 + 1``) of ``values[:n]`` as
    float64 (NaN, NaN when one is NaN); ``work``: scratch, ``n`` long."""
    nan = False
    for i in range(n):
        v = np.float64(values[i])
        nan |= v != v
        work[i] = v
    if nan:
        return np.nan, np.nan
    return _rank(work, n, k0, k1)


def tooth_sums(intervals, teeth, weights, use_weights, sums, counts):
    """The per-tooth sums of ``interval * teeth / (mean interval of the revolution centred on
    it)`` and their counts over the usable intervals, as ``estimate_tooth_spacing`` adds them
    by ``np.bincount`` (index order); ``weights`` (bool) limit them when ``use_weights``."""
    count = intervals.shape[0]
    n = teeth
    cumulative = np.empty(count + 1)
    cumulative[0] = 0.0
    total = 0.0
    for i in range(count):
        total += intervals[i]
        cumulative[i + 1] = total
    for i in range(n):
        sums[i] = 0.0
        counts[i] = 0
    odd = n % 2 == 1
    tooth = -1  # k % n
    for k in range(count):
        tooth = tooth + 1 if tooth + 1 < n else 0
        if odd:
            start = k - (n - 1) // 2
            if start < 0 or start + n > count:
                continue
            centred = cumulative[start + n] - cumulative[start]
        else:
            start = k - n // 2
            if start < 0 or start + 1 + n > count:
                continue
            a = cumulative[start + n] - cumulative[start]
            b = cumulative[start + 1 + n] - cumulative[start + 1]
            centred = 0.5 * (a + b)
        if use_weights and not weights[k]:
            continue
        ratio = intervals[k] * n / centred
        if np.isfinite(ratio):
            sums[tooth] += ratio
            counts[tooth] += 1


def snr_spread(times, spacing, teeth, use_spacing, intervals, work):
    """The median absolute deviation of ``np.diff(intervals, 2)`` (NaN when one is NaN), the
    ``intervals`` (filled: the edge intervals, over ``spacing[j % teeth]`` when
    ``use_spacing``) as ``timing_snr_db`` computes them; ``work``: scratch, ``len(times) - 3``."""
    count = times.shape[0] - 1
    tooth = 0  # j % teeth
    for j in range(count):
        v = times[j + 1] - times[j]
        if use_spacing:
            v = v / spacing[tooth]
        tooth = tooth + 1 if tooth + 1 < teeth else 0
        intervals[j] = v
    m = count - 2
    nan = False
    for j in range(m):  # without a branch (vectorised), the NaN test after
        v = (intervals[j + 2] - intervals[j + 1]) - (intervals[j + 1] - intervals[j])
        nan |= v != v
        work[j] = v
    if nan:
        return np.nan
    centre = _median_in_place(work, m)
    for j in range(m):  # the differences again: the selection rearranged them
        v = (intervals[j + 2] - intervals[j + 1]) - (intervals[j + 1] - intervals[j])
        work[j] = abs(v - centre)
    return _median_in_place(work, m)


_HELPERS = {
    "spline_at": (rpm_from_rad_s,),
    "median_of": (_select, _rank, _median_in_place),
    "snr_spread": (_select, _rank, _median_in_place),
    "ranks_of": (_select, _rank),
}


def median(values: np.ndarray) -> float:
    """``np.median(values)`` (a 1-D array), by :func:`median_of` once numba is loaded."""
    values = np.asarray(values)
    if numba_loaded() and values.dtype == np.float64 and values.ndim == 1 and len(values):
        return kernel("median_of")(values, 0.0, False, np.empty(len(values)))
    return np.median(values)


def median_abs_deviation(values: np.ndarray, centre: float) -> float:
    """``np.median(np.abs(values - centre))``, by :func:`median_of` once numba is loaded."""
    values = np.asarray(values)
    if numba_loaded() and values.dtype == np.float64 and values.ndim == 1 and len(values):
        return kernel("median_of")(values, float(centre), True, np.empty(len(values)))
    return np.median(np.abs(values - centre))


def percentiles(values: np.ndarray, q: tuple[float, ...]) -> list[float]:
    """``np.percentile(np.asarray(values, np.float64), q)`` (1-D, linear interpolation), its
    order statistics by :func:`ranks_of` once numba is loaded, and numpy's arithmetic on them
    (the virtual index ``(n - 1) q / 100``, its floor and the two-sided lerp): the same
    numbers."""
    values = np.asarray(values)
    n = len(values)
    if not (numba_loaded() and values.ndim == 1 and n and values.dtype.kind == "f"):
        return list(np.percentile(np.asarray(values, dtype=np.float64), q))
    select = kernel("ranks_of")
    work = np.empty(n)
    out = []
    for quantile in np.true_divide(q, 100):
        virtual = float((n - 1) * quantile)
        if virtual >= n - 1:  # numpy takes the last (largest) element
            below = above = select(values, n, n - 1, n - 1, work)[0]
            gamma = virtual + 1.0  # as numpy's (its indexes set to -1)
        else:
            previous = np.floor(virtual)
            below, above = select(values, n, int(previous), int(previous) + 1, work)
            gamma = virtual - previous
        diff = above - below
        value = below + diff * gamma
        if gamma >= 0.5:
            value = above - diff * (1 - gamma)
        out.append(float(value))
    return out
