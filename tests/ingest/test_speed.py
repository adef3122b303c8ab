"""Pulse trains with a known speed profile → speed, against the analytic truth."""

from __future__ import annotations

import numpy as np
import pytest
from torsion.ingest.errors import OrderLimitError
from torsion.ingest.speed import (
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


@pytest.mark.parametrize("rate, decimals", [(51200.0, 8), (2048.0, 6), (1000.0, 3)])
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
