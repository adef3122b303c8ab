"""Pickups and trigger wheels as they are fitted on trucks (issue 24): one sensor schema,
missing-tooth gaps found under torsional vibration, channel diagnostics, one channel per place,
documented gaps, channels dropped and renamed, runs that keep their resonance band."""

from __future__ import annotations

import json
import math
from itertools import pairwise
from pathlib import Path

import numpy as np
import pytest
from torsion.ingest.diagnostics import ChannelDiagnostics, RunSensors
from torsion.ingest.edges import detect_edges
from torsion.ingest.manifest import load_manifest
from torsion.ingest.speed import edges_to_speed
from torsion.ingest.wheel_gaps import find_wheel_gaps

from tests.ingest.can_signals import can_only_run_up
from torsion.sensors import SensorError, load_sensors

SENSORS_TOML = """
[[sensors]]
channel = "crank"
location = "flywheel"
teeth = 60
missing = 2
pitch_error_deg = 0.05
noise_v = 0.05
dropouts_s = [1.5]
seed = 7

[[sensors]]
channel = "gearbox_input"
teeth = 36
missing = 1
"""


def test_one_sensor_schema_for_the_manifest_and_the_simulation(tmp_path):
    sensors_file = tmp_path / "sensors.toml"
    sensors_file.write_text(SENSORS_TOML, encoding="utf-8")
    manifest = tmp_path / "campaign.toml"
    manifest.write_text(SENSORS_TOML + '\n[[files]]\npath = "a.mcap"\n', encoding="utf-8")
    simulated = load_sensors(sensors_file)
    measured = load_manifest(manifest)
    assert measured.sensor_specs == simulated  # the same tables read the same way
    crank = simulated["crank"]
    assert (crank.location, crank.teeth, crank.missing, crank.wheel) == ("flywheel", 60, 2, "60-2")
    assert crank.dropouts_s == (1.5,) and crank.pitch_error_deg == 0.05
    # the ingest side sees its keys as the channel's sensor metadata
    assert measured.sensors["crank"] == {"location": "flywheel", "teeth": 60, "missing": 2}


@pytest.mark.parametrize(
    "line, words",
    [
        ("teeth = 36\nmissing = 35", "missing must be"),
        ("teeth = 36\nnoise = 0.1", "unknown key 'noise'; did you mean 'noise_v'"),
        ("teeth = 36\npitch_error_deg = -1", "pitch_error_deg must be a number >= 0"),
        ("teeth = 0", "teeth must be a positive integer"),
    ],
)
def test_a_bad_sensor_table_names_the_file_table_and_key(tmp_path, line, words):
    path = tmp_path / "sensors.toml"
    path.write_text(f'[[sensors]]\nchannel = "x"\n{line}\n', encoding="utf-8")
    with pytest.raises(SensorError, match=r"sensors\.toml: sensors\[1\]") as caught:
        load_sensors(path)
    assert words in str(caught.value)


def _wheel_edges(teeth, missing, swing=0.2, jitter_s=2e-6, seconds=10.0, seed=1):
    """Edge times of a ``teeth``-``missing`` wheel on a shaft running up 700 -> 1900 rpm with a
    3rd-order vibration whose speed swing peaks at ``swing`` of the mean speed at 1000 rpm (a
    resonance passage), plus white timing jitter. Truth: the closed-form angle, each edge at a
    tooth position 2π k / teeth with k mod teeth < teeth - missing."""
    rate = 200_000.0
    t = np.arange(int(seconds * rate)) / rate
    mean = 2 * np.pi / 60 * (700.0 + 120.0 * t)  # rad/s
    base = 2 * np.pi / 60 * (700.0 * t + 60.0 * t**2)
    rpm = mean * 60 / (2 * np.pi)
    relative = swing / np.sqrt(1 + ((rpm - 1000.0) / 60.0) ** 2)
    angle = base + relative / 3.0 * np.sin(3.0 * base)  # speed ≈ mean (1 + relative cos 3θ)
    k = np.arange(1, int(angle[-1] / (2 * np.pi / teeth)))
    k = k[k % teeth < teeth - missing]
    times = np.interp(k * 2 * np.pi / teeth, angle, t)
    times += np.random.default_rng(seed).normal(0.0, jitter_s, len(times))
    return times, k, angle[-1] / (2 * np.pi)


