"""Pulse trains with a known speed profile → speed, against the analytic truth."""

from __future__ import annotations

import json

import numpy as np
import pytest
from torsion.ingest.errors import IngestError, OrderLimitError
from torsion.ingest.speed import (
    SpeedSettings,
    check_order_limit,
    detect_edges,
    edges_to_speed,
    pulses_to_speed,
    stream_speed,
)
from torsion.ingest.types import SampledChannel

RATE = 51200.0
TEETH = 60


def _profile(t):
    """Run-up 1000 -> 2000 rpm in 8 s plus a 12.5 Hz, ±15 rpm torsional oscillation."""
    rpm = 1000.0 + 125.0 * t + 15.0 * np.sin(2 * np.pi * 12.5 * t)
    angle = (
        2
        * np.pi
        / 60
        * (
            1000.0 * t
            + 62.5 * t**2
            - 15.0 / (2 * np.pi * 12.5) * (np.cos(2 * np.pi * 12.5 * t) - 1.0)
        )
    )
    return rpm, angle


def _pitch(seed=3, error=0.01):
    rng = np.random.default_rng(seed)
    pitch = 1.0 + error * rng.standard_normal(TEETH)
    return pitch / pitch.mean()


def _pulse_signal(duration=8.0, noise=0.0, seed=1, pitch=None):
    """Pickup voltage: one sine period per tooth, the tooth edges placed by ``pitch``."""
    t = np.arange(int(RATE * duration)) / RATE
    rpm, angle = _profile(t)
    pitch = _pitch() if pitch is None else pitch
    revolutions = int(angle[-1] / (2 * np.pi)) + 2
    edge_angle = np.concatenate(([0.0], np.cumsum(np.tile(pitch, revolutions)))) * 2 * np.pi / 60
    tooth_phase = np.interp(angle + 0.5 * 2 * np.pi / 60, edge_angle, np.arange(len(edge_angle)))
    signal = np.sin(2 * np.pi * tooth_phase)
    if noise:
        signal += noise * np.random.default_rng(seed).standard_normal(len(t))
    return t, rpm, signal.astype(np.float32)


def _edge_times(pitch, duration=8.0, jitter_s=0.0, seed=2):
    """Exact edge times of the profile for teeth with relative ``pitch``, plus timing jitter."""
    t = np.linspace(0, duration, 400_001)
    _, angle = _profile(t)
    revolutions = int(angle[-1] / (2 * np.pi)) + 1
    edge_angle = np.concatenate(([0.0], np.cumsum(np.tile(pitch, revolutions)))) * 2 * np.pi / 60
    edge_angle = edge_angle[edge_angle < angle[-1]]
    times = np.interp(edge_angle, angle, t)
    return times + jitter_s * np.random.default_rng(seed).standard_normal(len(times))


def _relative_error(result, margin=0.3):
    truth, _ = _profile(result.time_s)
    inner = (result.time_s > result.time_s[0] + margin) & (
        result.time_s < result.time_s[-1] - margin
    )
    return np.abs(result.speed_rpm[inner] / truth[inner] - 1.0)


def test_pulses_with_tooth_spacing_error_within_0p1_percent():
    # noise 5e-4 of the amplitude: edge jitter ~ 5e-4 / (2π · 1.5 kHz) ≈ 0.05 µs, ~1e-4 per tooth
    _, _, signal = _pulse_signal(noise=5e-4)
    result = pulses_to_speed(signal, RATE, TEETH, out_rate_hz=2048)
    assert result.rate_hz == 2048
    assert np.max(_relative_error(result)) < 1e-3
    assert len(result.dropouts_s) == 0 and len(result.extra_pulses_s) == 0


def test_tooth_spacing_estimate_matches_the_wheel():
    pitch = _pitch()
    result = edges_to_speed(_edge_times(pitch), TEETH)
    # tooth 0 is the tooth after the first edge, which is the wheel's tooth 0 here
    np.testing.assert_allclose(result.tooth_spacing, pitch, atol=2e-4)
    assert np.max(_relative_error(result)) < 2e-4


def test_without_compensation_the_pitch_error_shows():
    pitch = _pitch()
    result = edges_to_speed(_edge_times(pitch), TEETH, compensate=False)
    # a 1 % RMS pitch error makes errors of several per cent between single teeth
    assert np.max(_relative_error(result)) > 0.01


