"""The compiled kernels of pulses -> speed (``ingest.speed_kernels``, the median-of-nine of
``ingest.edge_repair``, the edge refinement of ``ingest.edge_refine``) against the code they
stand in for: scipy's ``CubicSpline`` and ``np.median``, the numpy paths (kept for ingests
without numba) and the refinement as it was before (:func:`_old_refined_edges`, its numpy
bookkeeping and loop copied here). Every comparison is bit for bit, on random and adversarial
inputs: dropouts, missing-tooth gaps, signal losses, short channels, one chunk against many."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import CubicSpline
from torsion.ingest import edge_refine, speed_kernels
from torsion.ingest.diagnostics import timing_snr_db
from torsion.ingest.edges import INIT_SAMPLES, EdgeDetector
from torsion.ingest.speed import _compiled_spline, edges_to_speed, natural_spline
from torsion.ingest.tooth_spacing import estimate_tooth_spacing

pytest.importorskip("numba")


@pytest.fixture
def numpy_paths(monkeypatch):
    """A switch to the numpy paths (numba stays loaded)."""

    def use(numpy: bool) -> None:
        monkeypatch.setattr(speed_kernels, "USE_KERNELS", not numpy)

    return use


def _same(a, b) -> bool:
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    return a.shape == b.shape and np.array_equal(a.view(np.int64), b.view(np.int64))


# ----------------------------------------------------------------------------------------------
# the natural spline


def _knots(rng, n: int, kind: str) -> np.ndarray:
    if kind == "even":
        return np.arange(n) * 1.2e-4 + 3.0
    if kind == "uneven":
        return np.cumsum(rng.uniform(0.1, 2.0, n)) * 1e-3
    # steps over many decades: the natural ends' rows are not dominant, gtsv swaps rows
    return np.cumsum(np.exp(rng.normal(0.0, 3.0, n)))


@pytest.mark.parametrize("kind", ["even", "uneven", "wild"])
@pytest.mark.parametrize("n", [3, 4, 5, 17, 1000])
def test_the_compiled_spline_gives_scipys_numbers(n, kind):
    rng = np.random.default_rng(n)
    for trial in range(6):
        x = _knots(rng, n, kind)
        y = rng.normal(1000.0, 50.0, n) * 10.0 ** rng.uniform(-3, 3)
        inside = rng.uniform(x[0], x[-1], 3 * n)
        at = np.concatenate([inside, x, np.nextafter(x, -np.inf)[1:], np.nextafter(x, np.inf)[:-1]])
        spline = CubicSpline(x, y, bc_type="natural", extrapolate=False)
        points = np.sort(at)
        for ascending in (None, True):
            got = _compiled_spline(x, y, points, ascending=ascending)
            assert _same(got, spline(points)), (n, kind, trial, ascending)
        assert _compiled_spline(x, y, at) is None  # unsorted: the numpy path's
        assert _same(natural_spline(x, y, at), spline(at))


def test_the_compiled_spline_clamps_as_np_clip_and_matches_the_numpy_path(numpy_paths):
    rng = np.random.default_rng(7)
    x = np.cumsum(rng.uniform(0.5, 1.5, 300))
    y = rng.normal(size=300)
    grid = np.linspace(x[0] - 5.0, x[-1] + 5.0, 2000)  # outputs beyond both ends
    clipped = np.clip(grid, x[0], x[-1])
    got = _compiled_spline(x, y, grid, x[0], x[-1], True)
    assert _same(got, CubicSpline(x, y, bc_type="natural")(clipped))
    numpy_paths(True)
    assert _same(natural_spline(x, y, clipped), got)
    numpy_paths(False)
    assert _same(natural_spline(x, y, clipped), got)


def test_a_singular_spline_is_left_to_numpy():
    x = np.array([0.0, 0.0, 1.0, 2.0])  # a repeated knot
    assert _compiled_spline(x, np.ones(4), np.array([0.5])) is None


# ----------------------------------------------------------------------------------------------
# medians


def _median_cases(rng) -> list[np.ndarray]:
    cases = []
    for n in [*range(1, 120), 1000, 1001, 30_000, 30_001]:
        cases += [
            rng.normal(size=n),
            rng.integers(0, 3, n).astype(np.float64),  # ties
            np.where(np.arange(n) < n // 2, 0.0, 1.0),  # two values: buckets cannot split
            np.where(rng.random(n) < 0.3, 1e300, -1e300),  # a range too wide to bucket
            rng.integers(1, 3, n) * 5e-324,  # subnormal: too narrow
            np.where(rng.random(n) < 0.1, np.inf, rng.normal(size=n)),
            np.where(rng.random(n) < 0.5, -np.inf, rng.normal(size=n)),
            np.sort(rng.normal(size=n)),
            1e-3 * (1.0 + 1e-3 * rng.normal(size=n)) * rng.integers(1, 4, n),  # dropouts
        ]
    return cases


def test_the_compiled_median_is_numpys():
    rng = np.random.default_rng(29)
    median = speed_kernels.kernel("median_of")
    for values in _median_cases(rng):
        work = np.empty(len(values))
        assert _same(median(values, 0.0, False, work), np.median(values)), len(values)
        expected = np.median(np.abs(values - 1.0))
        assert _same(median(values, 1.0, True, work), expected), len(values)
    with_nan = rng.normal(size=101)
    with_nan[50] = np.nan
    assert np.isnan(median(with_nan, 0.0, False, np.empty(101)))
    assert _same(speed_kernels.median(with_nan[:50]), np.median(with_nan[:50]))


def test_the_compiled_percentiles_are_numpys():
    rng = np.random.default_rng(8)
    for n in [*range(1, 200), 1000, 8191, 8192]:
        for values in (
            rng.normal(size=n),
            rng.integers(0, 3, n).astype(np.float64),  # ties
            np.sin(np.arange(n) * 0.37) + 1e-3 * rng.normal(size=n),  # a pickup's head
            np.where(rng.random(n) < 0.5, 0.0, 2.0),
        ):
            for dtype in (np.float32, np.float64):
                x = values.astype(dtype)
                q = (1.0, 99.0) if n % 3 else (0.0, 37.5, 50.0, 100.0)
                expected = np.percentile(np.asarray(x, dtype=np.float64), q)
                assert _same(speed_kernels.percentiles(x, q), expected), (n, dtype, q)
    with_nan = rng.normal(size=50)
    with_nan[7] = np.nan
    assert np.isnan(speed_kernels.percentiles(with_nan, (1.0, 99.0))).all()


# ----------------------------------------------------------------------------------------------
# edges -> speed: every kernel against its numpy path, through the whole chain


def _edge_sets(rng) -> dict[str, tuple[np.ndarray, int, dict]]:
    """Edge times of a 60-tooth wheel run-up with pitch errors and jitter, and the ways real
    pulse trains go wrong."""
    teeth = 60
    pitch = 1.0 + 0.003 * rng.standard_normal(teeth)
    angle = np.cumsum(np.resize(pitch / pitch.mean(), 60 * 300)) * 2 * np.pi / teeth
    times = np.sqrt(2 * angle / 400.0) + 0.2  # 400 rad/s² from standstill
    times += 2e-7 * rng.standard_normal(len(times))
    times = times[times > 0.25]
    dropouts = np.delete(times, rng.choice(np.arange(200, len(times) - 200), 25, replace=False))
    extras = np.sort(np.r_[times, times[rng.choice(len(times) - 2, 9, replace=False)] + 1e-5])
    loss = np.r_[times[:6000], times[6006:]]  # 6 pulses missing: a signal loss (NaN)
    wheel = np.delete(times, np.flatnonzero(np.arange(len(times)) % teeth >= teeth - 2))
    index = times[::teeth]
    return {
        "clean": (times, teeth, {}),
        "dropouts": (dropouts, teeth, {}),
        "extra pulses": (extras, teeth, {}),
        "signal loss": (loss, teeth, {}),
        "60-2 wheel": (wheel, teeth, {"missing": 2}),
        "index pulses": (times, teeth, {"index_times_s": index}),
        "odd teeth": (times[:5000], 59, {}),
        "short channel": (times[:7], teeth, {}),
        "a few revolutions": (times[:250], teeth, {}),
        "decimated": (times, teeth, {"out_rate_hz": 256.0}),
        "window": (times, teeth, {"start_s": 1.0, "end_s": 2.0, "calibration_s": (1.0, 3.0)}),
        "uncompensated": (times, teeth, {"compensate": False}),
        "measured spacing": (times, teeth, {"tooth_spacing": pitch}),
        "keep orders": (times, teeth, {"keep_orders": (2.0,), "median_window": 7}),
    }


def _assert_same_result(a, b, name: str) -> None:
    assert _same(a.time_s, b.time_s), name
    assert _same(a.speed_rpm, b.speed_rpm), name
    assert a.rate_hz == b.rate_hz, name
    assert _same(a.edge_times_s, b.edge_times_s), name
    assert _same(a.dropouts_s, b.dropouts_s) and _same(a.extra_pulses_s, b.extra_pulses_s), name
    assert a.gaps_s == b.gaps_s and a.warnings == b.warnings, name
    if a.tooth_spacing is None:
        assert b.tooth_spacing is None, name
    else:
        assert _same(a.tooth_spacing, b.tooth_spacing), name
    assert a.diagnostics.to_dict() == b.diagnostics.to_dict(), name


def test_edges_to_speed_gives_the_numpy_paths_numbers(numpy_paths):
    rng = np.random.default_rng(24)
    for name, (times, teeth, options) in _edge_sets(rng).items():
        numpy_paths(True)
        before = edges_to_speed(times, teeth, **options)
        numpy_paths(False)
        after = edges_to_speed(times, teeth, **options)
        _assert_same_result(before, after, name)
    loss, teeth, _ = _edge_sets(rng)["signal loss"]
    assert edges_to_speed(loss, teeth).gaps_s  # the loss is found: its path is tested


def test_the_tooth_spacing_and_snr_kernels_give_the_numpy_numbers(numpy_paths):
    rng = np.random.default_rng(3)
    for teeth in (1, 7, 36, 59, 60, 128):
        times = np.cumsum(rng.uniform(0.9, 1.1, 40 * teeth + 5) * 1e-4)
        weights = rng.random(len(times) - 1) > 0.05
        results = []
        for numpy in (True, False):
            numpy_paths(numpy)
            results.append(
                (
                    estimate_tooth_spacing(times, teeth),
                    estimate_tooth_spacing(times, teeth, weights, (3.0,), (5,)),
                    estimate_tooth_spacing(times, teeth, weights > 2, allow_unmeasured=True),
                    timing_snr_db(times, teeth, None),
                    timing_snr_db(times, teeth, np.linspace(0.9, 1.1, teeth)),
                )
            )
        for old, new in zip(*results, strict=True):
            assert (old is None and new is None) or _same(old, new), teeth


# ----------------------------------------------------------------------------------------------
# the edge refinement, against the bookkeeping it had before


def _old_refine(x, first_index, centre, fraction, edges, periods, out):
    """The refinement loop as it was (periods given), in Python."""
    projectors = edge_refine.PROJECTORS
    for j in range(len(edges)):
        c = edges[j]
        out[j] = c
        i0 = int(np.floor(c)) - first_index
        k = min(int(periods[j] * fraction + 0.5), edge_refine.MAX_HALF_WIDTH)
        if k < 3 or i0 - k + 1 < 0 or i0 + k >= len(x):
            continue
        y = x[i0 - k + 1 : i0 + k + 1].astype(np.float64) - centre
        b0 = b1 = b2 = b3 = 0.0
        for m in range(2 * k):
            b0 += projectors[k, 0, m] * y[m]
            b1 += projectors[k, 1, m] * y[m]
            b2 += projectors[k, 2, m] * y[m]
            b3 += projectors[k, 3, m] * y[m]
        z, steps = _old_newton(b0, b1, b2, b3, (c - first_index - i0) / k)
        if steps and abs(z * k - (c - first_index - i0)) <= 0.5 * k + 1.0:
            out[j] = first_index + i0 + z * k
    return out


def _old_newton(b0, b1, b2, b3, z):
    """The old loop's Newton root of the cubic from ``z``: ``(z, steps)``, steps 0 when it
    stopped without converging (a flank not rising, or 6 steps)."""
    for step_count in range(1, 7):
        f = b0 + z * (b1 + z * (b2 + z * b3))
        df = b1 + z * (2.0 * b2 + z * 3.0 * b3)
        if not df > 0.0:
            break
        step = f / df
        z -= step
        if abs(step) < 1e-9:
            return z, step_count
    return z, 0


class _OldRefiner(edge_refine.EdgeRefiner):
    """EdgeRefiner's chunk bookkeeping as it was: ready edges by numpy masks, periods by fmin."""

    def feed(self, chunk, first_index, centre, edges):
        if self.fraction is None:
            self.fraction = edge_refine.flank_fraction(chunk, centre)
        if len(self._tail):
            buffer, first = np.concatenate((self._tail, chunk)), self._tail_first
        else:
            buffer, first = chunk, first_index
        raw = np.concatenate((self._pending, edges))
        end = first + len(buffer)
        half = edge_refine.MAX_HALF_WIDTH
        if len(raw) == 0:
            self._keep(buffer, first, end - half - 2)
            return raw
        below = np.floor(raw)
        has_next = np.arange(len(raw)) < len(raw) - 1
        complete = below + half + 1 < end
        ready = complete & (has_next | (below + edge_refine.READY_AFTER < end))
        n = int(np.argmin(ready)) if not ready.all() else len(raw)
        done = self._refine(buffer, first, centre, raw, n)
        self._pending = raw[n:]
        if n:
            self._before = float(raw[n - 1])
        start = np.floor(self._pending[0]) - half - 1 if len(self._pending) else end
        self._keep(buffer, first, min(start, end - half - 2))
        return done

    def _refine(self, buffer, first, centre, raw, n):
        if n == 0:
            return np.empty(0)
        previous = np.concatenate(([self._before], raw[: n - 1]))
        following = raw[1 : n + 1] if n < len(raw) else np.concatenate((raw[1:n], [np.nan]))
        periods = np.fmin(raw[:n] - previous, following - raw[:n])
        far = 2.0 * edge_refine.MAX_HALF_WIDTH / edge_refine.WINDOW_FRACTION
        periods = np.where(np.isfinite(periods), periods, far)
        fraction = self.fraction or 0.0
        return _old_refine(buffer, first, centre, fraction, raw[:n], periods, np.empty(n))