@pytest.mark.parametrize("teeth, missing", [(60, 2), (36, 1), (36, 2)])
def test_the_gap_is_found_on_every_revolution_through_a_resonance(teeth, missing):
    times, k, revolutions = _wheel_edges(teeth, missing)
    gaps = find_wheel_gaps(times, teeth, missing)
    # truth: a gap follows every edge whose tooth is the last before the missing ones
    truth = np.flatnonzero(k % teeth == teeth - missing - 1)
    truth = truth[truth < len(times) - 1]
    assert gaps.found == truth.tolist()
    assert gaps.expected == len(truth) and not gaps.missed
    result = edges_to_speed(times, teeth, missing=missing, out_rate_hz=2048)
    assert not result.dropouts_s.size  # no gap taken for a dropout
    assert result.diagnostics.gap_found_fraction == 1.0
    assert result.diagnostics.gaps_expected == pytest.approx(revolutions, abs=1.5)


def test_a_record_of_two_revolutions_still_locks_on_its_gaps():
    times, k, _ = _wheel_edges(36, 1, swing=0.05, seconds=0.25)  # 2.9 revolutions
    truth = np.flatnonzero(k % 36 == 34)
    truth = truth[truth < len(times) - 1]
    assert len(truth) == 2
    assert find_wheel_gaps(times, 36, 1).found == truth.tolist()


