"""Simulated pickup runs through ingest: compensation keeps the engine orders by itself (issue 12).

The virtual test chain (``torsion simulate --pulses`` → MCAP → ``torsion ingest`` with a
manifest that gives only ``teeth`` per sensor) must give the same 3rd-order peaks on the gearbox
input and output as the simulation's own speed output in the same file (``<place>_speed``
channels, the truth, which ingest keeps as the places' alternates): within 2 %.
"""

from __future__ import annotations

import pytest
from torsion.ingest.tracking import read_speed_csv, track_run

import torsion.cli.main

MANIFEST = """
[campaign]
name = "pickup chain"
speed_rate_hz = 2048

[[sensors]]
channel = "flywheel"
teeth = 132

[[sensors]]
channel = "gearbox_input"
teeth = 60

[[sensors]]
channel = "gearbox_output"
teeth = 128

[[files]]
path = "run.mcap"
load = "full"
gear = {gear}
throttle = "wot"
"""


def _peaks(tmp_path, gear: int) -> dict[str, tuple[float, float]]:
    log = tmp_path / "run.mcap"
    rc = torsion.cli.main.main(
        [
            "simulate",
            "--gear",
            str(gear),
            "--load",
            "full",
            "--throttle",
            "wot",
            "--end-rpm",
            "1300",
            "--rate",
            "2048",
            "--pulses",
            "--out",
            str(log),
        ]
    )
    assert rc == 0
    (tmp_path / "manifest.toml").write_text(MANIFEST.format(gear=gear))
    out = tmp_path / "ingest"
    manifest = str(tmp_path / "manifest.toml")
    assert torsion.cli.main.main(["ingest", manifest, "--out", str(out)]) == 0
    (csv,) = sorted((out / "runs").glob("*.csv"))
    # each place once in the run (issue 24): the simulation's own speeds, the truth, are the
    # places' alternates, written on the run's grid apart; tracked with the run as before
    run = read_speed_csv(csv)
    truth = read_speed_csv(out / "runs" / "alternates" / csv.name)
    assert truth.start_s == run.start_s and truth.rate_hz == run.rate_hz
    run.speeds_rpm.update(truth.speeds_rpm)
    result = track_run(run, orders=(3,), method="vkf", maps=False)
    peaks = {}
    for place in ("gearbox_input", "gearbox_output"):
        pulses = result.order(place, 3).resonance.peak_amplitude_rpm
        truth = result.order(f"{place}_speed", 3).resonance.peak_amplitude_rpm
        peaks[place] = (pulses, truth)
    return peaks


def _check(peaks, output_tolerance=0.02):
    for place, (pulses, truth) in peaks.items():
        tolerance = output_tolerance if place == "gearbox_output" else 0.02
        assert pulses == pytest.approx(truth, rel=tolerance), place


def test_pickups_in_10th_gear_keep_the_3rd_order(tmp_path):
    _check(_peaks(tmp_path, 10))


@pytest.mark.slow
@pytest.mark.parametrize("gear", [6, 14])
def test_pickups_in_other_gears_keep_the_3rd_order(tmp_path, gear):
    # 6th gear, gearbox output (0.15 x engine speed, 3rd-order maximum 6.5 rpm): the speed
    # output used to be point samples of the simulated speed, whose gear-mesh orders at 1-3 kHz
    # folded onto the 3rd order at 2048 Hz (+2.6 %); it is now the mean over each output
    # period (torsion.workflow.virtual_test.period_mean_speed_rpm), like a logger's channel.
    _check(_peaks(tmp_path, gear))


def test_speed_channel_is_the_period_mean_and_streams_like_the_whole_record():
    """``θ = ω t + (a / 2πf) sin(2πf t)``: the mean speed over ``T`` centred on ``t`` is
    ``ω + a cos(2πf t) sin(πfT) / (πfT)`` in closed form. A component just below the output
    rate (what point samples fold onto a low order) is kept by that factor only, ~2 %, and
    the chunked writer gives the whole record's values."""
    import numpy as np

    from torsion.workflow.virtual_test import _MeanSpeedStream, period_mean_speed_rpm

    angle_rate, rate = 51_200.0, 2048.0
    period = 1.0 / rate
    t_angle = np.arange(int(2.0 * angle_rate)) / angle_rate
    omega, a = 100.0, 3.0  # rad/s
    t_out = np.arange(int(2.0 * rate)) / rate
    for f in (65.0, rate - 40.0):
        angle = omega * t_angle + a / (2 * np.pi * f) * np.sin(2 * np.pi * f * t_angle)
        got = period_mean_speed_rpm(t_out, angle, angle_rate, period) * 2 * np.pi / 60
        x = np.pi * f * period
        exact = omega + a * np.cos(2 * np.pi * f * t_out) * np.sin(x) / x
        inner = slice(1, -1)  # the first and last windows are cut to the record
        # the window ends fall between 51.2 kHz angle samples, interpolated linearly: each end
        # is off by at most h²/8 max|θ''| = h²/8 a 2πf, the mean by twice that over T
        h = 1.0 / angle_rate
        bound = 2 * h**2 / 8 * a * 2 * np.pi * f / period
        np.testing.assert_allclose(got[inner], exact[inner], rtol=0, atol=bound)
        stream = _MeanSpeedStream(angle_rate, period)
        pieces, i, j = [], 0, 0
        for step_out, step_angle in ((700, 17_000), (1, 30), (900, 25_000), (3000, 40_000)):
            pieces.append(stream.feed(t_out[i : i + step_out], angle[j : j + step_angle], j))
            i, j = i + step_out, j + step_angle
        pieces.append(stream.feed(t_out[i:], angle[j:], j, final=True))
        np.testing.assert_allclose(
            np.concatenate(pieces),
            period_mean_speed_rpm(t_out, angle, angle_rate, period),
            rtol=0,
            atol=1e-9,
        )
