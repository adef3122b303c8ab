"""``torsion live`` as a user runs it: SIGTERM ends it cleanly (log closed, recording flushed,
summary written), and a recording written with --rrd verifies."""

from __future__ import annotations

import json
import os
import shutil
import signal
import subprocess
import sys
import time

import pytest

from .conftest import SAMPLE, WOT


def _rerun_cli() -> str:
    found = shutil.which("rerun") or os.path.join(os.path.dirname(sys.executable), "rerun")
    if not os.path.exists(found):
        pytest.skip("the rerun command-line tool is not installed")
    return found


def test_sigterm_ends_cleanly(tmp_path):
    from torsion.ingest.testlog import read_testlog

    env = {**os.environ, "HOME": str(tmp_path)}  # rerun keeps its state in HOME
    command = [
        sys.executable,
        "-m",
        "torsion.cli.main",
        "live",
        "--replay",
        str(WOT),
        "--rate",
        "1",
        "--manifest",
        str(SAMPLE / "manifest.toml"),
        "--save",
        str(tmp_path / "cut.mcap"),
        "--summary",
        str(tmp_path / "s.json"),
        "--rrd",
        str(tmp_path / "cut.rrd"),
    ]
    process = subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env, cwd=tmp_path
    )
    try:
        line = process.stdout.readline()
        assert line.startswith("streaming from replay:g10_full_wot.mcap"), (
            line + process.stderr.read()
        )
        time.sleep(5.0)  # data flows at real time: the run (from about 2 s) is in progress
        process.send_signal(signal.SIGTERM)
        _, err = process.communicate(timeout=120)
    finally:
        if process.poll() is None:
            process.kill()
    assert process.returncode == 0, err
    summary = json.loads((tmp_path / "s.json").read_text())
    assert set(summary) >= {"runs", "dropped", "latency_p50_ms", "latency_p99_ms"}
    assert summary["dropped"] == {"replay:g10_full_wot.mcap": 0}
    log = read_testlog(tmp_path / "cut.mcap")
    assert log.warnings == []  # closed properly: not truncated
    assert len(log.can_frames) == summary["frames_saved"] > 0
    # stopped after about 5 s of a 10.5 s log: less than the whole
    assert len(log.can_frames) < 1581
    # the frames after the stop were never sent: said so, not as frames lost (dropped 0)
    (said,) = [w for w in summary["warnings"] if "not replayed" in w]
    unsent = int(said.split("stopped before the end of the log: ")[1].split(" of its 1581")[0])
    in_flight = int(said.split("; ")[1].split(" sent")[0]) if "; " in said else 0
    assert unsent + in_flight == 1581 - summary["frames_saved"]
    assert "were not received" not in " ".join(summary["warnings"])
    # the session's and the run's warnings on the console too, not only in the summary
    text = " ".join(err.split())
    assert "frames not replayed" in text
    run_warnings = [w for run in summary["runs"] for w in run["warnings"]]
    assert any("before the run's end was seen" in w for w in run_warnings)
    assert all(" ".join(w.split()) in text for w in run_warnings) and "(also in" in text
    assert len(log.channels["flywheel"].data) < 535426
    verify = subprocess.run(
        [_rerun_cli(), "rrd", "verify", str(tmp_path / "cut.rrd")],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert verify.returncode == 0, verify.stderr


def test_recording_holds_the_blueprint_views(tmp_path):
    """A replay at max rate into --rrd: the file verifies and holds the speed columns, the
    order cut and map, health and status entities the blueprint shows."""
    from torsion.workflow.live import LiveSession, LiveSettings, ManualClock
    from torsion.workflow.live.sources import ReplaySource
    from torsion.workflow.live.viewer import LiveViewer

    from .conftest import sample_sensors

    rrd = tmp_path / "live.rrd"
    session = LiveSession(
        [ReplaySource(SAMPLE / "logs" / "g10_empty_wot.mcap", rate=None)],
        LiveSettings(sensors=sample_sensors(), update_s=0.5),
        clock=ManualClock(),
        viewer=LiveViewer(str(rrd)),
    )
    summary = session.run()
    # one column per 25 rpm the run-up climbs, however the replay's items interleave
    assert summary["speed_send_columns"] > 0 and summary["order_columns"] > 30
    env = {**os.environ, "HOME": str(tmp_path)}
    verify = subprocess.run(
        [_rerun_cli(), "rrd", "verify", str(rrd)],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
    )
    assert verify.returncode == 0, verify.stderr
    from torsion.ingest.testlog import read_testlog

    from torsion.workflow.live.viewer import recording_rows

    rows = recording_rows(rrd)
    log = read_testlog(SAMPLE / "logs" / "g10_empty_wot.mcap")
    assert rows["/order_map/flywheel"] == summary["order_columns"]
    assert rows["/order_cut/flywheel/order_3"] == summary["order_columns"]
    for place, edges in log.edges.items():
        # every speed sample between the first and the last edge, at 2048 Hz
        span = (edges.edge_times_s[-1] - edges.edge_times_s[0]) * 2048
        assert rows[f"/speed/{place}"] == pytest.approx(span, abs=4), place
        assert 0 < rows[f"/order_cut/{place}/order_3"] <= summary["order_columns"]
        assert rows[f"/health/{place}/dropouts"] > 0
    assert rows["/status"] >= 2  # a run in progress, then complete


def test_the_manifest_s_tracking_is_the_run_s_end_tracking_unless_an_option_says_otherwise():
    """``--manifest`` gives the [tracking] a campaign's ``torsion run`` uses (the sample
    manifest's Vold-Kalman filter), so a run's end is tracked as the campaign tracks it; an
    option given on the command line wins; without a manifest, the tracking defaults."""
    from torsion.ingest.tracking.settings import TrackingSettings

    from torsion.cli.live import _params_file
    from torsion.cli.main import build_parser
    from torsion.workflow.live.cli_support import build_session

    log = SAMPLE / "logs" / "g10_full_wot.mcap"

    def tracking(*options):
        args = build_parser().parse_args(["live", "--replay", str(log), "--rate", "max", *options])
        orders = None if args.orders is None else tuple(float(o) for o in args.orders.split(","))
        return build_session(args, orders, _params_file(args.params)).settings.tracking

    manifest = str(SAMPLE / "manifest.toml")
    assert tracking("--manifest", manifest).method == "vkf"
    assert tracking("--manifest", manifest, "--method", "map").method == "map"
    assert tracking("--manifest", manifest, "--orders", "3,6").orders == (3.0, 6.0)
    assert tracking() == TrackingSettings()
