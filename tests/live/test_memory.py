"""Bounded memory: what a live session keeps does not grow with the runs it has seen.

The long replay of ``benchmarks/live.py`` (30 minutes of data, 173 runs) measures the resident
size; here a shorter one of the same kind (the sample WOT log looped, one run per loop, at
max rate with an injected clock) counts, with ``tracemalloc``, the bytes still allocated at
each run's end that were allocated after the first runs: the per-run records of the summary
are all that may stay (about 2 kB a run). A buffer kept per run (a run's tracking result or
speeds: hundreds of kB), a list of every item's latency (16 kB a run) or a history of order
columns would fail it.
"""

from __future__ import annotations

import gc
import tracemalloc

import numpy as np
import pytest

from .conftest import WOT, sample_sensors

RUNS = 5
WARM = 2  # runs before tracing starts: caches, kernels, the first prediction of each kind


@pytest.mark.slow
def test_retained_bytes_do_not_grow_with_the_number_of_runs():
    from torsion.workflow.live import LiveSession, LiveSettings, ManualClock
    from torsion.workflow.live.sources import ReplaySource

    retained: list[int] = []

    class Probe(LiveSession):
        def _complete(self, run, complete: bool = True) -> None:
            super()._complete(run, complete)
            gc.collect()
            if len(self.runs) == WARM:
                tracemalloc.start(1)
            elif tracemalloc.is_tracing():
                retained.append(tracemalloc.get_traced_memory()[0])

    settings = LiveSettings(sensors=sample_sensors(), name_prefix="loop", update_s=0.5)
    session = Probe([ReplaySource(WOT, rate=None, repeat=RUNS)], settings, clock=ManualClock())
    try:
        summary = session.run()
    finally:
        tracemalloc.stop()
    assert len(summary["runs"]) == RUNS  # one run per loop of the log
    assert len(retained) == RUNS - WARM
    # the bytes allocated since the warm runs and still held at each later run's end: the
    # items in flight on the stream (at most the queue's 512) and the run records. Per run
    # (least squares), and in all, against what one run's kept buffers would add
    per_run = np.polyfit(np.arange(len(retained)), retained, 1)[0]
    print("retained", retained, "per run", per_run)
    assert per_run < 8e3, retained
    assert max(retained) < 1.5e6, retained
