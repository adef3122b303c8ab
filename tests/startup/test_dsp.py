"""torsion.dsp against scipy: the light Butterworth design, zero-phase filter and cubic spline
give scipy's numbers (the truth here is scipy.signal / scipy.interpolate themselves, which the
tracking used before; tolerances: float rounding, relative 1e-10 of the signal's size)."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import interpolate as sp_interpolate
from scipy import signal as sp_signal

from torsion import dsp


@pytest.mark.parametrize(
    ("order", "cutoff", "rate"),
    [(4, 2.0, 1024.0), (4, 2.0, 5120.0), (8, 60.0, 1024.0), (8, 3.0, 2048.0), (16, 200.0, 4096.0)],
)
def test_butterworth_sections_are_scipys(order, cutoff, rate):
    ours = dsp.butter(order, cutoff, fs=rate, output="sos")
    theirs = sp_signal.butter(order, cutoff, fs=rate, output="sos")
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-14)


@pytest.mark.parametrize("order", [3, 5])
def test_odd_orders_filter_like_scipy(order):
    """Odd orders keep scipy's response (the real-pole section may sit elsewhere)."""
    ours = dsp.butter(order, 40.0, fs=1000.0, output="sos")
    theirs = sp_signal.butter(order, 40.0, fs=1000.0, output="sos")
    x = np.random.default_rng(order).normal(size=4000)
    ya, yb = sp_signal.sosfilt(theirs, x), sp_signal.sosfilt(ours, x)
    assert np.max(np.abs(ya - yb)) < 1e-12 * np.max(np.abs(ya))


@pytest.mark.parametrize("padtype", ["odd", None])
@pytest.mark.parametrize(("order", "cutoff", "rate"), [(4, 2.0, 5120.0), (8, 30.0, 1024.0)])
def test_zero_phase_filter_is_scipys(padtype, order, cutoff, rate):
    rng = np.random.default_rng(0)
    n = 30000
    t = np.arange(n) / rate
    x = 1200.0 + 50.0 * t + np.cumsum(rng.normal(size=n)) + 3.0 * np.sin(2 * np.pi * 25.0 * t)
    sos = sp_signal.butter(order, cutoff, fs=rate, output="sos")
    ours = dsp.sosfiltfilt(sos, x, padtype=padtype)
    theirs = sp_signal.sosfiltfilt(sos, x, padtype=padtype)
    assert ours.shape == theirs.shape
    assert np.max(np.abs(ours - theirs)) < 1e-10 * np.max(np.abs(theirs))


@pytest.mark.parametrize(("order", "cutoff", "rate"), [(4, 2.0, 5120.0), (8, 30.0, 1024.0)])
def test_compiled_recursion_is_scipys(order, cutoff, rate):
    """Inside compiled_filters the zero-state responses come from the compiled recursion: scipy's
    sosfiltfilt to rounding, and its one-way recursion sosfilt exactly (the same operations)."""
    rng = np.random.default_rng(1)
    n = 30000
    t = np.arange(n) / rate
    x = 900.0 + 80.0 * t + np.cumsum(rng.normal(size=n)) + 2.0 * np.sin(2 * np.pi * 45.0 * t)
    sos = sp_signal.butter(order, cutoff, fs=rate, output="sos")
    with dsp.compiled_filters():
        ours = dsp.sosfiltfilt(sos, x)
    theirs = sp_signal.sosfiltfilt(sos, x)
    assert np.max(np.abs(ours - theirs)) < 1e-10 * np.max(np.abs(theirs))
    fft = dsp.sosfiltfilt(sos, x)  # outside the block: the FFT product, the second method
    assert np.max(np.abs(ours - fft)) < 1e-10 * np.max(np.abs(theirs))
    assert not np.array_equal(ours, fft)  # (so the block did switch the method)
    # the one-way recursion is scipy's sosfilt (the same operations: equal here, to rounding where
    # a build fuses multiply-adds)
    one_way = sp_signal.sosfilt(sos, x - x[0])
    np.testing.assert_allclose(
        dsp._zero_state_recursive(sos, x - x[0], 0), one_way, rtol=0, atol=1e-12 * np.abs(x).max()
    )


def test_zero_phase_filter_short_input_is_an_error_like_scipys():
    sos = sp_signal.butter(4, 10.0, fs=100.0, output="sos")
    with pytest.raises(ValueError, match="padlen"):
        dsp.sosfiltfilt(sos, np.ones(12))
    with pytest.raises(ValueError, match="padlen"):
        sp_signal.sosfiltfilt(sos, np.ones(12))


@pytest.mark.parametrize("n", [8, 9, 13, 40, 20000])
def test_cubic_spline_is_scipys_not_a_knot(n):
    rng = np.random.default_rng(n)
    y = np.cumsum(rng.normal(size=n))
    x = np.arange(n, dtype=float)
    q = np.concatenate(([0.0, n - 1.0], rng.uniform(0, n - 1, 3 * n)))
    ours = dsp.CubicSpline(x, y)(q)
    theirs = sp_interpolate.CubicSpline(x, y)(q)
    assert np.max(np.abs(ours - theirs)) < 1e-10 * np.max(np.abs(y))
    # it interpolates: through every sample
    np.testing.assert_allclose(dsp.CubicSpline(x, y)(x), y, rtol=0, atol=1e-12 * np.abs(y).max())


def test_cubic_spline_reproduces_a_cubic_exactly():
    """Not-a-knot end conditions reproduce any cubic polynomial (de Boor, A Practical Guide to
    Splines, ch. IV): the spline of samples of a cubic is the cubic."""
    x = np.arange(50, dtype=float)
    f = 0.002 * x**3 - 0.1 * x**2 + 3.0 * x - 7.0
    q = np.linspace(0, 49, 997)
    np.testing.assert_allclose(
        dsp.CubicSpline(x, f)(q), 0.002 * q**3 - 0.1 * q**2 + 3.0 * q - 7.0, atol=1e-9
    )


def test_other_uses_go_to_scipy():
    x = np.array([0.0, 0.5, 2.0, 3.0, 4.5, 5.0, 7.0, 8.0, 9.5])
    y = np.sin(x)
    ours = dsp.CubicSpline(x, y)
    assert isinstance(ours, sp_interpolate.CubicSpline)
    np.testing.assert_allclose(
        dsp.butter(4, [10.0, 20.0], btype="band", fs=100.0, output="sos"),
        sp_signal.butter(4, [10.0, 20.0], btype="band", fs=100.0, output="sos"),
    )
