"""The pedal rise leading into a run-up (ingest.runs.pedal_onset), against an analytic pedal.

Truth: a pedal held at a creep level, then ramped linearly to full over a known time from a
known onset, sampled like J1939 EEC2 (20 Hz, 0.4 % resolution, frames at an arbitrary phase).
The 10 %/90 % points of a linear ramp lie at onset + 0.1 ramp and onset + 0.9 ramp, so the
recovered onset and ramp are exact up to the sampling and quantisation (limits: a fifth of the
20 Hz frame period for the onset, 3 % for the ramp).
"""

from __future__ import annotations

import numpy as np
import pytest
from torsion.ingest.runs import RunCriteria, pedal_onset


def _pedal(onset: float, ramp: float, base: float, held: float, phase: float, end: float = 12.0):
    t = np.arange(phase, end, 0.05)
    p = np.clip(base + (held - base) * (t - onset) / ramp, base, held)
    return t, np.round(p / 0.4) * 0.4


@pytest.mark.parametrize(
    "onset, ramp, base, phase",
    [(1.0, 1.5, 18.4, 0.0319), (2.37, 0.8, 0.0, 0.011), (0.9, 2.5, 25.0, 0.047)],
)
def test_onset_and_ramp_of_a_linear_pedal_rise(onset, ramp, base, phase):
    t, p = _pedal(onset, ramp, base, 100.0, phase)
    # the run starts some time into the rise (ingest's speed minimum), ends at 10 s
    found = pedal_onset(t, p, onset + 0.9 * ramp, 10.0, RunCriteria())
    assert found is not None
    got_onset, got_ramp = found.onset_s, found.ramp_s
    assert got_onset == pytest.approx(onset, abs=0.01)
    assert got_ramp == pytest.approx(ramp, rel=0.03)


def test_no_onset_when_the_pedal_was_held_before_the_run():
    t = np.arange(0.0, 10.0, 0.05)
    p = np.full_like(t, 99.6)
    assert pedal_onset(t, p, 3.0, 9.0, RunCriteria()) is None
    # a rise smaller than onset_min_step_pct (20 %) is not an onset either
    t, p = _pedal(1.0, 1.0, 90.0, 96.0, 0.02)
    assert pedal_onset(t, p, 2.5, 9.0, RunCriteria()) is None


def test_only_the_stretch_after_the_previous_run_is_searched():
    # an earlier rise (to 60 %) before `earliest` must not be taken for this run's onset
    t = np.arange(0.0, 12.0, 0.05)
    p = np.where(t < 2.0, 60.0, np.where(t < 3.0, 20.0, 20.0 + 80.0 * np.clip((t - 4.0), 0, 1)))
    found = pedal_onset(t, p, 5.5, 11.0, RunCriteria(), earliest_s=2.5)
    onset, ramp = found.onset_s, found.ramp_s
    assert onset == pytest.approx(4.0, abs=0.01)
    assert ramp == pytest.approx(1.0, rel=0.03)


# --- through find_runs, on synthetic J1939 logs (pedal SPN 91 at 20 Hz, engine speed SPN 190 at
# 100 Hz with a 15 rpm 3rd-order ripple, current gear SPN 523): the truth is the log's own recipe


def _can_log(pedal_fn, rpm_fn, gear_fn=None, t0=0.0, t1=14.0):
    import pandas as pd

    rows = []
    for t in np.arange(t0, t1, 0.05) + 0.003:
        rows.append((t, 91, float(np.round(pedal_fn(t) / 0.4) * 0.4), 0))
    for t in np.arange(t0, t1, 0.01) + 0.001:
        rpm = rpm_fn(t)
        rows.append((t, 190, rpm + 15.0 * np.sin(2 * np.pi * 3 * rpm / 60 * t), 0))
    if gear_fn is not None:
        for t in np.arange(t0, t1, 0.1) + 0.007:
            rows.append((t, 523, float(gear_fn(t)), 3))
    frame = pd.DataFrame(rows, columns=["time_s", "spn", "value", "source_address"])
    return frame.sort_values("time_s", kind="stable").reset_index(drop=True)


def _ramp(t, start, length, low, high):
    return low + (high - low) * np.clip((t - start) / length, 0.0, 1.0)


def _runs(frame, **kwargs):
    from torsion.ingest.runs import find_runs

    return find_runs(frame, {}, file="synthetic", gear=10, load="full", **kwargs)


