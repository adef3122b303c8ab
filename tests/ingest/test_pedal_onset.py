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
    got_onset, got_ramp = found
    assert got_onset == pytest.approx(onset, abs=0.01)
    assert got_ramp == pytest.approx(ramp, rel=0.03)


def test_no_onset_when_the_pedal_was_held_before_the_run():
    t = np.arange(0.0, 10.0, 0.05)
    p = np.full_like(t, 99.6)
    assert pedal_onset(t, p, 3.0, 9.0, RunCriteria()) is None
    # a rise smaller than onset_min_step_pct (10 %) is not an onset either
    t, p = _pedal(1.0, 1.0, 90.0, 96.0, 0.02)
    assert pedal_onset(t, p, 2.5, 9.0, RunCriteria()) is None


def test_only_the_stretch_after_the_previous_run_is_searched():
    # an earlier rise (to 60 %) before `earliest` must not be taken for this run's onset
    t = np.arange(0.0, 12.0, 0.05)
    p = np.where(t < 2.0, 60.0, np.where(t < 3.0, 20.0, 20.0 + 80.0 * np.clip((t - 4.0), 0, 1)))
    onset, ramp = pedal_onset(t, p, 5.5, 11.0, RunCriteria(), earliest_s=2.5)
    assert onset == pytest.approx(4.0, abs=0.01)
    assert ramp == pytest.approx(1.0, rel=0.03)