def test_a_missed_gap_flags_its_revolution_and_is_not_a_dropout():
    teeth, missing = 36, 1
    times, k, _ = _wheel_edges(teeth, missing, swing=0.1)
    gap_edges = np.flatnonzero(k % teeth == teeth - missing - 1)
    gap_edges = gap_edges[gap_edges < len(times) - 1]  # truth: the gaps, each with its interval
    hidden = gap_edges[len(gap_edges) // 2]
    # a noise pulse in the middle of one gap: two intervals of one pitch, no gap there
    extra = 0.5 * (times[hidden] + times[hidden + 1])
    edges = np.sort(np.append(times, extra))
    result = edges_to_speed(edges, teeth, missing=missing, out_rate_hz=2048)
    d = result.diagnostics
    assert d.gaps_found == len(gap_edges) - 1 and d.gaps_expected == len(gap_edges)
    missed = [s for s in d.spans if s.kind == "gap_not_found"]
    assert len(missed) == 1 and missed[0].start_s <= extra <= missed[0].end_s
    assert not result.dropouts_s.size  # not bridged as a dropout
    inside = (result.time_s >= missed[0].start_s) & (result.time_s <= missed[0].end_s)
    assert inside.any() and np.isnan(result.speed_rpm[inside]).any()
    assert np.isfinite(result.speed_rpm[~inside][100:-100]).all()  # a speed outside the span
    assert d.trust == pytest.approx(
        (1 - d.lost_s / (d.end_s - d.start_s)) * (len(gap_edges) - 1) / len(gap_edges)
    )
    assert any("gap was found on" in w for w in result.warnings)
    saved = ChannelDiagnostics.from_dict(json.loads(json.dumps(d.to_dict())))
    assert saved.spans == d.spans and saved.trust == pytest.approx(d.trust, abs=1e-12)


def test_channel_diagnostics_of_a_run_stretch_count_its_gaps_and_document_its_edges():
    times, _, _ = _wheel_edges(60, 2, swing=0.05)
    d = edges_to_speed(times, 60, missing=2, out_rate_hz=2048).diagnostics
    d.channel = "flywheel"
    stretch = d.within(d.start_s - 0.5, 4.0)  # a run that starts before the first edge
    marks = d.gap_times_s
    assert stretch.gaps_found == np.count_nonzero(marks <= 4.0)
    assert stretch.spans[0].kind == "signal_lost"
    assert (stretch.spans[0].start_s, stretch.spans[0].end_s) == (d.start_s - 0.5, d.start_s)
    assert stretch.trust == pytest.approx(1 - 0.5 / (4.0 - d.start_s + 0.5))
    assert "flywheel: the 60-2 wheel's gap was found on 100.0% of" in stretch.sentence()


@pytest.fixture(scope="module")
def pulses_log(tmp_path_factory):
    """A `torsion simulate --pulses` log (3 s, 10th gear, WOT) with a 60-2 flywheel and a
    36-1 gearbox-input wheel, 5x the sample data's pitch error and noise (a sensors file), and
    the truck's other wheels: a pickup and a `*_speed` channel for every place."""
    from torsion.cli.main import main

    folder = tmp_path_factory.mktemp("pulses")
    sensors = folder / "sensors.toml"
    sensors.write_text(
        "\n".join(
            f'[[sensors]]\nchannel = "{p}"\nteeth = {n}\nmissing = {m}\n'
            f"pitch_error_deg = {e}\nnoise_v = {v}\nseed = {i}\n"
            for i, (p, n, m, e, v) in enumerate(
                [
                    ("flywheel", 60, 2, 0.05, 0.05),
                    ("gearbox_input", 36, 1, 0.05, 0.05),
                    ("gearbox_output", 128, 0, 0.0, 0.0),
                    ("middle_axle", 128, 0, 0.0, 0.0),
                    ("rear_axle", 128, 0, 0.0, 0.0),
                ]
            )
        ),
        encoding="utf-8",
    )
    log = folder / "sim.mcap"
    args = ["simulate", "--gear", "10", "--throttle", "wot", "--load", "full"]
    args += ["--end-time", "3", "--pulses", "--sensors", str(sensors), "--out", str(log)]
    assert main(args) == 0
    return log


def test_simulated_pulses_carry_the_sensors_wheels(pulses_log):
    from torsion.ingest.testlog import read_testlog

    log = read_testlog(pulses_log)
    meta = log.channels["flywheel"].meta
    assert (meta["teeth"], meta["missing"], meta["simulated_noise_v"]) == (60, 2, 0.05)
    assert log.channels["gearbox_input"].meta["missing"] == 1
    pickups = {p for p, c in log.channels.items() if c.unit == "V"}
    assert pickups == {"flywheel", "gearbox_input", "gearbox_output", "middle_axle", "rear_axle"}
    assert {f"{p}_speed" for p in pickups} <= set(log.channels)  # each place measured twice


def _ingest(log: Path, out: Path, manifest_text: str | None = None):
    from torsion.ingest.manifest import load_manifest, manifest_from_files
    from torsion.ingest.pipeline import ingest_batch

    if manifest_text is None:
        manifest = manifest_from_files([log])
    else:
        path = out.parent / f"{out.name}.toml"
        path.write_text(manifest_text.replace("LOG", str(log)), encoding="utf-8")
        manifest = load_manifest(path)
    return ingest_batch(manifest, out, progress=False)


def test_a_simulated_pulses_log_tracks_five_places_with_trusted_wheels(pulses_log, tmp_path):
    from torsion.ingest.tracking import track_run
    from torsion.ingest.tracking.io import load_run

    summary = _ingest(pulses_log, tmp_path / "out")
    entry = summary["files"][0]
    places = entry["places"]
    assert sorted(places) == sorted(
        ["flywheel", "gearbox_input", "gearbox_output", "middle_axle", "rear_axle"]
    )
    for place, choice in places.items():  # the pickup, with the logged speed as alternate
        assert choice["channel"] == place and choice["alternates"] == [f"{place}_speed"]
    flywheel = entry["sensor_diagnostics"]["flywheel"]
    assert flywheel["wheel"] == "60-2" and flywheel["gap_found_fraction"] >= 0.999
    assert entry["sensor_diagnostics"]["gearbox_input"]["gap_found_fraction"] >= 0.999
    run_csv = tmp_path / "out" / "runs" / f"{entry['runs'][0]}.csv"
    run = load_run(run_csv)
    assert sorted(run.speeds_rpm) == sorted(places)
    tracked = track_run(run, orders=(3,), maps=False, method="vkf")
    assert len(tracked.channels) == 5
    sidecar = RunSensors.load(run_csv.with_name(f"{run_csv.stem}.sensors.json"))
    assert sidecar.teeth["gearbox_input"] == 36
    assert sidecar.diagnostics["gearbox_input"].trust >= 0.999 and not sidecar.weak()
    assert sidecar.places["flywheel"]["alternates"] == ["flywheel_speed"]


def test_the_manifest_chooses_drops_and_renames_channels_of_an_mcap_log(pulses_log, tmp_path):
    text = """
[[sensors]]
channel = "flywheel"
alternate = true

[[files]]
path = "LOG"
drop = ["middle_axle", "middle_axle_speed"]
rename = { rear_axle = "rear_axle_pickup", rear_axle_speed = "rear_axle" }
"""
    summary = _ingest(pulses_log, tmp_path / "out", text)
    entry = summary["files"][0]
    assert "middle_axle" not in entry["places"] and "middle_axle" not in entry["channels"]
    assert "rear_axle_pickup" in entry["channels"]
    assert entry["places"]["flywheel"]["channel"] == "flywheel_speed"  # the manifest's choice
    assert "manifest" in entry["places"]["flywheel"]["rule"]
    # the renamed pickup still measures the rear axle (its sensor location): one of two
    assert sorted(
        [entry["places"]["rear_axle"]["channel"], *entry["places"]["rear_axle"]["alternates"]]
    ) == ["rear_axle", "rear_axle_pickup"]
    assert any("read as 'rear_axle_pickup'" in w for w in entry["warnings"])


def test_a_measured_tooth_spacing_in_the_manifest_removes_the_wheels_pitch_error(
    pulses_log, tmp_path
):
    """The 60-2 flywheel's pitches as a dividing head measures them (a file the manifest names):
    the ingested speed comes closer to the simulation's own speed (the log's `flywheel_speed`)
    than with the run's estimate, which keeps the pitch error at the engine orders (compared
    below 100 Hz, the low shaft orders, where the pickup's noise is small)."""
    from scipy.signal import butter, sosfiltfilt
    from torsion.ingest.testlog import read_testlog
    from torsion.ingest.tracking.io import load_run
    from torsion.model.sensors import SensorPickup

    from torsion.sensors import Sensor

    wheel = Sensor("flywheel", "flywheel", teeth=60, missing=2, pitch_error_deg=0.05, seed=0)
    pitches = SensorPickup(wheel).tooth_spacing() * 6.0  # degrees, from the first tooth
    (tmp_path / "flywheel.txt").write_text("\n".join(f"{p:.6f}" for p in pitches))
    text = '[[sensors]]\nchannel = "flywheel"\ntooth_spacing = "flywheel.txt"\n'
    text += '[[files]]\npath = "LOG"\n'
    log = read_testlog(pulses_log).channels["flywheel_speed"]
    true_t = log.start_s + np.arange(len(log.data)) / log.rate_hz
    errors = []
    for name, manifest in (("own", None), ("measured", text)):
        summary = _ingest(pulses_log, tmp_path / name, manifest)
        run = load_run(tmp_path / name / "runs" / f"{summary['files'][0]['runs'][0]}.csv")
        t = run.time_s
        inner = (t > t[0] + 0.2) & (t < t[-1] - 0.2)
        diff = run.speeds_rpm["flywheel"] - np.interp(t, true_t, log.data)
        low = sosfiltfilt(butter(4, 100.0, fs=run.rate_hz, output="sos"), diff)[inner]
        errors.append(float(np.sqrt(np.mean((low - low.mean()) ** 2))))
    own, measured = errors
    assert measured < 0.6 * own, (own, measured)


def test_a_span_without_signal_is_a_documented_gap(tmp_path):
    """A noisy 128-tooth shaft that loses its pulses for 0.2 s: the run's NaN rows lie in the
    sidecar's documented spans, and a warning says so."""
    from torsion.ingest.testlog import write_testlog
    from torsion.ingest.types import EdgeChannel, SampledChannel, TestLog

    rate = 4096.0
    t = np.arange(int(8 * rate)) / rate
    rpm = np.interp(t, [0, 1, 7, 8], [650, 650, 1900, 1900])
    angle = 2 * np.pi * np.cumsum(rpm / 60) / rate
    k = np.arange(1, int(angle[-1] / (2 * np.pi / 128)))
    edges = np.interp(k * 2 * np.pi / 128, angle, t)
    lost = (edges > 3.0) & (edges < 3.2)
    channels = {
        "flywheel_speed": SampledChannel(
            "flywheel_speed", "rpm", 0.0, rate, rpm.astype(np.float32), {"location": "flywheel"}
        ),
        "throttle": SampledChannel(
            "throttle", "%", 0.0, rate, np.where(t > 0.8, 100.0, 0.0).astype(np.float32), {}
        ),
    }
    log_edges = {"rear_axle": EdgeChannel("rear_axle", edges[~lost], {"teeth": 128})}
    path = tmp_path / "slow.mcap"
    write_testlog(path, TestLog(source=str(path), channels=channels, edges=log_edges))
    summary = _ingest(path, tmp_path / "out")
    entry = summary["files"][0]
    assert any("rear_axle" in w and "signal loss" in w for w in entry["warnings"])
    import pandas as pd

    run = entry["runs"][0]
    table = pd.read_csv(tmp_path / "out" / "runs" / f"{run}.csv", comment="#")
    sidecar = RunSensors.load(tmp_path / "out" / "runs" / f"{run}.sensors.json")
    spans = [s for s in sidecar.diagnostics["rear_axle"].spans if s.kind == "signal_lost"]
    nan = table["rear_axle [rpm]"].isna().to_numpy()
    assert nan.any()
    times = table["time [s]"].to_numpy()[nan]
    step = 1.0 / 4096  # one sample of the campaign's speed rate (the run grid's)
    assert all(any(s.start_s - step <= x <= s.end_s + step for s in spans) for x in times)
    assert any(s.start_s <= 3.0 + 0.01 and s.end_s >= 3.2 - 0.01 for s in spans)


def test_a_can_only_run_up_keeps_its_resonance_band():
    """J1939 only: engine speed at 100 Hz, output speed at 10 Hz whose samples alias the
    3rd-order resonance's vibration at 820 rpm into a slow swing of the speed ratio."""
    from torsion.ingest.runs import find_runs

    table = can_only_run_up(output_swing=0.15)
    runs = find_runs(table, {})
    assert len(runs) == 1
    run = runs[0]
    assert run.metadata["start_rpm"] < 760 and run.metadata["end_rpm"] > 1850


def test_a_real_dip_of_the_can_speed_still_splits_runs():
    """The fix bridges short swings only: a pedal lift that drops the engine 300 rpm for 4 s
    still ends the first run (the second run-up is a run of its own)."""
    import pandas as pd
    from torsion.ingest.runs import find_runs

    t = np.arange(0.0, 20.0, 0.01)
    rpm = np.interp(t, [0, 1, 7, 8, 11, 19, 20], [650, 650, 1500, 1200, 1200, 1950, 1950])
    pedal = np.where((t > 0.8) & ((t < 7.0) | (t > 10.8)), 100.0, 0.0)
    table = pd.concat(
        [
            pd.DataFrame({"time_s": t, "spn": 190, "value": rpm, "source_address": 0}),
            pd.DataFrame({"time_s": t[::5], "spn": 91, "value": pedal[::5], "source_address": 0}),
        ],
        ignore_index=True,
    ).sort_values("time_s", kind="stable")
    assert len(find_runs(table, {})) == 2
    assert math.isfinite(find_runs(table, {})[1].metadata["start_rpm"])


def test_a_streamed_pickup_with_errors_equals_the_whole_record():
    """`simulate --pulses` streams: the sensors' pitch error, noise and dropouts must not
    depend on the chunking (the noise of a sample depends on its index only)."""
    from torsion.model.sensors import SensorPickup

    from torsion.sensors import Sensor
    from torsion.workflow.virtual_test import _PulseStream

    sensor = Sensor(
        channel="crank", location="flywheel", teeth=60, missing=2, pitch_error_deg=0.05,
        noise_v=0.05, dropouts_s=(1.0,), seed=3,
    )  # fmt: skip
    rate = 51200.0
    t = np.arange(int(2.5 * rate)) / rate
    angle = 2 * np.pi * (10.0 * t + 2.0 * t * t)
    whole = SensorPickup(sensor).signal(angle, rate)
    stream = _PulseStream(rate, sensor)
    cuts = (0, 1, 2, 1000, 70_000, 100_000, len(angle) - 1)
    pieces = [stream.feed(angle[a:b]) for a, b in pairwise(cuts)]
    pieces.append(stream.feed(angle[cuts[-1] :], final=True))
    assert np.array_equal(np.concatenate(pieces), whole)
    # the dropout: one pulse fewer than the same pickup without it (same noise), near 1.0 s
    from dataclasses import replace

    clean = SensorPickup(replace(sensor, dropouts_s=())).signal(angle, rate)
    edges = detect_edges(whole.astype(np.float32), rate)
    all_edges = detect_edges(clean.astype(np.float32), rate)
    assert len(all_edges) - len(edges) == 1
    lost = np.setdiff1d(np.round(all_edges, 7), np.round(edges, 7))  # (and the next re-timed)
    assert 1.0 < lost[0] < 1.0 + 1.0 / (60 * 14.0) and (lost < 1.01).all()


def test_a_streamed_mcap_channel_is_read_by_its_name_in_the_log_when_renamed(pulses_log, tmp_path):
    """An MCAP above ``stream_above_mb`` is read a chunk at a time by channel name: a renamed
    pickup is still read (by its name in the file) and gives the same diagnostics."""
    text = """
[campaign]
stream_above_mb = 0

[[sensors]]
channel = "crank"
location = "flywheel"
teeth = 60
missing = 2

[[files]]
path = "LOG"
rename = { flywheel = "crank" }
"""
    streamed = _ingest(pulses_log, tmp_path / "streamed", text)["files"][0]
    whole = _ingest(pulses_log, tmp_path / "whole")["files"][0]
    assert streamed["places"]["flywheel"]["channel"] == "crank"
    got = streamed["sensor_diagnostics"]["crank"]
    want = whole["sensor_diagnostics"]["flywheel"]
    assert (got["gaps_found"], got["gaps_expected"]) == (want["gaps_found"], want["gaps_expected"])
