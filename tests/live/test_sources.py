"""The live stream's sources: a python-can virtual bus, a real CAN log replayed through one,
the edge-timestamp source, the bounded queue's drop counts."""

from __future__ import annotations

import threading

import numpy as np
import pytest

from .conftest import SAMPLE, external_file


def _frames(n: int):
    """J1939 EEC1 frames (engine speed, SPN 190) at 100 Hz from t = 1 s, speed rising."""
    import can

    out = []
    for k in range(n):
        raw = int((800 + 2 * k) / 0.125)
        data = bytes([0xF0, 0x7D, 0x7D, raw & 0xFF, raw >> 8, 0x00, 0xF0, 0xFF])
        out.append(
            can.Message(
                timestamp=1.0 + 0.01 * k,
                arbitration_id=0x0CF00400,
                is_extended_id=True,
                dlc=8,
                data=data,
            )
        )
    return out


def test_virtual_bus_frames_reach_the_saved_log(tmp_path):
    import can
    from torsion.ingest.testlog import read_testlog

    from torsion.workflow.live import LiveSession, ManualClock
    from torsion.workflow.live.sources import CanSource

    channel = f"live-test-{id(tmp_path)}"
    clock = ManualClock()
    session = LiveSession(
        [CanSource(f"virtual:{channel}")], clock=clock, save=tmp_path / "bus.mcap"
    )
    result = {}
    worker = threading.Thread(target=lambda: result.update(session.run()))
    worker.start()
    sent = _frames(250)
    with can.Bus(interface="virtual", channel=channel, preserve_timestamps=True) as bus:
        while session.sources[0]._notifier is None:  # the session's bus is open
            threading.Event().wait(0.01)
        for message in sent:
            bus.send(message)
        listener = session.sources[0]._listener
        for _ in range(1000):
            if listener.received >= len(sent):
                break
            threading.Event().wait(0.01)
        clock.advance(1.0)  # the last, partial batch is now old enough to be flushed
        for _ in range(1000):
            if session.received.get(f"can:virtual:{channel}", 0) >= len(sent):
                break
            threading.Event().wait(0.01)
    session.stop()
    worker.join(30)
    assert not worker.is_alive()
    assert result["received"] == {f"can:virtual:{channel}": 250}
    assert result["dropped"] == {f"can:virtual:{channel}": 0}
    frames = read_testlog(tmp_path / "bus.mcap").can_frames
    assert len(frames) == 250
    assert np.array_equal(frames["time_s"].to_numpy(), [m.timestamp for m in sent])
    assert list(frames["data"]) == [bytes(m.data) for m in sent]
    assert set(frames["arbitration_id"]) == {0x0CF00400}


def test_real_can_log_frames_come_back_identical(tmp_path):
    """The SystemsCyber truck drive (19,957 real frames, candump) through MessageSync's code
    path onto a virtual bus at --rate max, saved as it arrived, read back frame for frame."""
    from torsion.ingest.readers import read
    from torsion.ingest.testlog import read_testlog

    from torsion.workflow.live import LiveSession, ManualClock
    from torsion.workflow.live.sources import ReplaySource

    path = external_file("systemscyber/truck_drive_normal.log")
    original = read(path).can_frames
    session = LiveSession(
        [ReplaySource(path, rate=None)], clock=ManualClock(), save=tmp_path / "truck.mcap"
    )
    summary = session.run()
    assert summary["dropped"] == {"replay:truck_drive_normal.log": 0}
    assert summary["frames_saved"] == len(original) == 19957
    back = read_testlog(tmp_path / "truck.mcap").can_frames
    for column in ("time_s", "arbitration_id", "is_extended", "dlc", "channel"):
        assert np.array_equal(back[column].to_numpy(), original[column].to_numpy()), column
    assert list(back["data"]) == list(original["data"])
    # the runs found as the frames arrived are those `torsion ingest` finds in the saved log
    # (from the CAN engine speed; order 3 cannot be tracked at its 100 Hz: said, not hidden)
    import pandas as pd
    from torsion.ingest.manifest import manifest_from_files
    from torsion.ingest.pipeline import ingest_batch

    ingest_batch(manifest_from_files([tmp_path / "truck.mcap"]), tmp_path / "ingested")
    offline = pd.read_csv(tmp_path / "ingested" / "runs.csv")
    offline = offline[offline["kind"] == "run_up"]
    live = summary["runs"]
    assert len(live) == len(offline) == 3
    for run, (_, row) in zip(live, offline.iterrows(), strict=True):
        assert run["start_s"] == pytest.approx(row["start_s"], abs=1e-6)
        assert run["end_s"] == pytest.approx(row["end_s"], abs=1e-6)
        assert run["gear"] == row["gear"]
        assert run["channels"] == {} and "not tracked" in run["warnings"][0]


def test_edge_source_replay_gives_every_edge_once():
    """The edge-timestamp interface on a counter-card log (g10_full_pot): chunks in time order,
    every edge once, none outside its chunk."""
    from torsion.ingest.testlog import read_testlog

    from torsion.workflow.live.sources import ReplayEdgeSource

    log = read_testlog(SAMPLE / "logs" / "g10_full_pot.mcap")
    end = max(e.edge_times_s[-1] for e in log.edges.values())
    source = ReplayEdgeSource(log, chunk_s=0.1, start_s=0.0, duration_s=end + 1e-9)
    assert source.channels()["flywheel"]["teeth"] == 132
    got: dict[str, list] = {}
    for index, name, times in source.chunks():
        assert np.all((times >= 0.1 * index - 1e-12) & (times < 0.1 * (index + 1) + 1e-12))
        got.setdefault(name, []).append(times)
    for name, edge in log.edges.items():
        assert np.array_equal(np.concatenate(got[name]), edge.edge_times_s), name


def test_full_queue_drops_are_counted_per_source():
    from torsion.workflow.live.stream import EdgesItem, LiveQueue

    queue = LiveQueue(maxsize=2)
    put = [queue.put(EdgesItem("card", "flywheel", np.arange(10.0), 0.0)) for _ in range(5)]
    assert put == [True, True, False, False, False]
    assert queue.dropped == {"card": 3} and queue.dropped_records == {"card": 30}


def test_rate_words():
    from torsion.workflow.live.sources import parse_rate

    assert (parse_rate("1"), parse_rate("10"), parse_rate("max")) == (1.0, 10.0, None)
    with pytest.raises(ValueError, match="--rate '2'"):
        parse_rate("2")