def test_jittered_edges_within_0p1_percent():
    # 0.05 µs RMS timing jitter on a 1 % pitch-error wheel: ~1.3e-4 RMS per tooth at 2000 rpm
    result = edges_to_speed(_edge_times(_pitch(), jitter_s=5e-8), TEETH, out_rate_hz=4096)
    assert np.max(_relative_error(result)) < 1e-3


def test_settings_object_and_keywords_agree():
    # the options as one frozen SpeedSettings, with keywords overriding it: the same speed as the
    # keywords alone, within 0.1 % of the analytic profile (jittered 1 % pitch-error wheel)
    times = _edge_times(_pitch(), jitter_s=1e-6)
    settings = SpeedSettings(out_rate_hz=2048, lowpass_hz=80.0)
    by_settings = edges_to_speed(times, TEETH, settings, lowpass_hz=50.0)
    by_keywords = edges_to_speed(times, TEETH, out_rate_hz=2048, lowpass_hz=50.0)
    np.testing.assert_array_equal(by_settings.speed_rpm, by_keywords.speed_rpm)
    assert np.max(_relative_error(by_settings)) < 1e-3
    assert settings.lowpass_hz == 80.0  # frozen: the override made a copy
    with pytest.raises(IngestError, match=r"unknown speed option.*lowpas_hz"):
        edges_to_speed(times, TEETH, lowpas_hz=50.0)


def test_lowpass_averages_large_jitter():
    # 1 µs jitter: 0.14 … 0.26 % RMS per tooth; a 50 Hz low-pass keeps the 12.5 Hz content
    times = _edge_times(_pitch(), jitter_s=1e-6)
    raw = edges_to_speed(times, TEETH, out_rate_hz=2048)
    smooth = edges_to_speed(times, TEETH, out_rate_hz=2048, lowpass_hz=50.0)
    assert np.max(_relative_error(raw)) > 2e-3
    assert np.max(_relative_error(smooth)) < 1e-3


def test_dropped_pulse_is_flagged_not_a_spike():
    _, _, signal = _pulse_signal(noise=5e-4)
    edges = detect_edges(signal, RATE)
    # remove the pulse after the edge nearest 4 s: hold the signal low until the next edge
    k = int(np.argmin(np.abs(edges - 4.0)))
    low_start = int(np.ceil((edges[k] + 0.5 * (edges[k + 1] - edges[k])) * RATE))
    low_end = int(np.ceil((edges[k + 1] + 0.5 * (edges[k + 2] - edges[k + 1])) * RATE))
    signal = signal.copy()
    signal[low_start:low_end] = -1.0
    result = pulses_to_speed(signal, RATE, TEETH, out_rate_hz=2048)
    assert len(result.dropouts_s) == 1
    assert result.dropouts_s[0] == pytest.approx(edges[k + 1], abs=2e-5)
    assert np.max(_relative_error(result)) < 1e-3
    assert any("missing pulses" in w for w in result.warnings)


def test_extra_pulse_is_flagged_not_a_spike():
    pitch = _pitch()
    times = _edge_times(pitch)
    k = int(np.searchsorted(times, 5.0))
    spike = times[k] + 0.3 * (times[k + 1] - times[k])
    noisy = np.sort(np.append(times, spike))
    result = edges_to_speed(noisy, TEETH)
    assert result.extra_pulses_s.tolist() == [pytest.approx(spike)]
    assert np.max(_relative_error(result)) < 2e-4


def test_long_signal_loss_is_nan():
    times = _edge_times(_pitch())
    k = int(np.searchsorted(times, 3.0))
    lost = np.delete(times, np.arange(k, k + 30))
    result = edges_to_speed(lost, TEETH)
    inside = (result.time_s > times[k]) & (result.time_s < times[k + 29])
    assert np.isnan(result.speed_rpm[inside]).all()
    assert len(result.gaps_s) == 1
    outside = ~np.isnan(result.speed_rpm)
    truth, _ = _profile(result.time_s[outside])
    assert np.max(np.abs(result.speed_rpm[outside] / truth - 1)[50:-50]) < 5e-4