def test_a_run_up_from_creep_gets_its_own_pedal_rise():
    frame = _can_log(
        lambda t: _ramp(t, 1.0, 1.5, 18.4, 100.0),
        lambda t: 650.0 + 90.0 * max(t - 1.3, 0.0),
    )
    (run,) = [r for r in _runs(frame) if r.metadata.get("kind", "run_up") == "run_up"]
    assert run.metadata["onset_s"] == pytest.approx(1.0, abs=0.02)
    assert run.metadata["ramp_s"] == pytest.approx(1.5, rel=0.03)
    assert run.metadata["onset_rpm"] == pytest.approx(650.0, abs=2.0)


def test_an_earlier_tip_in_is_not_the_run_ups_rise():
    # a tip-in at 2 s (0.2 s ramp, released at 3.4 s), the pedal at 0 % from 3.5 s, then a
    # run-up whose pedal rises at 5.5 s over 1.0 s; steady 738 rpm before it
    def pedal(t):
        if t < 3.5:
            return _ramp(t, 2.0, 0.2, 0.0, 100.0) if t < 3.4 else 0.0
        return _ramp(t, 5.5, 1.0, 0.0, 100.0)

    frame = _can_log(pedal, lambda t: 738.0 + 100.0 * max(t - 5.7, 0.0))
    runs = _runs(frame)
    ups = [r for r in runs if r.metadata.get("kind", "run_up") == "run_up"]
    assert len(ups) == 1
    assert ups[0].metadata["onset_s"] == pytest.approx(5.5, abs=0.02)
    assert ups[0].metadata["ramp_s"] == pytest.approx(1.0, rel=0.03)
    assert ups[0].metadata["onset_rpm"] == pytest.approx(738.0, abs=2.0)


def test_no_onset_when_the_speed_fell_into_the_run():
    # the driver lifts off for a shift (9.0-9.8 s) while the speed falls 1800 -> 1300 rpm, then
    # the pedal comes back over 0.5 s: the speed before that rise is not the run's start state
    def pedal(t):
        if t < 9.0:
            return _ramp(t, 1.0, 1.0, 18.4, 100.0)
        return 0.0 if t < 9.8 else _ramp(t, 9.8, 0.5, 0.0, 100.0)

    def rpm(t):
        if t < 9.0:
            return 650.0 + 1150.0 * min(max(t - 1.2, 0.0) / 7.8, 1.0)
        if t < 9.8:
            return 1800.0 - 500.0 * (t - 9.0) / 0.8
        return 1300.0 + 120.0 * (t - 9.8)

    frame = _can_log(pedal, rpm, gear_fn=lambda t: 9 if t < 9.4 else 10)
    second = [r for r in _runs(frame) if r.gear == 10]
    assert second, "the run-up in 10th gear is found"
    onset = second[0].metadata.get("onset_s")
    assert onset is None or onset == pytest.approx(9.8, abs=0.02)
    if onset is not None:  # then its speed must be the one before the rise, not above the start
        assert second[0].metadata["onset_rpm"] <= second[0].metadata["start_rpm"] + 26.0


def test_no_onset_for_a_log_that_starts_inside_a_rise():
    # the pedal ramps 18 -> 100 % from 2.0 s over 1.5 s; the log starts at 2.75 s, the engine
    # already accelerating: nothing shows the state before the rise
    frame = _can_log(
        lambda t: _ramp(t, 2.0, 1.5, 18.4, 100.0),
        lambda t: 650.0 + 110.0 * max(t - 2.0, 0.0),
        t0=2.75,
    )
    (run,) = _runs(frame)
    assert "onset_s" not in run.metadata


def test_a_gap_in_a_sampled_pedal_is_not_a_release():
    from types import SimpleNamespace

    from torsion.ingest.runs import find_runs, sampled_pedal
    from torsion.ingest.types import SampledChannel

    rate = 1000.0
    t = np.arange(0.0, 12.0, 1.0 / rate)
    throttle = _ramp(t, 1.0, 1.5, 18.4, 100.0)
    throttle[(t >= 6.0) & (t < 6.05)] = np.nan  # a 50 ms dropout of the logger
    rpm = 650.0 + 100.0 * np.clip(t - 1.3, 0.0, None)
    speed = SimpleNamespace(time_s=t, speed_rpm=rpm, rate_hz=rate)
    pedal = sampled_pedal({"Throttle": SampledChannel("Throttle", "%", 0.0, rate, throttle)})
    assert pedal is not None and np.all(np.isfinite(pedal[1]))
    runs = find_runs(None, {"flywheel": speed}, file="synthetic", gear=10, load="full", pedal=pedal)
    assert [r.metadata.get("kind", "run_up") for r in runs] == ["run_up"]
    assert runs[0].metadata["onset_s"] == pytest.approx(1.0, abs=0.02)
    assert runs[0].metadata["ramp_s"] == pytest.approx(1.5, rel=0.03)
