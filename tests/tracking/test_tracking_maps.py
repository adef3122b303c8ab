"""Tracked maps and map order cuts against analytic swept resonances."""

from __future__ import annotations

import numpy as np
import pytest
from torsion.ingest.tracking import track_run
from torsion.ingest.tracking.maps import tracking_points


def test_tracking_points_run_up_and_run_down():
    t = np.arange(1000) / 100.0
    up = tracking_points(700 + 30 * t, 100.0, 5.0)
    assert up.direction == "up"
    np.testing.assert_allclose(up.rpm, np.arange(700, 1000, 5.0))
    np.testing.assert_allclose(up.time_s, (up.rpm - 700) / 30, atol=1e-9)
    down = tracking_points(1000 - 30 * t, 100.0, 5.0)
    assert down.direction == "down"
    np.testing.assert_allclose(down.rpm, np.arange(705, 1001, 5.0))
    np.testing.assert_allclose(down.time_s, (1000 - down.rpm) / 30, atol=1e-9)
    assert np.all(down.sweep_rate_rpm_per_s < 0)


@pytest.mark.parametrize("which", ["slow_run", "fast_run"])
@pytest.mark.parametrize("cut_from", ["order", "frequency"])
def test_map_cut_recovers_the_resonance(which, cut_from, request, truth):
    run, component = request.getfixturevalue(which)
    result = track_run(
        run, orders=(3,), method="map", channels=["gearbox_input"], cut_from=cut_from
    )
    track = result.order("gearbox_input", 3)
    res = track.resonance
    # Issue 5: map method within 5 % with the default settings; critical speed within 10 rpm.
    assert res.peak_amplitude_rpm == pytest.approx(truth.peak_rpm, rel=0.05)
    assert res.critical_rpm == pytest.approx(truth.critical_rpm, abs=5.0)
    assert res.frequency_hz == pytest.approx(3 * truth.critical_rpm / 60, abs=0.5)
    assert res.width_3db_rpm == pytest.approx(truth.width_rpm, rel=0.1)
    # The whole cut follows the analytic envelope (away from the ends).
    expected = component.amplitude_rpm(track.rpm)
    core = (track.rpm > 700) & (track.rpm < 1950)
    assert np.max(np.abs(track.amplitude_rpm[core] - expected[core])) < 0.05 * truth.peak_rpm


def test_rms_and_pp_formats_scale_the_peak(make_run):
    run, _ = make_run(1.0)
    peak = track_run(run, orders=3, channels=["gearbox_input"], amplitude="peak")
    rms = track_run(run, orders=3, channels=["gearbox_input"], amplitude="rms")
    pp = track_run(run, orders=3, channels=["gearbox_input"], amplitude="pp")
    a = peak.order("gearbox_input", 3).amplitude_rpm
    np.testing.assert_allclose(rms.order("gearbox_input", 3).amplitude_rpm, a / np.sqrt(2))
    np.testing.assert_allclose(pp.order("gearbox_input", 3).amplitude_rpm, 2 * a)


def test_order_map_and_frequency_map_agree_on_lines_and_cuts(slow_run, truth):
    run, _ = slow_run
    result = track_run(run, orders=(3,), channels=["gearbox_input"])
    ch = result.channels["gearbox_input"]
    fmap, omap = ch.frequency_map, ch.order_map
    # The order-3 ridge of the frequency map lies on f = 3 rpm / 60, the order map's on order 3.
    peak_f = fmap.axis[np.argmax(fmap.rms_lines, axis=1)]
    assert np.all(np.abs(peak_f - 3 * fmap.rpm / 60) <= fmap.resolution)
    peak_o = omap.axis[np.argmax(omap.rms_lines, axis=1)]
    assert np.all(peak_o == 3.0)
    # Cuts from the two maps agree where both exist.
    common = np.intersect1d(fmap.rpm, omap.rpm)
    cf = np.interp(common, fmap.rpm, fmap.cut(3))
    co = np.interp(common, omap.rpm, omap.cut(3))
    assert np.max(np.abs(cf - co)) < 0.02 * truth.peak_rpm