def test_streaming_matches_whole_signal():
    _, _, signal = _pulse_signal(duration=3.0, noise=5e-4)
    whole = pulses_to_speed(signal, RATE, TEETH, out_rate_hz=2048)
    threshold = (-0.2, 0.2)
    pieces = (
        SampledChannel("flywheel", "V", i / RATE, RATE, signal[i : i + 10_000])
        for i in range(0, len(signal), 10_000)
    )
    streamed = stream_speed(pieces, TEETH, threshold=threshold, out_rate_hz=2048)
    reference = pulses_to_speed(signal, RATE, TEETH, threshold=threshold, out_rate_hz=2048)
    np.testing.assert_allclose(streamed.edge_times_s, reference.edge_times_s, atol=1e-12)
    assert np.max(_relative_error(whole)) < 1e-3


def test_order_limit():
    assert check_order_limit(30, 60) == 30
    with pytest.raises(OrderLimitError, match=r"teeth/2 = 30"):
        check_order_limit(31, 60)


def test_flat_signal_is_refused():
    from torsion.ingest.errors import IngestError

    with pytest.raises(IngestError, match="flat"):
        pulses_to_speed(np.zeros(1000), RATE, TEETH)


# ----------------------------------------------------------------------------------------------
# Uniformity judged against the file's own precision (issue 12 point 5)


@pytest.mark.parametrize(
    "rate, decimals",
    [(51200.0, 8), (2048.0, 6), (1000.0, 3), (25600.0, 7), (5120.0, 6), (12800.0, 8)],
)
def test_csv_uniform_to_its_printed_decimals_gives_no_warning(tmp_path, rate, decimals):
    # Truth: the times were printed from exact multiples of 1 / rate, so they are uniform to
    # half the last printed decimal; the rate is recovered exactly.
    from torsion.ingest.sampled import read_sampled_csv
    from torsion.ingest.tracking.io import read_speed_csv

    n = int(0.5 * rate)
    t = 12.345 + np.arange(n) / rate
    path = tmp_path / "export.csv"
    with path.open("w") as f:
        f.write("time [s],gearbox_input [rpm]\n")
        for ti, v in zip(t, 1000 + np.sin(t), strict=True):
            f.write(f"{ti:.{decimals}f},{v:.4f}\n")
    log = read_sampled_csv(path)
    assert not [w for w in log.warnings if "not uniform" in w]
    assert log.channels["gearbox_input"].rate_hz == rate
    assert read_speed_csv(path).rate_hz == rate


def test_csv_with_real_jitter_still_warns(tmp_path):
    # 2 µs timing jitter at 2048 Hz printed with 9 decimals: far more than the precision explains
    from torsion.ingest.sampled import read_sampled_csv

    t = np.arange(2048) / 2048 + np.random.default_rng(3).normal(0, 2e-6, 2048)
    path = tmp_path / "jitter.csv"
    np.savetxt(
        path,
        np.column_stack([t, np.ones_like(t)]),
        delimiter=",",
        fmt="%.9f",
        header="time [s],x [V]",
        comments="",
    )
    assert [w for w in read_sampled_csv(path).warnings if "not uniform" in w]


# ----------------------------------------------------------------------------------------------
# Pickups as they are (issue 12 point 4): 50:1 amplitude, air-gap run-out, missing teeth, index


def _pickup_run(teeth, missing=0, duration=6.0, seed=4, noise=0.01):
    """A pickup on a run-up 300 -> 2100 rpm (7:1 in speed, so in voltage) whose gain also grows
    5:1 along the run (the air gap closing), with ±20 % air-gap run-out: 52:1 in amplitude, plus
    noise at 1 % of the smallest amplitude. The shaft starts half a tooth before a tooth edge.
    Truth: the analytic angle (closed form) and its derivative."""
    from torsion.model.sensors import PickupErrors, pickup_signal

    t = np.arange(int(RATE * duration)) / RATE
    rpm0, rpm1 = 300.0, 2100.0
    rpm = rpm0 + (rpm1 - rpm0) * t / duration
    start = -np.pi / teeth
    angle = start + 2 * np.pi / 60 * (rpm0 * t + 0.5 * (rpm1 - rpm0) * t**2 / duration)
    gain = np.exp(np.log(6.0) * (t / duration - 1.0))  # 1/6 -> 1
    amplitude = gain * rpm / 1000.0 * (1 + 0.2 * np.cos(angle + 0.7))
    volts = pickup_signal(
        angle,
        RATE,
        teeth,
        amplitude_v=gain,
        errors=PickupErrors(noise_rms=noise * amplitude.min(), seed=seed),
        missing=missing,
        runout=0.2 * np.exp(0.7j),
    )
    return t, rpm, angle, volts.astype(np.float32), amplitude


