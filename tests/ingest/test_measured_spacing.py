"""A wheel's measured tooth spacing (``[[sensors]] tooth_spacing``): read, placed on the edges
by the wheel's reference or by correlation, and what it removes that the run's own estimate
cannot (a pitch error at an engine order), on edges whose answer is known."""

from __future__ import annotations

import numpy as np
import pytest
from torsion.ingest.errors import IngestError
from torsion.ingest.speed import edges_to_speed
from torsion.ingest.tooth_spacing import measured_positions

from torsion.sensors import SensorError, load_sensors

RPM, ORDER, AMP = 1200.0, 3.0, 20.0


def _edges(teeth: int, pitch: np.ndarray, seconds: float = 4.0, missing: int = 0, skip: int = 0):
    """Edge times of a wheel turning at ``RPM + AMP sin(ORDER θ)`` (θ from tooth 0's edge) whose
    tooth positions have the relative pitch ``pitch``; the gap's edges removed, and the first
    ``skip`` edges (the record starts elsewhere on the wheel)."""
    revs = int(RPM / 60.0 * seconds) + 2
    angle = np.concatenate(([0.0], np.cumsum(np.tile(pitch, revs)))) / teeth  # revolutions
    fine = np.linspace(0.0, angle[-1], 40 * len(angle))
    speed = (RPM + AMP * np.sin(2 * np.pi * ORDER * fine)) / 60.0
    t = np.concatenate(([0.0], np.cumsum(np.diff(fine) * 0.5 * (1 / speed[1:] + 1 / speed[:-1]))))
    times = np.interp(angle, fine, t)
    position = np.arange(len(times)) % teeth
    keep = position < teeth - missing
    times = times[keep][skip:]
    return times[times <= seconds]


def _third_order_error(result) -> float:
    """RMS [rpm] of the speed minus the true speed at the output instants (away from the ends)."""
    # the true speed at each output instant: invert t(θ) on the same fine grid
    t, v = result.time_s, result.speed_rpm
    inner = (t > 0.3) & (t < t[-1] - 0.3) & np.isfinite(v)
    fine = np.linspace(0.0, RPM / 60.0 * 5.0, 400_000)
    speed = (RPM + AMP * np.sin(2 * np.pi * ORDER * fine)) / 60.0
    time = np.concatenate(
        ([0.0], np.cumsum(np.diff(fine) * 0.5 * (1 / speed[1:] + 1 / speed[:-1])))
    )
    truth = np.interp(t[inner], time, speed * 60.0)
    return float(np.sqrt(np.mean((v[inner] - truth) ** 2)))


def _pitch(teeth: int, seed: int, rms: float = 0.004) -> np.ndarray:
    rng = np.random.default_rng(seed)
    pitch = 1 + rms * rng.standard_normal(teeth)
    return pitch / pitch.mean()


def test_a_gap_wheel_given_its_pitches_without_the_gap_positions():
    pitches = np.arange(1.0, 59.0)  # 57 tooth pitches and the gap's (58 values)
    positions = measured_positions(pitches, 60, 2)
    assert len(positions) == 60
    expected = np.concatenate((pitches[:-1], np.full(3, pitches[-1] / 3)))
    np.testing.assert_allclose(positions, expected / expected.mean())
    with pytest.raises(IngestError, match="holds 57 pitches; the wheel has 60 or 58"):
        measured_positions(pitches[:-1], 60, 2)


