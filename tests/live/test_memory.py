"""Bounded memory: what a live session keeps does not grow with the runs it has seen, and a
replay's frames do not run ahead of its pickup chunks.

The long replay of ``benchmarks/live.py`` (30 minutes of data, 173 runs) measures the resident
size; here a shorter one of the same kind (the sample WOT log looped, one run per loop, at
max rate with an injected clock) counts, with ``tracemalloc``, the bytes still allocated at
each run's end that were allocated after the first runs. The items in flight on the stream
make that vary by a few hundred kB from run to run, so the bound per run (400 kB) catches a
run's buffers kept (its five speeds alone are 0.8 MB), not small records; the latencies, once
a list of every item's (16 kB a run), are a fixed-size histogram (tests/live/test_processing.py).
The growth the benchmark measured came from the frames running ahead: checked directly."""

from __future__ import annotations

import gc
import tracemalloc

import numpy as np
import pytest

from .conftest import WOT, sample_sensors

RUNS = 6  # measured (2 cores, loaded): 33 s; retained 5.69, 5.84, 5.91, 5.93 MB after runs 3-6
WARM = 2  # runs before tracing starts: caches, kernels, the first prediction of each kind


@pytest.mark.slow
def test_retained_bytes_do_not_grow_with_the_runs_and_frames_keep_pace():
    """One replay of RUNS loops: (1) the bytes allocated after the warm runs and still held at
    each later run's end grow by less than one run's kept buffers per run; (2) the frames and
    the pickup chunks reach the session within what the pacing guarantees (``Pacing``): LEAD_S
    of data, plus the largest gap between two frames of the log (the chunks cannot wait for
    frames the bus never had; the loop's seam counted) and one sample. The frames running ahead
    of the chunks was the resident growth of a long replay (the run detector holding and
    searching their signals; up to 108 s of them in the queue)."""
    from torsion.workflow.live import LiveSession, LiveSettings, ManualClock
    from torsion.workflow.live.sources import LEAD_S, ReplaySource
    from torsion.workflow.live.stream import FramesItem, PulsesItem

    retained: list[int] = []
    lead = {"frames": -np.inf, "chunks": -np.inf, "largest": 0.0}

    class Probe(LiveSession):
        def _handle(self, item, final: bool = False) -> None:
            kind = {FramesItem: "frames", PulsesItem: "chunks"}.get(type(item))
            if kind is not None:
                lead[kind] = max(lead[kind], item.last_time_s)
                if np.isfinite(lead["frames"]) and np.isfinite(lead["chunks"]):
                    apart = abs(lead["frames"] - lead["chunks"])
                    lead["largest"] = max(lead["largest"], apart)
            super()._handle(item, final)

        def _complete(self, run, complete: bool = True) -> None:
            super()._complete(run, complete)
            gc.collect()
            if len(self.runs) == WARM:
                tracemalloc.start(1)
            elif tracemalloc.is_tracing():
                retained.append(tracemalloc.get_traced_memory()[0])

    settings = LiveSettings(sensors=sample_sensors(), name_prefix="loop", update_s=0.5)
    source = ReplaySource(WOT, rate=None, repeat=RUNS)
    session = Probe([source], settings, clock=ManualClock())
    try:
        summary = session.run()
    finally:
        tracemalloc.stop()
    assert len(summary["runs"]) == RUNS  # one run per loop of the log
    assert summary["dropped"] == {source.name: 0}
    # the design's bound, from the log itself: 2 s + 10 ms + 20 us for the sample log. Measured
    # 2.00-2.01 s, also with two busy processes beside it on 2 cores. Before: 2.1 s, 4.4 s with
    # two busy processes, 8.2 s once on a loaded CI clone (each side waited only while the other
    # did not); before any pacing: 50-108 s
    times = np.sort(source.log.can_frames["time_s"].to_numpy(dtype=float))
    seam = times[0] + source.duration_s - times[-1]  # from one loop's last frame to the next's
    frame_gap = max(float(np.diff(times).max()), seam)
    sample = max(1.0 / c.rate_hz for c in source.log.channels.values())
    assert lead["largest"] <= LEAD_S + frame_gap + sample + 1e-9, (lead, frame_gap)
    assert len(retained) == RUNS - WARM
    # least squares over the later runs: what stays per run, against a run's speeds kept
    # (5 channels x 10 s x 2048 Hz x 8 B = 0.8 MB) or its tracking result. The bytes in flight
    # at a run's end (the queue's items) vary by a few hundred kB from run to run
    per_run = np.polyfit(np.arange(len(retained)), retained, 1)[0]
    assert per_run < 4e5, retained