def test_adaptive_thresholds_lose_and_add_no_pulse_over_50_to_1():
    t, rpm, angle, volts, amplitude = _pickup_run(TEETH)
    assert amplitude.max() / amplitude.min() > 50  # the range of the issue
    edges = detect_edges(volts, RATE)
    # truth: one rising zero crossing per tooth, at angle 2π k / teeth
    expected = np.interp(2 * np.pi * np.arange(0, int(angle[-1] * TEETH / (2 * np.pi)) + 1)
                         / TEETH, angle, t)  # fmt: skip
    assert len(edges) == len(expected)
    # timing within 5 sigma of the noise's jitter: noise / slope of the voltage at the edge
    sigma_v = 0.01 * amplitude.min()
    slope = np.interp(expected, t, amplitude * 2 * np.pi * TEETH * rpm / 60)
    assert np.max(np.abs(edges - expected) / (sigma_v / slope)) < 5.0
    # the fixed thresholds of old lose the small pulses at the start
    assert len(detect_edges(volts, RATE, threshold="fixed")) < len(expected)
    result = edges_to_speed(edges, TEETH, out_rate_hz=2048)
    assert not result.dropouts_s.size and not result.extra_pulses_s.size


@pytest.mark.parametrize("teeth, missing", [(60, 2), (36, 1)])
def test_missing_tooth_wheel_gap_is_a_reference_and_speed_is_right_across_it(teeth, missing):
    # noise at 0.1 % of the smallest amplitude: timing jitter then costs < 0.03 % per tooth
    t, rpm, angle, volts, _ = _pickup_run(teeth, missing, noise=0.001)
    result = pulses_to_speed(volts, RATE, teeth, missing=missing, out_rate_hz=4096)
    assert not result.dropouts_s.size and not result.extra_pulses_s.size
    assert not [w for w in result.warnings if "missing pulses" in w or "extra" in w]
    # one reference per revolution, at the first tooth after the gap: angle 2π k (truth)
    revolutions = np.arange(1, int(angle[-1] / (2 * np.pi)) + 1)
    marks = np.interp(2 * np.pi * revolutions, angle, t)
    marks = marks[(marks > result.edge_times_s[0]) & (marks < result.edge_times_s[-1])]
    assert len(result.reference_s) == len(marks)
    # within half a sample: the voltage's slope changes at the gap's end (pickup_signal's model)
    assert np.max(np.abs(result.reference_s - marks)) < 0.5 / RATE
    inner = (result.time_s > 0.3) & (result.time_s < t[-1] - 0.3)
    truth = np.interp(result.time_s[inner], t, rpm)
    error = np.abs(result.speed_rpm[inner] / truth - 1)
    assert np.max(error) < 1e-3
    # right across the gaps too: the output samples within a gap of each mark
    near = np.zeros(inner.sum(), bool)
    for mark in result.reference_s:
        near |= np.abs(result.time_s[inner] - mark) < 3 * 60 / (teeth * 300)
    assert near.any() and np.max(error[near]) < 1e-3


def test_index_channel_checks_every_revolution():
    from torsion.model.sensors import index_signal

    _, _, angle, volts, _ = _pickup_run(TEETH)
    index = index_signal(angle + np.pi / TEETH, RATE)  # half a tooth before tooth 0's edge
    index_edges = detect_edges(index, RATE, threshold=(1.0, 4.0))
    edges = detect_edges(volts, RATE)
    result = edges_to_speed(edges, TEETH, index_times_s=index_edges)
    assert not [w for w in result.warnings if "revolutions between index" in w]
    assert len(result.reference_s) == len(index_edges)
    # one lost pulse: its revolution holds 59 edges, and the check names it
    damaged = np.delete(edges, 1000)
    checked = edges_to_speed(damaged, TEETH, index_times_s=index_edges)
    named = [w for w in checked.warnings if "revolutions between index" in w]
    assert len(named) == 1 and "1 of" in named[0] and "59 edges" in named[0]


