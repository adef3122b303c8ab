"""The edge repair's running median (numpy) against ``scipy.ndimage.median_filter``: the same
numbers on random and adversarial interval sequences, so the repair's decisions do not move."""

import numpy as np
import pytest
from scipy.ndimage import median_filter
from torsion.ingest import edge_repair
from torsion.ingest.edge_repair import _repair_edges, _running_median


def _scipy(values: np.ndarray, size: int) -> np.ndarray:
    """What ``_running_median`` computed before: scipy's filter, the window cut to the data."""
    size = min(size, len(values) - (1 - len(values) % 2))
    if size < 3:
        return np.full(len(values), np.median(values))
    return median_filter(values, size=size, mode="nearest")


def _sequences(rng: np.random.Generator, n: int) -> dict[str, np.ndarray]:
    base = 1e-3 * (1.0 + 0.01 * rng.standard_normal(n))
    dropouts = base.copy()
    dropouts[rng.integers(0, n, max(1, n // 20))] *= rng.integers(2, 6)
    extras = base.copy()
    extras[rng.integers(0, n, max(1, n // 20))] *= rng.random()
    return {
        "random": rng.random(n),
        "ties": rng.integers(0, 3, n).astype(np.float64),
        "constant": np.full(n, 2.5e-4),
        "rising": np.sort(rng.random(n)),
        "falling": np.sort(rng.random(n))[::-1].copy(),
        "saw": np.tile([1.0, 2.0, 3.0], n)[:n],
        "dropouts": dropouts,
        "extras": extras,
        "huge and tiny": np.where(rng.random(n) < 0.3, 1e300, 1e-300),
        "inf": np.r_[rng.random(n - 1), np.inf],
        "subnormal": rng.random(n) * 5e-324,
    }


@pytest.fixture(params=["numpy", "numba"])
def way(request, monkeypatch):
    """Each test both ways: numpy's sorted windows, and the compiled sliding window."""
    monkeypatch.setattr(edge_repair, "_numba_loaded", lambda: request.param == "numba")
    return request.param


@pytest.mark.parametrize("size", [3, 4, 5, 8, 9, 10, 31])
@pytest.mark.parametrize("n", [1, 2, 3, 4, 5, 8, 9, 10, 33, 1000])
def test_running_median_is_scipys(n, size, way):
    rng = np.random.default_rng(n * 100 + size)
    for name, values in _sequences(rng, n).items():
        ours, theirs = _running_median(values, size), _scipy(values, size)
        assert ours.dtype == theirs.dtype
        assert np.array_equal(ours, theirs), (name, n, size)


def test_blocks_join_seamlessly(monkeypatch, way):
    """Across the block boundaries the windows overlap as in one pass."""
    monkeypatch.setattr(edge_repair, "MEDIAN_BLOCK", 7)
    rng = np.random.default_rng(5)
    for size in (3, 8, 9):
        for values in _sequences(rng, 101).values():
            assert np.array_equal(_running_median(values, size), _scipy(values, size))


def test_nan_goes_to_scipy(way):
    values = np.array([1.0, np.nan, 3.0, 2.0, 5.0, 4.0, np.nan, 1.0])
    assert np.array_equal(_running_median(values, 3), _scipy(values, 3), equal_nan=True)


def test_repair_decisions_unchanged(monkeypatch, way):
    """The whole repair on pulse trains with dropouts and extra pulses: the same edges, spans
    and reports with scipy's filter as with numpy's."""
    rng = np.random.default_rng(11)
    pitch = 60.0 / (1500.0 * 120)
    times = np.cumsum(pitch * (1.0 + 0.002 * rng.standard_normal(6000)))
    times = np.delete(times, rng.choice(len(times) - 20, 30, replace=False) + 10)
    noise = times[rng.choice(len(times) - 2, 15, replace=False)] + 0.3 * pitch
    times = np.sort(np.r_[times, noise])
    ours, tol_ours = _repair_edges(times, None, 4, 9)
    monkeypatch.setattr(edge_repair, "_running_median", _scipy)
    theirs, tol_theirs = _repair_edges(times, None, 4, 9)
    assert tol_ours == tol_theirs
    assert np.array_equal(ours.times, theirs.times)
    assert np.array_equal(ours.synthetic, theirs.synthetic)
    assert ours.spans == theirs.spans
    assert (ours.dropouts, ours.extras, ours.retimed) == (
        theirs.dropouts,
        theirs.extras,
        theirs.retimed,
    )
    assert len(ours.dropouts) >= 25 and len(ours.extras) >= 10  # the repair had work to do
