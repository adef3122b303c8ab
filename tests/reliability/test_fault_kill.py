"""Issue 15 acceptance: kill ``torsion ingest`` and ``torsion calibrate`` at random moments.

After each ``kill -9`` the results folder is either the previous complete state (no journal; every
file of the index present, the same bytes as the uninterrupted run) or marked incomplete (the
journal, which ``report`` reads as INCOMPLETE); a final re-run completes it with the same bytes.
About 60 s on 2 idle cores (20 kills each, one run of the sample campaign).
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from torsion import fileio

from .helpers import SAMPLE

KILLS = 20

MANIFEST = """\
[campaign]
name = "one run of the sample campaign"
load = "full"
speed_rate_hz = 2048
[[sensors]]
channel = "flywheel"
teeth = 132
keep_orders = [3]
[[sensors]]
channel = "gearbox_input"
teeth = 60
keep_orders = [3]
[[files]]
path = "{logs}/g10_full_wot.mcap"
gear = 10
throttle = "wot"
"""


def _command(*args) -> list[str]:
    return [sys.executable, "-m", "torsion.cli.main", *map(str, args)]


def _run(cmd) -> float:
    start = time.monotonic()
    done = subprocess.run(cmd, capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    return time.monotonic() - start


def _state(folder: Path, stage: str, key_file: str, reference: bytes) -> str:
    from torsion.reports.report.results import incomplete_stages

    if fileio.incomplete_stage(folder) is not None:
        assert fileio.incomplete_stage(folder) == stage
        assert any("INCOMPLETE" in m for m in incomplete_stages(folder))
        return "incomplete"
    index = json.loads((folder / fileio.INDEX_NAME).read_text())["stages"][stage]["files"]
    assert all((folder / name).is_file() for name in index), index
    assert (folder / key_file).read_bytes() == reference
    assert not incomplete_stages(folder)
    return "complete"


def _kill_loop(cmd, folder: Path, stage: str, key_file: str, rng: random.Random) -> dict:
    duration = _run(cmd)  # the previous complete state
    reference = (folder / key_file).read_bytes()
    seen = {"complete": 0, "incomplete": 0}
    for _ in range(KILLS):
        process = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        time.sleep(rng.uniform(0.2, 1.0) * duration)
        if process.poll() is None:
            os.kill(process.pid, signal.SIGKILL)
        process.wait()
        seen[_state(folder, stage, key_file, reference)] += 1
    _run(cmd)  # a re-run finishes it
    time.sleep(0.5)
    orphans = subprocess.run(["pgrep", "-f", str(folder)], capture_output=True, text=True)
    assert not orphans.stdout.split(), "worker processes outlived their killed command"
    assert _state(folder, stage, key_file, reference) == "complete"
    leftovers = [p for p in folder.rglob(".*.tmp")]
    assert not leftovers, leftovers
    return seen


@pytest.mark.slow
def test_kill_ingest_and_calibrate_at_random_moments(tmp_path):
    rng = random.Random(15)
    manifest = tmp_path / "m.toml"
    manifest.write_text(MANIFEST.format(logs=SAMPLE / "logs"))
    ingest_dir = tmp_path / "ingest"
    seen = _kill_loop(
        _command("ingest", manifest, "--out", ingest_dir, "--quiet"),
        ingest_dir,
        "ingest",
        "runs.csv",
        rng,
    )
    assert seen["incomplete"] > 0  # the kills did land inside the work
    calib_dir = tmp_path / "calibration"
    seen = _kill_loop(
        _command(
            "calibrate",
            ingest_dir,
            "--fidelity",
            "modal",
            "--free",
            "damper.main_stiffness",
            "--out",
            calib_dir,
            "--quiet",
        ),
        calib_dir,
        "calibrate",
        "parameters.toml",
        rng,
    )
    assert seen["incomplete"] > 0