def test_the_block_s_newton_steps_stop_where_the_steps_one_by_one_stopped():
    """``_solve_block`` against the old loop on cubics whose roots take 1 … 6 steps or none
    (a flank not rising on the way, no convergence in 6), and roots beyond their window."""
    rng = np.random.default_rng(21)
    m = 4000
    fits = np.empty((5, m))
    fits[0] = rng.normal(0.0, 1.0, m) * 10.0 ** rng.uniform(-6, 0, m)
    fits[1] = rng.normal(1.0, 0.8, m)  # some flanks falling, some flat
    fits[2] = rng.normal(0.0, 1.0, m)
    fits[3] = rng.normal(0.0, 2.0, m) * (rng.random(m) < 0.5)
    fits[4] = rng.uniform(0.0, 1.0 / 3.0, m)
    falling = np.arange(m) % 3 == 0  # a falling flank at the start, a rising one further on
    fits[0, falling] = rng.normal(0.0, 1.0, falling.sum())
    fits[1, falling] = rng.normal(-0.2, 0.3, falling.sum())
    fits[3, falling] = rng.uniform(1.0, 3.0, falling.sum())
    # falling at the linear time, whose (unguarded) step lands on the rising root z = 0.5: the
    # steps stop at the first, the root is not taken
    fits[:, 1::50] = np.array([-0.5, -0.05, 0.0, 4.2, 0.0])[:, None]
    k = rng.integers(3, 9, m)
    k[::17] = 0  # kept linear
    at = np.stack([k, rng.integers(10, 1000, m)]).astype(np.int64)
    raw = at[1] + fits[4] * np.maximum(k, 1) + 5.0  # first_index 5
    solve = speed_kernels.compiled(edge_refine._solve_block)
    out = np.empty(m)
    solve(fits, at, raw, 0, m, 5, np.empty((2, m)), np.empty(m, dtype=np.int64), out)
    expected = raw.copy()
    steps = np.zeros(m, dtype=int)
    for j in range(m):
        if k[j] == 0:
            continue
        z, steps[j] = _old_newton(*fits[:, j])
        if steps[j] and abs(z * k[j] - (raw[j] - 5 - at[1, j])) <= 0.5 * k[j] + 1.0:
            expected[j] = 5 + at[1, j] + z * k[j]
    assert _same(out, expected)
    counts = np.bincount(steps, minlength=7)
    assert counts[4:].sum() > 20 and counts[1:4].sum() > 20 and (steps == 0).sum() > 300, counts
    assert (out != raw).sum() > m // 3


