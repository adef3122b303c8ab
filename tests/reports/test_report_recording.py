"""rerun recordings of a campaign, a simulation and a calibration: each passes `rerun rrd verify`
and reads back (rerun.chunk.RrdReader) with the entities and the values that were logged."""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from torsion.reports.recording import record_calibration, record_results, record_simulation

from tests.reports.campaign import HOSTILE


def rerun_cli() -> str:
    beside = Path(sys.executable).with_name("rerun")
    return str(beside) if beside.exists() else (shutil.which("rerun") or "rerun")


@pytest.fixture(scope="module")
def rerun_home(tmp_path_factory) -> dict[str, str]:
    """The rerun CLI keeps analytics state in HOME: a temporary one."""
    home = tmp_path_factory.mktemp("home")
    return {**os.environ, "HOME": str(home)}


def verify(path: Path, env: dict[str, str]) -> subprocess.CompletedProcess:
    return subprocess.run(
        [rerun_cli(), "rrd", "verify", str(path)], env=env, capture_output=True, text=True
    )


def read_back(path: Path) -> dict[str, list[dict]]:
    """Entity path → the record batches of its chunks, as Python dicts."""
    import rerun.chunk as rc

    out: dict[str, list[dict]] = {}
    for chunk in rc.RrdReader(path).stream():
        out.setdefault(chunk.entity_path, []).append(chunk.to_record_batch().to_pydict())
    return out


def _first(value):
    while isinstance(value, list):
        value = value[0]
    return value


def scalars(batches: list[dict], index: str) -> tuple[list, list[float]]:
    """Index values and scalars of every temporal chunk of one entity, sorted by the index."""
    pairs = []
    for batch in batches:
        if index in batch and "Scalars:scalars" in batch:
            pairs += [
                (i, v[0])
                for i, v in zip(batch[index], batch["Scalars:scalars"], strict=True)
                if v is not None
            ]
    pairs.sort(key=lambda p: p[0])
    # durations come back as timedeltas: seconds
    index_values = [i.total_seconds() if hasattr(i, "total_seconds") else i for i, _ in pairs]
    return index_values, [p[1] for p in pairs]


