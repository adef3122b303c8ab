"""A replay of the sample campaign's 10th-gear full-load WOT log at --rate max (the live code
path: CAN frames through MessageSync onto a virtual bus, the pickup voltages in timed chunks),
against offline ingest + tracking of the same data, and the MCAP it wrote as it went."""

from __future__ import annotations

import numpy as np
import pytest

from .conftest import SAMPLE, WOT


def _offline(saved, tmp_path):
    """`torsion ingest` with the sample manifest, then `torsion track`'s tracking of its run."""
    from torsion.ingest.folder import read_speed_csv
    from torsion.ingest.manifest import load_manifest
    from torsion.ingest.pipeline import ingest_batch
    from torsion.ingest.tracking.track import track_run

    text = (SAMPLE / "manifest.toml").read_text().split("[[files]]")[0]
    text += f'[[files]]\npath = "{saved}"\nload = "full"\ngear = 10\nthrottle = "wot"\n'
    manifest_path = tmp_path / "manifest.toml"
    manifest_path.write_text(text)
    out = tmp_path / "ingested"
    ingest_batch(load_manifest(manifest_path), out)
    runs = sorted((out / "runs").glob("*.csv"))
    return [read_speed_csv(path) for path in runs], [track_run(read_speed_csv(p)) for p in runs]


@pytest.fixture(scope="module")
def offline(wot_replay, tmp_path_factory):
    return _offline(wot_replay[1], tmp_path_factory.mktemp("offline"))


def test_saved_log_holds_every_frame_and_sample(wot_replay):
    from torsion.ingest.testlog import read_testlog

    summary, saved = wot_replay
    original, written = read_testlog(WOT), read_testlog(saved)
    assert written.warnings == []
    assert summary["dropped"] == {"replay:g10_full_wot.mcap": 0}
    assert summary["frames_saved"] == len(original.can_frames) == 1581
    assert written.can_frames.equals(original.can_frames)
    assert set(written.channels) == set(original.channels)
    for name, channel in original.channels.items():
        assert np.array_equal(written.channels[name].data, channel.data), name
        assert written.channels[name].meta["teeth"] == channel.meta["teeth"]
    assert written.metadata["gear"] == 10


def test_resonance_equals_offline_tracking(wot_replay, offline):
    summary, _ = wot_replay
    runs, tracked = offline
    assert len(summary["runs"]) == len(runs) == 1
    live, truth = summary["runs"][0], tracked[0]
    assert (live["gear"], live["throttle"]) == (10, "wot")  # from ETC2 and the pedal (SPN 91)
    assert live["start_s"] == pytest.approx(runs[0].start_s, abs=1e-9)
    assert live["end_s"] == pytest.approx(runs[0].time_s[-1], abs=1e-9)
    assert set(live["channels"]) == set(truth.channels)
    for name, channel in truth.channels.items():
        r = channel.orders[3.0].resonance
        got = live["channels"][name]["3"]
        assert got["critical_rpm"] == pytest.approx(r.critical_rpm, rel=5e-3), name
        assert got["frequency_hz"] == pytest.approx(r.frequency_hz, rel=5e-3), name
        assert got["peak_amplitude_rpm"] == pytest.approx(r.peak_amplitude_rpm, rel=5e-3), name


def test_live_columns_and_spacing_reported(wot_replay):
    summary, _ = wot_replay
    # one column per 25 rpm increment from about 650 to 1940 rpm (the reference's run-up)
    assert 45 <= summary["order_columns"] <= 60
    spacing = summary["tooth_spacing"]["flywheel"]
    assert spacing["revolutions"] == 40 and len(spacing["spacing"]) == 132
    assert spacing["learned_from_s"][1] < 4.0  # frozen after the first 40 revolutions
    assert np.mean(spacing["spacing"]) == pytest.approx(1.0, abs=1e-9)