def test_manifest_60_minus_2_wheel_with_index_through_ingest(tmp_path):
    # A flywheel 60-2 trigger wheel and a once-per-revolution index in a test log, ingested with
    # a manifest giving teeth = 60, missing = 2, index = "crank_index". Truth: the run-up's
    # closed form 900 + 300 t rpm; the gap gives no dropout warning.
    import pandas as pd
    from torsion.ingest.pipeline import ingest_batch
    from torsion.ingest.testlog import write_testlog
    from torsion.ingest.types import TestLog
    from torsion.model.sensors import index_signal, pickup_signal

    t = np.arange(int(RATE * 4)) / RATE
    angle = 2 * np.pi / 60 * (900.0 * t + 150.0 * t**2) - np.pi / 60
    volts = pickup_signal(angle, RATE, 60, missing=2, runout=0.2).astype(np.float32)
    index = index_signal(angle + np.pi / 60, RATE).astype(np.float32)
    log = TestLog(
        "sim",
        channels={
            "flywheel": SampledChannel("flywheel", "V", 0.0, RATE, volts, {}),
            "crank_index": SampledChannel("crank_index", "V", 0.0, RATE, index, {}),
        },
    )
    source = tmp_path / "sim.mcap"
    write_testlog(source, log)
    manifest = tmp_path / "m.toml"
    manifest.write_text(
        "[campaign]\nname = 'x'\nspeed_rate_hz = 2048\n\n[[sensors]]\nchannel = 'flywheel'\n"
        "teeth = 60\nmissing = 2\nindex = 'crank_index'\n\n[[files]]\npath = 'sim.mcap'\n"
    )
    from torsion.ingest.manifest import load_manifest

    summary = ingest_batch(load_manifest(manifest), tmp_path / "out", progress=False)
    assert summary["failures"] == [] and summary["runs"] == 1
    text = json.dumps(summary)
    assert "missing pulses" not in text and "revolutions between index" not in text, [
        w for w in summary.get("warnings", []) if "flywheel" in w
    ]
    run = pd.read_csv(tmp_path / "out" / "runs" / "sim_r01.csv")
    truth = 900.0 + 300.0 * run["time [s]"]
    np.testing.assert_allclose(run["flywheel [rpm]"], truth, rtol=1e-3)


def _vibrating_shaft_edges(teeth, shaft_order, rev_per_s=5.0, duration=3.0, amplitude=0.02):
    """Edges of a perfect wheel on a shaft turning at ``rev_per_s`` (1 + a cos(2π q θ)).

    Speed ``F (1 + a cos(2π q F t))`` rev/s, so the angle (rev) is
    ``F t + a / (2π q) sin(2π q F t)`` in closed form; edge ``i`` is where it reaches
    ``i / teeth`` (dense grid, interpolated: 1e-9 s).
    """
    t = np.linspace(0.0, duration, 600_001)
    angle = rev_per_s * t + amplitude / (2 * np.pi * shaft_order) * np.sin(
        2 * np.pi * shaft_order * rev_per_s * t
    )
    edges = np.arange(int(angle[-1] * teeth)) / teeth
    return np.interp(edges, angle, t)


def _pitch_warnings(result):
    return [w for w in result.warnings if "pitch harmonic" in w]