def test_map_of_a_stationary_order_reads_its_amplitude_with_each_correction(truth):
    # Constant 3rd-order amplitude 10 rpm peak: amplitude correction reads ~10 at the ridge line
    # (the order map puts order 3 exactly on a line); energy correction reads 10 × 1.63 / 2.
    from torsion.ingest.tracking import synthetic as sy

    ch = {"gearbox_input": sy.SyntheticChannel([sy.OrderComponent(3.0, 10.0)])}
    run = sy.swept_run(ch, 800, 1600, 10.0, truth.rate_hz)
    result = track_run(run, orders=(3,), channels=["gearbox_input"])
    omap = result.channels["gearbox_input"].order_map
    k = int(np.argmin(np.abs(omap.axis - 3.0)))
    mid = slice(10, -10)
    amp = omap.values("peak", "amplitude")[mid, k]
    energy = omap.values("peak", "energy")[mid, k]
    np.testing.assert_allclose(amp, 10.0, rtol=0.01)
    np.testing.assert_allclose(energy, 10.0 * np.sqrt(8 / 3) / 2, rtol=0.01)
    np.testing.assert_allclose(
        omap.values("rms", "amplitude", db=True)[mid, k], 20 * np.log10(10 / np.sqrt(2)), atol=0.1
    )


def test_run_down_gives_the_run_up_resonance(truth, make_run):
    up, _ = make_run(1.0, "up")
    down, _ = make_run(1.0, "down")
    r_up = track_run(up, orders=3, channels=["gearbox_input"]).order("gearbox_input", 3)
    result = track_run(down, orders=3, channels=["gearbox_input"])
    assert result.direction == "down"
    r_down = result.order("gearbox_input", 3)
    assert np.all(np.diff(r_down.rpm) > 0)  # rpm axis ascending
    assert np.all(np.diff(r_down.time_s) < 0)  # reached later at lower rpm
    assert r_down.resonance.critical_rpm == pytest.approx(truth.critical_rpm, abs=5.0)
    assert r_down.resonance.peak_amplitude_rpm == pytest.approx(
        r_up.resonance.peak_amplitude_rpm, rel=0.01
    )


def _largest_prime_factor(n: int) -> int:
    """Trial division (an independent check of the fast-length search)."""
    factor, largest = 2, 1
    while factor * factor <= n:
        while n % factor == 0:
            largest, n = factor, n // factor
        factor += 1
    return max(largest, n) if n > 1 else largest


@pytest.mark.parametrize("samples", [1018, 1000, 998, 2038, 5122, 77, 3574])
def test_fast_frame_is_the_nearest_fast_even_length(samples):
    """The automatic frame moves to the nearest even sample count with no prime factor above 5
    (truth: every even count within 3 % factored by trial division), or stays when none is."""
    from torsion.ingest.tracking.maps import FAST_FRAME_TOLERANCE, fast_frame_s

    rate = 5120.0
    even = samples + samples % 2  # the map's own rounding to an even frame
    got = round(fast_frame_s(samples / rate, rate, 10**6) * rate)
    near = [
        m
        for m in range(2, 2 * even, 2)
        if abs(m - even) <= FAST_FRAME_TOLERANCE * even and _largest_prime_factor(m) <= 5
    ]
    if _largest_prime_factor(even) <= 5 or not near:
        assert round(got) in (samples, even)
    else:
        best = min(abs(m - even) for m in near)
        assert _largest_prime_factor(got) <= 5 and got % 2 == 0
        assert abs(got - even) == best
    # a frame that would not fit the run is not lengthened past it
    assert round(fast_frame_s(samples / rate, rate, even) * rate) <= even


def test_automatic_frame_is_fast_and_a_given_frame_is_kept(slow_run):
    """The frequency map's FFT length: automatic -> only factors 2, 3, 5; set -> as given
    (0.4 s at 2048 Hz = 819.2 -> 820 samples = 2^2 5 41, the map's own even rounding)."""
    run, _ = slow_run

    def fft_length(result):
        return 2 * (len(result.channels["gearbox_input"].frequency_map.axis) - 1)

    auto = track_run(run, orders=(3,), channels=["gearbox_input"])
    assert _largest_prime_factor(fft_length(auto)) <= 5
    given = track_run(run, orders=(3,), channels=["gearbox_input"], frame_s=0.4)
    assert fft_length(given) == 820
