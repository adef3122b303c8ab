"""MCAP test-log round trip, sampled formats, runs of the real truck drive, the batch command."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from torsion.ingest.testlog import iter_channel_chunks, read_testlog, write_testlog
from torsion.ingest.types import EdgeChannel, SampledChannel, TestLog

from torsion import ingest

from .conftest import EXTERNAL


def _testlog(frames=None):
    rng = np.random.default_rng(5)
    return TestLog(
        source="simulated",
        channels={
            "flywheel": SampledChannel(
                "flywheel",
                "V",
                0.125,
                51200.0,
                rng.standard_normal(200_000).astype(np.float32),
                {"location": "flywheel", "teeth": 120},
            ),
            "rear_axle": SampledChannel(
                "rear_axle", "rpm", -0.5, 1000.0, np.arange(10, dtype=np.float32)
            ),
        },
        edges={
            "gearbox_output": EdgeChannel(
                "gearbox_output", np.cumsum(rng.random(5000)), {"teeth": 40}
            )
        },
        can_frames=frames,
        metadata={"vehicle": "6x4 truck", "gear": 3, "load": "full", "throttle": "wot"},
    )


def test_round_trip_is_exact(tmp_path, truck_log):
    frames = ingest.read(truck_log).can_frames
    log = _testlog(frames)
    path = write_testlog(tmp_path / "test.mcap", log)
    back = read_testlog(path)
    assert back.warnings == []
    assert back.metadata == log.metadata
    for name, channel in log.channels.items():
        other = back.channels[name]
        assert np.array_equal(other.data, channel.data) and other.data.dtype == np.float32
        assert (other.unit, other.start_s, other.rate_hz, other.meta) == (
            channel.unit,
            channel.start_s,
            channel.rate_hz,
            channel.meta,
        )
    assert np.array_equal(
        back.edges["gearbox_output"].edge_times_s, log.edges["gearbox_output"].edge_times_s
    )
    assert back.edges["gearbox_output"].meta == {"teeth": 40}
    pd.testing.assert_frame_equal(back.can_frames, frames)
    # no temporary file is left beside the output
    assert [p.name for p in tmp_path.iterdir()] == ["test.mcap"]
    # streaming gives the same samples chunk by chunk
    streamed = np.concatenate([c.data for c in iter_channel_chunks(path, "flywheel")])
    assert np.array_equal(streamed, log.channels["flywheel"].data)


def test_mcap_readable_by_the_mcap_library(tmp_path):
    from mcap.reader import make_reader

    path = write_testlog(tmp_path / "t.mcap", _testlog())
    with open(path, "rb") as handle:
        reader = make_reader(handle)
        topics = {channel.topic for channel in reader.get_summary().channels.values()}
        schemas = {schema.name for schema in reader.get_summary().schemas.values()}
        names = [record.name for record in reader.iter_metadata()]
    assert topics == {"/channels/flywheel", "/channels/rear_axle", "/edges/gearbox_output"}
    assert {"torsion.SampledChunkRaw", "torsion.EdgeChunkRaw"} <= schemas  # format version 2
    assert names.count("torsion.sensor") == 3 and "torsion.test" in names


def test_sampled_csv_and_numpy(tmp_path):
    from torsion.ingest.sampled import write_sampled_csv

    t = np.arange(2000) / 2000.0
    write_sampled_csv(
        tmp_path / "s.csv", t, {"flywheel [V]": np.sin(t), "rear_axle [rpm]": 800 + t}
    )
    log = ingest.read(tmp_path / "s.csv")
    assert log.channels["flywheel"].unit == "V" and log.channels["rear_axle"].unit == "rpm"
    assert log.channels["flywheel"].rate_hz == 2000.0
    np.testing.assert_allclose(log.channels["rear_axle"].data, 800 + t, rtol=1e-7)
    np.savez(
        tmp_path / "a.npz",
        rate_hz=2000.0,
        flywheel=np.sin(t),
        unit_flywheel="V",
        teeth_flywheel=60,
        edges_gearbox_input=np.arange(5.0),
    )
    log = ingest.read(tmp_path / "a.npz")
    assert log.channels["flywheel"].meta == {"teeth": 60}
    assert log.edges["gearbox_input"].edge_times_s.tolist() == [0, 1, 2, 3, 4]
    np.save(tmp_path / "edges.npy", np.arange(4.0))
    assert list(ingest.read(tmp_path / "edges.npy").edges) == ["edges"]


def test_sampled_csv_malformed_line(tmp_path):
    path = tmp_path / "bad.csv"
    path.write_text("time [s],flywheel [rpm]\n0,1\n0.001,x\n0.002,3\n0.003,4\n")
    log = ingest.read(path)
    assert any("1 malformed lines skipped, first at line 3" in w for w in log.warnings)
    with pytest.raises(ValueError, match="line 3"):
        ingest.read(path, strict=True)


def test_truck_drive_runs(truck_signals):
    from torsion.ingest.runs import find_runs, runs_table

    _, signals = truck_signals
    table = runs_table(find_runs(signals, file="drive"))
    assert table["gear"].tolist() == [2, 3, 4]
    # no run spans a shift (ETC2 gear changes at 5.890849 s and 10.190923 s)
    for shift in (5.890849, 10.190923):
        assert not ((table.start_s < shift) & (table.end_s > shift)).any()
    assert (table.end_rpm > table.start_rpm + 100).all()
    # the pedal of this drive stays between 14.4 and 54 %: part throttle
    assert (table.throttle == "pot").all()
    assert table.pedal_mean_pct.between(14.4, 54.0).all()


def test_batch_survives_a_bad_file_and_writes_everything(tmp_path, truck_log, idle_mf4):
    from torsion.cli.main import main

    broken = tmp_path / "inputs" / "broken.MF4"
    broken.parent.mkdir()
    data = bytearray(idle_mf4.read_bytes())
    data[1_000_000:1_000_200] = bytes(200)
    broken.write_bytes(bytes(data))
    out = tmp_path / "out"
    code = main(
        ["ingest", str(truck_log), str(broken), str(idle_mf4), "--out", str(out), "--quiet"]
    )
    assert code == 1  # a failure is listed
    summary = json.loads((out / "summary.json").read_text())
    assert [f["file"] for f in summary["failures"]] == [str(broken)]
    assert len(summary["files"]) == 2
    drive = summary["files"][0]
    assert [(s["from_gear"], s["to_gear"]) for s in drive["gear_shifts"]] == [(2, 3), (3, 4)]
    assert drive["ranges"]["engine_speed [rpm]"] == [1147.25, 1786.125]
    signals = pd.read_parquet(out / "signals.parquet")
    assert list(signals.columns[:8]) == [
        "time_s",
        "pgn",
        "spn",
        "signal",
        "role",
        "value",
        "unit",
        "source_address",
    ]
    idle = signals[(signals.file == str(idle_mf4)) & (signals.role == "engine_speed")]
    assert idle.value.median() == pytest.approx(650.0, abs=0.5)
    runs = pd.read_csv(out / "runs.csv")
    assert list(runs.columns) == [
        "run",
        "file",
        "start_s",
        "end_s",
        "gear",
        "load",
        "throttle",
        "start_rpm",
        "end_rpm",
        "pedal_mean_pct",
        "kind",
        "ramp_s",
        "onset_s",
        "onset_rpm",
        "pedal_held_pct",
    ]
    first = pd.read_csv(out / "runs" / f"{runs.run[0]}.csv")
    assert list(first.columns) == ["time [s]", "engine_speed [rpm]"]
    assert first["time [s]"].iloc[0] == pytest.approx(runs.start_s[0])
    assert first["engine_speed [rpm]"].iloc[0] == pytest.approx(runs.start_rpm[0])
    # nothing written beside the inputs
    assert sorted(p.name for p in broken.parent.iterdir()) == ["broken.MF4"]


def test_manifest_with_sensors_and_overrides(tmp_path, truck_log):
    from torsion.cli.main import main

    manifest = tmp_path / "campaign.toml"
    manifest.write_text(
        f"""