def test_warns_only_when_an_engine_order_cannot_be_separated_from_a_pitch_harmonic():
    """Engine order 3 on a shaft behind a gear: 3 / ratio shaft orders.

    Locked (ratio exactly 1/3: shaft order 9, a pitch harmonic) the compensation keeps the
    order whole and says nothing; far off (δ = 0.2 shaft orders over R = 15 revolutions,
    δR = 3: the per-tooth average cancels it) nothing either. At δ = 0.05 (δR = 0.75) the run
    is too short: the per-tooth average takes ``|sin(π δ R) / (R sin(π δ))|`` = 30 % of the
    order for pitch error (Dirichlet kernel), and the warning says so, naming the engine order,
    the harmonic and the shaft's speed ratio.
    """
    from torsion.ingest.speed import estimate_tooth_spacing, inseparable_orders, order_leak

    teeth, a = 64, 0.02
    # locked: the 9th shaft order is kept (not compensated away), no warning
    locked = _vibrating_shaft_edges(teeth, 9.0, amplitude=a)
    res = edges_to_speed(locked, teeth, out_rate_hz=4096.0, shaft_ratio=1 / 3)
    assert _pitch_warnings(res) == []
    rpm = res.speed_rpm
    inner = slice(len(rpm) // 5, -len(rpm) // 5)
    swing = 0.5 * (np.max(rpm[inner]) - np.min(rpm[inner])) / np.mean(rpm[inner])
    assert swing == pytest.approx(a, rel=0.02)  # the order survives the compensation whole
    # far off: averaged out of the estimate, no warning
    far = _vibrating_shaft_edges(teeth, 9.2, amplitude=a)
    assert _pitch_warnings(edges_to_speed(far, teeth, shaft_ratio=3 / 9.2)) == []
    # inseparable in this run: warned once, naming order, harmonic and ratio
    near = _vibrating_shaft_edges(teeth, 9.05, amplitude=a)
    res = edges_to_speed(near, teeth, shaft_ratio=3 / 9.05, max_engine_order=3.0)
    (warning,) = _pitch_warnings(res)
    assert "engine order 3 " in warning and "pitch harmonic 9 " in warning
    assert "0.3315 x engine" in warning
    # each tooth is averaged over the revolutions whose centred window fits: one less
    revolutions = (len(near) - 1) / teeth - 1.0
    clash = inseparable_orders(teeth, 3 / 9.05, revolutions, 3.0)
    # engine order 2 = shaft order 6.03 is as close to harmonic 6 (δR = 0.5): named too
    assert [(m, k) for m, k, _, _ in clash] == [(6, 2.0), (9, 3.0)]
    assert "engine order 2 " in warning and "pitch harmonic 6 " in warning
    # the leak quoted is what the estimate really takes: harmonic 9 of the uncompensated
    # pitch estimate against the locked case's (an interval is 1 / speed: -a cos per tooth)
    pattern = np.fft.rfft(estimate_tooth_spacing(near, teeth) - 1.0)
    measured = abs(pattern[9]) / (a * teeth / 2)
    assert measured == pytest.approx(order_leak(0.05, revolutions), abs=0.03)
    assert 0.2 < measured < 0.4


def test_natural_spline_gives_scipys_numbers():
    """ingest.speed.natural_spline against scipy's CubicSpline(bc_type="natural") (the second
    method): the same float64s, bit for bit, on uneven knots, at the knots and between."""
    from scipy.interpolate import CubicSpline
    from torsion.ingest.speed import natural_spline

    rng = np.random.default_rng(29)
    for n in (3, 4, 17, 3000):
        x = np.cumsum(rng.uniform(0.1, 2.0, n)) * 1e-3
        y = rng.normal(1000.0, 50.0, n)
        at = np.concatenate([rng.uniform(x[0], x[-1], 2000), x])
        expected = CubicSpline(x, y, bc_type="natural", extrapolate=False)(at)
        assert np.array_equal(natural_spline(x, y, at), expected)
    # a natural spline of a straight line is that line
    x = np.array([0.0, 0.3, 1.1, 2.0, 2.2])
    assert np.allclose(natural_spline(x, 5.0 - 2.0 * x, np.array([0.7, 2.1])), [3.6, 0.8])


def test_spline_pieces_are_searchsorteds():
    """ingest.speed._pieces against np.searchsorted (the second method) on sorted and unsorted
    points, at the knots, one float either side of them and outside the knots."""
    from torsion.ingest.speed import _pieces

    rng = np.random.default_rng(29)
    for n in (3, 5, 1000, 30000):
        x = np.cumsum(rng.uniform(0.001, 2.0, n)) * 1e-4
        at = np.concatenate(
            [
                rng.uniform(x[0] - 1e-3, x[-1] + 1e-3, 5000),
                x,
                np.nextafter(x, -np.inf),
                np.nextafter(x, np.inf),
            ]
        )
        for points in (at, np.sort(at)):
            expected = np.clip(np.searchsorted(x, points, side="right") - 1, 0, n - 2)
            assert np.array_equal(_pieces(x, points), expected)