@pytest.fixture(scope="module")
def campaign_rrd(campaign, tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("rrd") / "campaign.rrd"
    record_results(campaign, path)
    return path


def test_campaign_recording_verifies(campaign_rrd, rerun_home):
    done = verify(campaign_rrd, rerun_home)
    assert done.returncode == 0, done.stderr


def test_campaign_recording_reads_back(campaign, campaign_rrd):
    entities = read_back(campaign_rrd)
    run = "run_g10_full_wot"
    base = f"/cases/{run}"
    for place in ("flywheel", "gearbox_input", "gearbox_output", "middle_axle", "rear_axle"):
        for kind in ("measured", "simulated"):
            for what in ("speed", "fluctuation", "order_3"):
                assert f"{base}/{what}/{place}/{kind}" in entities
    for kind in ("measured", "simulated"):
        assert f"{base}/colormap/gearbox_input/{kind}" in entities
    assert f"{base}/metadata" in entities
    assert "/calibration/cost" in entities and "/calibration/summary" in entities
    assert "/modal/gear_10/full/frequencies" in entities
    assert "/modal/gear_10/full/mode_07_clutch/shape" in entities
    assert "/modal/gear_10/full/mode_02_shuffle/shape" in entities
    assert "/warnings" in entities and "/metadata" in entities
    assert any(HOSTILE.replace("<", "\\<")[:8] in e for e in entities)  # escaped, not dropped
    assert not [
        e
        for e in entities
        if e.startswith("/cases/run_g08_full_wot/speed/") and e.endswith("/simulated")
    ]  # gear 8 was not simulated

    # the order cut is the tracking JSON's, on the engine_rpm timeline
    tracking = json.loads((campaign / "tracking" / f"{run}.json").read_text())
    cut = tracking["channels"]["gearbox_input"]["orders"]["3"]["cut"]
    rpm, amp = scalars(entities[f"{base}/order_3/gearbox_input/measured"], "engine_rpm")
    assert rpm == [round(r) for r in cut["rpm"]]
    assert amp == pytest.approx(cut["amplitude_rpm"])

    # the speed is the run CSV's, low-passed and decimated for display: the run-up to a 20 Hz
    # band (rate 50 Hz: every 41st sample of 2048 Hz); the fluctuation to the display rate of
    # the tracked order 3 up to the run's 2000 rpm: band 1.25 × 3 × 2000 / 60 = 125 Hz, rate
    # 2.5 × 125 = 312.5 Hz, so every 7th sample (display_rate_hz)
    with open(campaign / "ingest" / "runs" / f"{run}.csv") as handle:
        rows = list(csv.reader(handle))
    column = rows[0].index("gearbox_input [rpm]")
    speed = np.asarray([float(r[column]) for r in rows[1:]])
    t, values = scalars(entities[f"{base}/speed/gearbox_input/measured"], "time")
    assert len(values) == math.ceil(len(speed) / 41)
    assert t[0] == 0 and t[1] == pytest.approx(41 / 2048, abs=1e-9)
    # the run-up itself (the 2 Hz trend, computed here independently at both rates) is intact;
    # the resonance too: its peak fluctuation is that of the full-rate signal within 2 %
    from torsion.ingest.tracking.fluctuation import speed_trend

    edge = len(values) // 20  # the trend filter's start and end transients
    recorded_trend = speed_trend(np.asarray(values), 2048.0 / 41, 2.0)
    full_trend = speed_trend(speed, 2048.0, 2.0)
    assert np.max(np.abs(recorded_trend - full_trend[::41])[edge:-edge]) < 0.5
    raw_fluctuation = speed - full_trend
    t, fluctuation = scalars(entities[f"{base}/fluctuation/gearbox_input/measured"], "time")
    assert t[1] == pytest.approx(7 / 2048, abs=1e-9)
    edge = len(fluctuation) // 20
    peak = np.max(np.abs(fluctuation[edge:-edge]))
    assert peak == pytest.approx(np.max(np.abs(raw_fluctuation[7 * edge : -7 * edge])), rel=0.02)

    # the colormap is a (frequency × rpm) tensor
    tensor = next(
        b for b in entities[f"{base}/colormap/gearbox_input/measured"] if "Tensor:data" in b
    )
    shape = tensor["Tensor:data"][0][0]["shape"]
    assert len(shape) == 2 and shape[0] > 20 and shape[1] > 100

    messages = [_first(m) for b in entities["/warnings"] for m in b.get("TextLog:text", [])]
    assert any("truncated file" in m for m in messages)
    assert any("dropouts" in m for m in messages)


@pytest.fixture(scope="module")
def simulation():
    """A short 10th-gear full-load run-up of the nonlinear model (about 1 s)."""
    from torsion.model.nonlinear import Scenario, simulate
    from torsion.model.params import load_parameters

    return simulate(load_parameters(load="full"), 10, Scenario(end_rpm=1100))


@pytest.mark.slow  # 10 s or more on 2 shared cores (issue 27's quick tier)
def test_simulation_recording(simulation, tmp_path, rerun_home):
    from torsion.ingest.tracking import track_speeds

    tracking = track_speeds(simulation.time_s, simulation.place_speeds(), orders=(3,))
    path = record_simulation(simulation, tmp_path / "sim.rrd", tracking=tracking)
    done = verify(path, rerun_home)
    assert done.returncode == 0, done.stderr
    entities = read_back(path)
    for entity in (
        "/simulation/speed/gearbox_input/simulated",
        "/simulation/fluctuation/rear_axle/simulated",
        "/simulation/order_3/gearbox_input/simulated",
        "/simulation/colormap/gearbox_input/simulated",
        "/simulation/signals/damper_twist",
        "/simulation/signals/clutch_torque",
        "/simulation/metadata",
    ):
        assert entity in entities
    _t, twist = scalars(entities["/simulation/signals/damper_twist"], "time")
    assert len(twist) == len(simulation.time_s)
    assert twist == pytest.approx(simulation.damper_twist_deg.tolist())
    rpm, _ = scalars(entities["/simulation/speed/flywheel/simulated"], "engine_rpm")
    assert min(rpm) >= 600 and max(rpm) <= 1150  # the run-up 650 → 1100 rpm
    meta = next(b for b in entities["/simulation/metadata"] if "TextDocument:text" in b)
    text = json.loads(_first(meta["TextDocument:text"]))
    assert text["gear"] == 10 and text["status"] == simulation.status
    # without tracking, and a tracking JSON instead of a result
    path2 = record_simulation(simulation, tmp_path / "plain.rrd")
    assert verify(path2, rerun_home).returncode == 0
    path3 = record_simulation(simulation, tmp_path / "json.rrd", tracking=tracking.to_json_dict())
    assert "/simulation/order_3/gearbox_input/simulated" in read_back(path3)


def test_calibration_recording(campaign, tmp_path, rerun_home):
    path = record_calibration(campaign / "calibration", tmp_path / "calib.rrd")
    assert verify(path, rerun_home).returncode == 0
    entities = read_back(path)
    iteration, cost = scalars(entities["/calibration/cost"], "iteration")
    assert iteration == list(range(7))
    assert cost == [4.1, 1.3, 0.41, 0.09, 0.031, 0.0125, 0.0123]  # convergence.csv
    _, stiffness = scalars(entities["/calibration/parameters/damper.main_stiffness"], "iteration")
    assert stiffness[0] == 21715.0
    after = next(b for b in entities["/calibration/residual_pct/after"] if "BarChart:values" in b)
    # (after − target) / target of every case: (40.3 − 40) / 40 = +0.75 % in the fixture
    assert _first(after["BarChart:values"])["buffer"] == pytest.approx([0.75, 0.75])
    with pytest.raises(FileNotFoundError):
        record_calibration(tmp_path / "nowhere", tmp_path / "x.rrd")
    assert not (tmp_path / "x.rrd").exists()


def _demo_sized_campaign(root: Path) -> Path:
    """20 cases (the demo's count) of 7 s measured and 7 s simulated at 2048 Hz on five places:
    280 s of runs (the demo: 126 s measured, 170 s simulated), each sweeping 650-2000 rpm (the
    demo's run-ups mostly end lower, which needs a lower display rate: a worst case). One case is
    synthesised and copied under the others' names (the size depends on the samples, not on
    which truck made them)."""
    import shutil

    from tests.reports.campaign import make_campaign, write_index

    make_campaign(root, gears=(10,), duration_s=7.0)
    with open(root / "ingest" / "runs.csv", newline="") as handle:
        template = next(csv.DictReader(handle))
    rows = []
    for load, gears in (("full", range(6, 17)), ("empty", range(6, 15))):
        for gear in gears:
            name = f"run_g{gear:02d}_{load}_wot"
            for folder, suffix in (
                ("ingest/runs", ".csv"),
                ("tracking", ".json"),
                ("simulation", ".csv"),
                ("simulation", ".json"),
            ):
                source = root / folder / f"{template['run']}{suffix}"
                target = root / folder / f"{name}{suffix}"
                if source != target:
                    shutil.copyfile(source, target)
            rows.append({**template, "run": name, "gear": gear, "load": load})
    write_index(root, rows)
    return root


@pytest.mark.slow  # 10 s or more on 2 shared cores (issue 27's quick tier)
def test_demo_sized_recording_is_small_readable_and_has_the_umask_mode(tmp_path, rerun_home):
    """Issue 14: the demo's recording was 96 MB (2048 Hz float64) and written 0600. Displayed
    at the tracked orders' rate it stays within 20 MB, and it gets the HTML report's mode."""
    root = _demo_sized_campaign(tmp_path / "results")
    old = os.umask(0o027)
    try:
        path = record_results(root, tmp_path / "demo.rrd")
    finally:
        os.umask(old)
    size_mb = path.stat().st_size / 1e6
    assert size_mb < 20.0, f"{size_mb:.1f} MB"
    assert path.stat().st_mode & 0o777 == 0o640  # 0666 less the umask 027
    assert verify(path, rerun_home).returncode == 0
    entities = read_back(path)
    cases = {e.split("/")[2] for e in entities if e.startswith("/cases/")}
    assert len(cases) == 20
    # display precision: every recorded speed is a float32 value
    _, values = scalars(entities["/cases/run_g14_empty_wot/speed/flywheel/simulated"], "time")
    assert np.array_equal(np.asarray(values, np.float32).astype(float), np.asarray(values))
    assert not list(tmp_path.glob(".demo.rrd*"))  # no temporary file left
    old = os.umask(0o022)
    try:
        path = record_results(root, tmp_path / "demo.rrd")
    finally:
        os.umask(old)
    assert path.stat().st_mode & 0o777 == 0o644


def test_a_truncated_recording_fails_verification(campaign_rrd, tmp_path, rerun_home):
    """The verification is meaningful: a file cut short is rejected."""
    cut = tmp_path / "cut.rrd"
    data = campaign_rrd.read_bytes()
    cut.write_bytes(data[: len(data) // 2])
    assert verify(cut, rerun_home).returncode != 0


def test_fast_runs_are_decimated_without_losing_the_orders(tmp_path, rerun_home):
    """An 8192 Hz run recorded at most 2048 Hz: every 4th sample of the low-passed signal; a
    60 Hz fluctuation (order 3 at 1200 rpm) keeps its amplitude within 0.5 %."""
    from torsion.reports.recording import _recording, log_speeds

    rate = 8192.0
    t = np.arange(int(2 * rate)) / rate
    speed = 1200.0 + 20.0 * np.sin(2 * math.pi * 60.0 * t)
    path = tmp_path / "fast.rrd"
    with _recording(path, "decimation") as rec:
        log_speeds(rec, "run", "measured", t, {"flywheel": speed}, "flywheel", max_rate_hz=2048)
    assert verify(path, rerun_home).returncode == 0
    times, values = scalars(read_back(path)["/run/fluctuation/flywheel/measured"], "time")
    assert len(values) == len(t) // 4
    assert times[1] == pytest.approx(4 / rate, abs=1e-9)
    middle = np.asarray(values[len(values) // 4 : 3 * len(values) // 4])
    assert np.max(np.abs(middle)) == pytest.approx(20.0, rel=0.005)


def test_calibration_recording_with_one_history_per_fit(tmp_path, rerun_home):
    """convergence.csv as calib/ writes it: a fit column, text columns, units in headers."""
    from tests.reports.test_report_html import write_calib_layout

    folder = write_calib_layout(tmp_path / "calibration")
    path = record_calibration(folder, tmp_path / "calib.rrd")
    assert verify(path, rerun_home).returncode == 0
    entities = read_back(path)
    for fit in ("joint", "g10_full_wot"):
        iteration, cost = scalars(entities[f"/calibration/cost/{fit}"], "iteration")
        assert iteration == [0, 1, 2] and cost == [88.4, 3.1, 0.36]
        _, evaluations = scalars(entities[f"/calibration/evaluations/{fit}"], "iteration")
        assert evaluations == [1.0, 3.0, 5.0]
    key = "/calibration/parameters/damper.main_stiffness\\ \\[Nm\\/deg\\]/joint"
    assert scalars(entities[key], "iteration")[1] == pytest.approx([379.0, 355.2, 331.4])
    assert not [e for e in entities if "method" in e or e.endswith("/fit")]


def test_calibrate_and_simulate_commands_write_verified_recordings(tmp_path, rerun_home):
    # --rrd on the commands: the fit's convergence and the run's speeds land in valid recordings
    from torsion.cli.main import main

    targets = tmp_path / "targets.toml"
    targets.write_text(
        '[[target]]\ngear = 10\nload = "full"\nmode = "clutch"\nfrequency_hz = 40.0\n'
    )
    rrd = tmp_path / "calibration.rrd"
    assert (
        main(
            [
                "calibrate",
                "--targets",
                str(targets),
                "--out",
                str(tmp_path / "cal"),
                "--rrd",
                str(rrd),
                "--quiet",
            ]
        )
        == 0
    )
    assert verify(rrd, rerun_home).returncode == 0
    assert any(e.startswith("/calibration") for e in read_back(rrd))
    sim = tmp_path / "run.rrd"
    assert (
        main(
            ["simulate", "--end-rpm", "700", "--out", str(tmp_path / "run.csv"), "--rrd", str(sim)]
        )
        == 0
    )
    assert verify(sim, rerun_home).returncode == 0
    assert any("gearbox_input" in e for e in read_back(sim))
