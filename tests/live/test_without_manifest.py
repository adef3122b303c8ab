"""``torsion live`` without ``--manifest``: the shafts' ratios to the engine are taken as
``torsion ingest`` takes them (the sensor metadata's ``shaft_ratio``, 1 for the engine's own
pickup, else measured against the engine's speed), so the learned tooth spacing leaves the
engine orders alone and the result is ingest's; a ratio that cannot be known leaves the learned
spacing unapplied, with a warning."""

from __future__ import annotations

import numpy as np
import pytest

from .conftest import WOT


@pytest.fixture(scope="module")
def plain_replay():
    """The WOT log replayed at max rate with no sensors given, at ingest's plain-file rate."""
    from torsion.ingest.manifest import manifest_from_files

    from torsion.workflow.live import LiveSession, LiveSettings, ManualClock
    from torsion.workflow.live.sources import ReplaySource

    rate = manifest_from_files([WOT]).speed_rate_hz
    settings = LiveSettings(speed_rate_hz=rate, name_prefix="g10_full_wot", update_s=0.5)
    return LiveSession([ReplaySource(WOT, rate=None)], settings, clock=ManualClock()).run()


def test_live_without_a_manifest_gives_ingest_and_track_s_resonances(plain_replay, tmp_path):
    """Before, gearbox_input's learned spacing (rms 0.035, applied) took the engine-locked 3rd
    order for pitch error: its cut was no resonance (nan rpm) against ingest's 914.8 rpm."""
    from torsion.ingest.folder import read_speed_csv
    from torsion.ingest.manifest import manifest_from_files
    from torsion.ingest.pipeline import ingest_batch
    from torsion.ingest.tracking.track import track_run

    out = tmp_path / "ingested"
    ingest_batch(manifest_from_files([WOT]), out)
    (path,) = sorted((out / "runs").glob("*.csv"))
    offline = track_run(read_speed_csv(path))
    (live,) = plain_replay["runs"]
    for name, channel in offline.channels.items():
        r = channel.orders[3.0].resonance
        got = live["channels"][name]["3"]
        assert got["resonance"] == r.is_resonance, name
        assert got["critical_rpm"] == pytest.approx(r.critical_rpm, rel=5e-3), name
        assert got["frequency_hz"] == pytest.approx(r.frequency_hz, rel=5e-3), name
        assert got["peak_amplitude_rpm"] == pytest.approx(r.peak_amplitude_rpm, rel=5e-3), name


def test_the_ratios_are_measured_against_the_engine_s_pickup(plain_replay):
    """The flywheel is the engine's (by its location); each other shaft's ratio is measured,
    and agrees with the ratio of revolutions counted over the learning span."""
    from torsion.ingest.readers import read
    from torsion.ingest.speed import detect_edges

    spacing = plain_replay["tooth_spacing"]
    assert spacing["flywheel"]["shaft_ratio"] == 1.0
    assert spacing["flywheel"]["shaft_ratio_from"] == "engine"
    log = read(WOT)
    fly = log.channels["flywheel"]
    fly_edges = detect_edges(fly.data, fly.rate_hz, start_s=fly.start_s)
    for name in ("gearbox_input", "gearbox_output", "rear_axle"):
        report = spacing[name]
        assert report["shaft_ratio_from"] == "measured"
        c = log.channels[name]
        edges = detect_edges(c.data, c.rate_hz, start_s=c.start_s)
        t0, t1 = report["learned_from_s"]
        turns = np.sum((edges > t0) & (edges <= t1)) / c.meta["teeth"]
        engine_turns = np.sum((fly_edges > t0) & (fly_edges <= t1)) / fly.meta["teeth"]
        assert report["shaft_ratio"] == pytest.approx(turns / engine_turns, rel=5e-3), name
    # the engine-locked content is no longer taken for pitch error (rms 0.035 before)
    assert spacing["gearbox_input"]["pitch_error_rms"] < 0.01


def _edges(name: str) -> np.ndarray:
    from torsion.ingest.readers import read
    from torsion.ingest.speed import detect_edges

    c = read(WOT).channels[name]
    return detect_edges(c.data, c.rate_hz, start_s=c.start_s)


def test_an_unknown_ratio_leaves_the_learned_spacing_unapplied_with_a_warning():
    """gearbox_input alone (no engine pickup, no shaft_ratio, no keep_orders): its learned
    pattern holds the engine's 3rd order (well above its repeatability), which it cannot tell
    from pitch error: reported, not applied, and said. Given its ratio it is left alone."""
    from torsion.workflow.live.speed import LiveSpeed, LiveWheel

    edges = _edges("gearbox_input")
    alone = LiveSpeed("gearbox_input", LiveWheel(teeth=60), 4096.0)
    alone.feed_edges(edges)
    report = alone.spacing_report
    assert report["pitch_error_rms"] > 3 * report["repeatability_rms"]  # it would have been
    assert report["applied"] is False and alone.spacing is None
    assert report["shaft_ratio"] is None
    (warning,) = alone.warnings
    assert "'gearbox_input'" in warning and "not applied" in warning
    assert "engine orders" in warning

    known = LiveSpeed("gearbox_input", LiveWheel.from_meta({"teeth": 60, "shaft_ratio": 1}), 4096)
    known.feed_edges(edges)
    assert known.spacing_report["shaft_ratio_from"] == "given"
    assert known.spacing_report["pitch_error_rms"] < 0.01  # the engine's harmonics left out
    assert known.warnings == []
