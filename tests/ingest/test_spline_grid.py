"""The segmented spline on the output grid (``ingest.speed_kernels.spline_grid``) against the
one-chain kernel it stands in for (``spline_at``, ``gtsv``'s arithmetic: kept as the oracle,
and still the path for what the segments refuse) and against scipy's ``CubicSpline``: within
1e-12 relative on near-uniform knots of every length around the segments' minimum, with
clamped ends, in rpm; refused (False) where a row interchange, a repeated knot or too few
rows ask for the one chain."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import CubicSpline
from torsion.ingest import speed_kernels
from torsion.ingest.speed import _grid_speed_rpm

from torsion.vocabulary import rpm_from_rad_s

pytest.importorskip("numba")

RATE = 8192.0


def _grid(x):
    first = int(np.ceil(x[0] * RATE)) - 5  # a few outputs before the first knot: clamped
    count = int(np.floor(x[-1] * RATE)) + 5 - first + 1
    return first, count


def _both(x, y, to_rpm=True):
    first, count = _grid(x)
    at, out = np.empty(count), np.empty(count)
    done = speed_kernels.kernel("spline_grid")(x, y, x[0], x[-1], first, RATE, to_rpm, at, out)
    at_old, old = np.empty(count), np.empty(count)
    assert speed_kernels.kernel("spline_at")(x, y, at_old, x[0], x[-1], first, RATE, to_rpm, old)
    return done, at, out, at_old, old


def _speed_knots(rng, n: int, jitter: float):
    """Interval middles of a wheel's edges (near uniform, slowly changing) and speeds there."""
    x = np.cumsum(3e-4 * (1.0 + jitter * rng.standard_normal(n)) * np.linspace(1.0, 0.4, n))
    y = 150.0 + 80.0 * np.sin(np.linspace(0.0, 9.0, n)) + rng.normal(0.0, 0.5, n)
    return x + 0.01, y


@pytest.mark.parametrize("n", [4 * 256 + 1, 4 * 256 + 2, 4 * 256 + 4, 1100, 3333, 30_001])
@pytest.mark.parametrize("jitter", [0.0, 0.01, 0.2])
def test_the_segmented_spline_is_the_one_chain_s_to_rounding(n, jitter):
    rng = np.random.default_rng(n)
    x, y = _speed_knots(rng, n, jitter)
    done, at, out, at_old, old = _both(x, y)
    assert done
    assert np.array_equal(at, at_old)
    np.testing.assert_allclose(out, old, rtol=1e-12, atol=0)
    truth = rpm_from_rad_s(CubicSpline(x, y, bc_type="natural")(np.clip(at, x[0], x[-1])))
    np.testing.assert_allclose(out, truth, rtol=1e-12, atol=0)
    # clamped: the ends' values (the last piece's end to rounding)
    assert out[0] == rpm_from_rad_s(y[0]) and out[-1] == pytest.approx(rpm_from_rad_s(y[-1]))
    done, _, rad_s, _, old_rad_s = _both(x, y, to_rpm=False)
    np.testing.assert_allclose(rad_s, old_rad_s, rtol=1e-12, atol=0)


def test_a_speed_step_and_noise_stay_within_rounding():
    rng = np.random.default_rng(5)
    x, y = _speed_knots(rng, 20_000, 0.05)
    y[7000:] += 300.0  # a jump: the slopes ring through the segments' junctions
    y[12_345] = -1e4
    done, _, out, _, old = _both(x, y)
    assert done
    np.testing.assert_allclose(out, old, rtol=1e-12, atol=1e-12 * np.max(np.abs(old)))


def test_what_the_segments_refuse_goes_to_the_one_chain():
    rng = np.random.default_rng(9)
    x, y = _speed_knots(rng, 5000, 0.01)
    first, count = _grid(x)
    at, out = np.empty(count), np.empty(count)
    grid = speed_kernels.kernel("spline_grid")
    assert not grid(x[:1000], y[:1000], x[0], x[999], first, RATE, True, at, out)  # too short
    wild = x.copy()
    wild[2500:] += np.cumsum(np.where(np.arange(2500) == 7, 0.05, 0.0))  # a wide step: pivoting
    wild[2510:2520] = wild[2510] + np.arange(10) * 1e-7  # and narrow ones after it
    assert not grid(wild, y, wild[0], wild[-1], first, RATE, True, at, out)
    repeated = x.copy()
    repeated[3000] = repeated[2999]
    assert not grid(repeated, y, x[0], x[-1], first, RATE, True, at, out)
    # _grid_speed_rpm then takes spline_at's numbers
    done = _grid_speed_rpm(wild, y, first, count, RATE, True)
    old = np.empty(count)
    speed_kernels.kernel("spline_at")(wild, y, np.empty(count), wild[0], wild[-1], first, RATE,
                                      True, old)  # fmt: skip
    assert done is not None and np.array_equal(done[1], old)


def test_outputs_over_part_of_the_knots_find_their_pieces_by_the_walk():
    rng = np.random.default_rng(4)
    x, y = _speed_knots(rng, 6000, 0.05)
    first = int(np.ceil(x[2000] * RATE))  # knots before and after the outputs
    count = int(np.floor(x[4000] * RATE)) - first + 1
    at, out = np.empty(count), np.empty(count)
    grid = speed_kernels.kernel("spline_grid")
    assert grid(x, y, x[0], x[-1], first, RATE, False, at, out)
    truth = CubicSpline(x, y, bc_type="natural")(at)
    np.testing.assert_allclose(out, truth, rtol=1e-12, atol=0)