def _pulses(rng, n: int, dtype) -> np.ndarray:
    t = np.arange(n) / 51_200.0
    rpm = 800.0 + 1400.0 * t / t[-1]
    angle = np.cumsum(rpm) / 51_200.0 * 2 * np.pi / 60
    x = np.sin(120 * angle) + 0.05 * rng.standard_normal(n)
    x[n // 3 : n // 3 + 700] = 0.0  # a signal loss: the edge after it waits READY_AFTER
    x[n // 2 :: 997] += 3.0  # spikes
    return x.astype(dtype)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("chunk", [None, 100, 1000, 8192, 40_000])
def test_the_refined_edges_are_as_before(dtype, chunk, monkeypatch):
    rng = np.random.default_rng(11)
    x = _pulses(rng, 120_000, dtype)

    def edges() -> np.ndarray:
        detector = EdgeDetector(51_200.0)
        step = chunk or len(x)
        head = INIT_SAMPLES if chunk else len(x)
        detector.feed(x[:head])
        for i in range(head, len(x), step):
            detector.feed(x[i : i + step])
        return detector.edge_times_s()

    new = edges()
    with monkeypatch.context() as patch:
        import torsion.ingest.edges as edges_module

        patch.setattr(edges_module, "EdgeRefiner", _OldRefiner)
        old = edges()
    assert len(new) > 1000 and _same(new, old)
