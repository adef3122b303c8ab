"""Vold-Kalman order filter: bandwidth, swept resonances, close orders, the sparse system."""

from __future__ import annotations

import numpy as np
import pytest
from torsion.ingest.tracking import synthetic as sy
from torsion.ingest.tracking import track_run, vold_kalman
from torsion.ingest.tracking.fluctuation import reference_angle_rev
from torsion.ingest.tracking.vkf import _banded_system, vkf_normal_matrix, weight_for_bandwidth

RATE = 1024.0


@pytest.mark.parametrize("filter_order", [1, 2, 3])
def test_bandwidth_is_the_full_minus_3db_width(filter_order):
    n = int(20 * RATE)
    t = np.arange(n) / RATE
    angle = reference_angle_rev(np.full(n, 1200.0), RATE)  # order 3 = 60 Hz
    band = 4.0
    mid = slice(n // 4, 3 * n // 4)
    on = vold_kalman(
        10 * np.cos(2 * np.pi * 60 * t + 0.3), RATE, angle, [3], band, None, filter_order
    )
    edge = vold_kalman(10 * np.cos(2 * np.pi * 62 * t), RATE, angle, [3], band, None, filter_order)
    assert np.mean(on.amplitude_rpm[0, mid]) == pytest.approx(10.0, rel=2e-3)
    assert np.median(on.phase_deg[0, mid]) == pytest.approx(np.rad2deg(0.3), abs=0.1)
    assert np.mean(edge.amplitude_rpm[0, mid]) == pytest.approx(10 / np.sqrt(2), rel=3e-3)


@pytest.mark.parametrize("which", ["slow_run", "fast_run"])
def test_vkf_recovers_swept_resonance_amplitude_and_phase(which, request, truth):
    run, component = request.getfixturevalue(which)
    result = track_run(run, orders=(3,), method="vkf", channels=["gearbox_input"])
    track = result.order("gearbox_input", 3)
    res = track.resonance
    # Issue 5: Vold-Kalman peak within 2 %, critical speed within 10 rpm, frequency 0.5 Hz.
    assert res.peak_amplitude_rpm == pytest.approx(truth.peak_rpm, rel=0.02)
    assert res.critical_rpm == pytest.approx(truth.critical_rpm, abs=5.0)
    assert res.frequency_hz == pytest.approx(42.5, abs=0.5)
    assert res.width_3db_rpm == pytest.approx(truth.width_rpm, rel=0.05)
    near = np.abs(track.rpm - truth.critical_rpm) < truth.width_rpm
    truth_phase = np.rad2deg(component.phase_rad(track.rpm[near]))
    dphi = (track.phase_deg[near] - truth_phase + 180) % 360 - 180
    assert np.max(np.abs(dphi)) < 3.0
    # The waveform is the order component itself.
    angle = reference_angle_rev(run.speeds_rpm["flywheel"], run.rate_hz)
    base = run.speeds_rpm["flywheel"]
    exact = component.amplitude_rpm(base) * np.cos(
        2 * np.pi * 3 * angle + component.phase_rad(base)
    )
    core = slice(len(base) // 20, -len(base) // 20)
    err = track.waveform_rpm[core] - exact[core]
    assert np.sqrt(np.mean(err**2)) < 0.02 * np.sqrt(np.mean(exact[core] ** 2))


@pytest.mark.parametrize("sweep_factor", [1.0, 3.0])
def test_close_orders_3_and_3_5_are_separated(sweep_factor):
    c3 = sy.OrderComponent(3.0, 20.0, 1200.0, 200.0, 30.0)
    c35 = sy.OrderComponent(3.5, 10.0, phase_deg=-60.0)
    ch = {"gearbox_input": sy.SyntheticChannel([c3, c35], noise_rms_rpm=0.2)}
    run = sy.swept_run(ch, 650, 2000, 10 / sweep_factor, RATE)
    result = track_run(run, orders=(3, 3.5), method="vkf", channels=["gearbox_input"])
    t3, t35 = result.order("gearbox_input", 3), result.order("gearbox_input", 3.5)
    core = (t3.rpm > 700) & (t3.rpm < 1950)
    assert np.max(np.abs(t3.amplitude_rpm[core] - c3.amplitude_rpm(t3.rpm[core]))) < 0.4
    assert np.max(np.abs(t35.amplitude_rpm[core] - 10.0)) < 0.4
    assert t3.resonance.critical_rpm == pytest.approx(1200.0, abs=5.0)
    # A map cannot: a ±2-line band around order 3 takes in order 3.5 too.
    m = track_run(run, orders=(3,), method="map", channels=["gearbox_input"])
    mt = m.order("gearbox_input", 3)
    assert np.max(mt.amplitude_rpm - c3.amplitude_rpm(mt.rpm)) > 1.0


def test_banded_system_equals_the_sparse_normal_matrix_and_dense_least_squares():
    from scipy.sparse.linalg import spsolve

    rng = np.random.default_rng(0)
    n = 300
    rate = 500.0
    angle = reference_angle_rev(900 + 200 * np.arange(n) / rate, rate)
    orders = (3.0, 6.0)
    y = rng.normal(size=n)
    a = vkf_normal_matrix(angle, orders, rate, 8.0)
    # Dense least squares of the model written out row by row (independent assembly).
    r = np.sqrt(weight_for_bandwidth(8.0, rate, 2))
    m = 2 * len(orders)
    data = np.zeros((n, n * m))
    for i in range(n):
        for k, o in enumerate(orders):
            data[i, i * m + 2 * k] = np.cos(2 * np.pi * o * angle[i])
            data[i, i * m + 2 * k + 1] = -np.sin(2 * np.pi * o * angle[i])
    struct = np.zeros(((n - 2) * m, n * m))
    for j in range(n - 2):
        for v in range(m):
            for b, c in enumerate((1.0, -2.0, 1.0)):
                struct[j * m + v, (j + b) * m + v] = r * c
    dense = data.T @ data + struct.T @ struct
    np.testing.assert_allclose(a.toarray(), dense, atol=1e-9)
    x_sparse = spsolve(a.tocsc(), data.T @ y)
    result = vold_kalman(y, rate, angle, orders, bandwidth_hz=8.0, decimate=False)
    np.testing.assert_allclose(result.envelope[0].real, x_sparse[0::m], atol=1e-8)
    np.testing.assert_allclose(result.envelope[1].imag, x_sparse[3::m], atol=1e-8)
    ab, _ = _banded_system(2 * np.pi * np.outer(orders, angle), np.full((2, n), r**2), 2)
    assert ab.shape == (2 * len(orders) * 2 + 1, n * m)  # half-bandwidth 2 K s, never dense


@pytest.mark.parametrize("filter_order", [1, 2, 3])
def test_compiled_solve_equals_scipy_banded_cholesky(filter_order):
    """The compiled assembly + Cholesky against a second method: numpy assembly
    (``_banded_system``, itself checked against the dense normal matrix above) solved by
    LAPACK's banded Cholesky (``scipy.linalg.solveh_banded``). Three orders, a band that
    varies along the run; agreement to float rounding: the condition numbers here are about
    1e4, 1e8 and 1.5e12 for filter orders 1, 2, 3, and a dense LU solve differs from LAPACK's
    Cholesky by 1e-14, 1e-10 and 1e-6 of the largest unknown; the tolerance is 10 × that."""
    from scipy import linalg
    from torsion.ingest.tracking.vkf import _difference_coefficients, _solve_banded_kernel

    rng = np.random.default_rng(3)
    n, rate = 700, 400.0
    angle = reference_angle_rev(700 + 900 * np.arange(n) / n, rate)
    orders = np.array([3.0, 2.5, 3.5])
    band = np.vstack([np.linspace(6.0, 12.0, n), np.full(n, 3.0), np.full(n, 4.0)])
    r2 = weight_for_bandwidth(band, rate, filter_order)
    y = rng.normal(size=n)
    ab, g = _banded_system(2 * np.pi * np.outer(orders, angle), r2, filter_order)
    expected = linalg.solveh_banded(ab, (g * y[:, None]).ravel(), lower=True).reshape(n, -1)
    got = _solve_banded_kernel(orders, angle, r2, y, _difference_coefficients(filter_order))
    tolerance = {1: 1e-13, 2: 1e-9, 3: 1e-5}[filter_order]
    np.testing.assert_allclose(got, expected, rtol=0, atol=tolerance * np.max(np.abs(expected)))