[campaign]
name = "drive"
load = "full"

[[sensors]]
channel = "flywheel"
teeth = 120

[[files]]
path = "{truck_log}"

[[runs]]
run = "truck_drive_normal_r02"
gear = 7
throttle = "wot"
"""
    )
    out = tmp_path / "out"
    assert main(["ingest", str(manifest), "--out", str(out), "--quiet"]) == 0
    runs = pd.read_csv(out / "runs.csv").set_index("run")
    assert runs.loc["truck_drive_normal_r02", "gear"] == 7
    assert runs.loc["truck_drive_normal_r02", "throttle"] == "wot"
    assert runs.loc["truck_drive_normal_r01", "gear"] == 2
    assert (runs["load"] == "full").all()


def test_refuses_to_write_beside_inputs(tmp_path):
    from torsion.cli.main import main

    log = tmp_path / "x.log"
    log.write_text((EXTERNAL / "pretty_j1939/candump.log").read_text() if EXTERNAL.exists() else "")
    assert main(["ingest", str(log), "--out", str(tmp_path), "--quiet"]) == 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.log"]


def test_bad_manifest_names_the_key(tmp_path):
    from torsion.ingest.errors import ManifestError
    from torsion.ingest.manifest import load_manifest

    path = tmp_path / "m.toml"
    path.write_text('[[files]]\npath = "a.log"\nthrottle = "half"\n')
    with pytest.raises(ManifestError, match=r"files\[1\]: throttle"):
        load_manifest(path)


def test_pulse_channel_in_a_test_log_becomes_run_speeds(tmp_path):
    """A simulated MCAP test log: a 60-tooth flywheel pickup through a run-up, no CAN."""
    from torsion.ingest.manifest import manifest_from_files
    from torsion.ingest.pipeline import ingest_batch

    rate = 51200.0
    t = np.arange(int(rate * 4)) / rate
    # speed 900 + 300 t rpm: 900 -> 2100 rpm in 4 s
    angle = 2 * np.pi / 60 * (900.0 * t + 150.0 * t**2)
    signal = np.sin(60 * angle).astype(np.float32)
    log = TestLog(
        "sim",
        channels={
            "flywheel": SampledChannel(
                "flywheel", "V", 0.0, rate, signal, {"location": "flywheel", "teeth": 60}
            )
        },
    )
    source = tmp_path / "in" / "sim.mcap"
    write_testlog(source, log)
    summary = ingest_batch(manifest_from_files([source]), tmp_path / "out", progress=False)
    assert summary["failures"] == [] and summary["runs"] == 1
    run = pd.read_csv(tmp_path / "out" / "runs" / "sim_r01.csv")
    truth = 900.0 + 300.0 * run["time [s]"]
    np.testing.assert_allclose(run["flywheel [rpm]"], truth, rtol=1e-3)