def test_a_measured_spacing_removes_the_pitch_error_at_the_engine_order():
    """On a 60-2 wheel turning with a 3rd order locked to its angle, the run's estimate leaves
    the pitch error's harmonics 1-12 in the speed (the engine orders' harmonics up to order 12,
    which it cannot tell from vibration); the measured spacing, placed by the gap, removes
    them. Truth: that part of the pitch pattern, as a speed (a longer pitch reads slower)."""
    teeth, missing = 60, 2
    pitch = _pitch(teeth, 5)
    edges = _edges(teeth, pitch, missing=missing, skip=7)
    own = edges_to_speed(edges, teeth, missing=missing, shaft_ratio=1.0, out_rate_hz=4096.0)
    given = edges_to_speed(
        edges, teeth, missing=missing, shaft_ratio=1.0, out_rate_hz=4096.0, tooth_spacing=pitch
    )
    assert not [w for w in given.warnings if "tooth_spacing" in w]
    spectrum = np.fft.rfft(pitch - 1.0)
    spectrum[13:] = 0.0
    left = RPM * float(np.sqrt(np.mean(np.fft.irfft(spectrum, teeth) ** 2)))
    assert _third_order_error(own) == pytest.approx(left, rel=0.1)
    assert _third_order_error(given) < 0.1 * left


@pytest.mark.parametrize("skip", [0, 1, 17, 59])
def test_a_wheel_without_reference_is_placed_by_correlation(skip):
    """No gap, no index: the given pattern is placed where it fits the run's own pattern (the
    kept engine-order harmonics left out); the record may start at any tooth."""
    teeth = 60
    pitch = _pitch(teeth, 11)
    edges = _edges(teeth, pitch, skip=skip)
    result = edges_to_speed(edges, teeth, shaft_ratio=1.0, tooth_spacing=pitch, out_rate_hz=4096.0)
    expected = np.roll(pitch, -skip)  # the pitch after the record's first edge is tooth `skip`
    np.testing.assert_allclose(result.tooth_spacing, expected, atol=1e-12)
    assert _third_order_error(result) < 0.05


def test_a_spacing_that_is_not_this_wheels_is_not_placed_without_a_reference():
    teeth = 60
    edges = _edges(teeth, _pitch(teeth, 11))
    other = _pitch(teeth, 99)
    result = edges_to_speed(edges, teeth, shaft_ratio=1.0, tooth_spacing=other)
    assert any("cannot be placed" in w for w in result.warnings)
    own = edges_to_speed(edges, teeth, shaft_ratio=1.0)
    np.testing.assert_allclose(result.tooth_spacing, own.tooth_spacing)


def test_a_spacing_measured_from_another_tooth_is_named_on_a_gap_wheel():
    teeth, missing = 60, 2
    pitch = _pitch(teeth, 5, rms=0.01)
    edges = _edges(teeth, pitch, missing=missing)
    result = edges_to_speed(
        edges, teeth, missing=missing, shaft_ratio=1.0, tooth_spacing=np.roll(pitch, 5)
    )
    assert any("55 teeth on from the reference" in w for w in result.warnings)


def test_the_sensor_schema_reads_a_spacing_list_and_file(tmp_path):
    (tmp_path / "wheel.txt").write_text("# dividing head, deg\n6.01, 5.99\n" + "6\n" * 56)
    path = tmp_path / "sensors.toml"
    path.write_text(
        '[[sensors]]\nchannel = "crank"\nteeth = 60\nmissing = 2\ntooth_spacing = "wheel.txt"\n'
        '[[sensors]]\nchannel = "gb"\nteeth = 4\ntooth_spacing = [1.0, 1.01, 0.99, 1.0]\n',
        encoding="utf-8",
    )
    sensors = load_sensors(path)
    assert len(sensors["crank"].tooth_spacing) == 58 and sensors["crank"].tooth_spacing[0] == 6.01
    assert sensors["gb"].meta()["tooth_spacing"] == [1.0, 1.01, 0.99, 1.0]
    (tmp_path / "wheel.txt").write_text("6\n6\nsix\n")
    with pytest.raises(SensorError, match=r"wheel\.txt, line 3: expected a number, found 'six'"):
        load_sensors(path)
    (tmp_path / "wheel.txt").write_text("6\n" * 59)
    with pytest.raises(SensorError, match=r"holds 59 pitches; the 60-2 wheel has 60 or 58"):
        load_sensors(path)
