"""Issue 15 pts 1-3 and 9: outputs never overwrite inputs, results folders as units of work,
names from data never become paths, modes follow the umask, temp names within NAME_MAX."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import pytest

from torsion import fileio, output_checks

from .helpers import SAMPLE, assert_clean_failure, run_cli, speed_csv, tree_snapshot, write_can_log

# --- pt 1: outputs overwrite inputs -----------------------------------------------------------


def test_track_json_onto_its_input_is_refused(tmp_path):
    run = speed_csv(tmp_path / "run.csv")
    before = run.read_bytes()
    code, _, err = run_cli(["track", run, "--json", run])
    line = assert_clean_failure(code, err)
    assert "run.csv" in line and "input" in line
    assert run.read_bytes() == before


def test_modes_json_onto_the_parameter_file_is_refused(tmp_path):
    from torsion.model.params import ParameterSet

    params = tmp_path / "p.toml"
    code, _, _ = run_cli(["params", "--json", tmp_path / "rows.json"])
    assert code == 0
    # a parameter file: the preset's own TOML
    import importlib.resources as resources

    preset = resources.files("torsion.model.presets") / "heavy_truck_6x4.toml"
    params.write_text(preset.read_text())
    ParameterSet.from_toml(params)
    before = params.read_bytes()
    code, _, err = run_cli(["modes", "--params", params, "--json", params])
    assert_clean_failure(code, err)
    assert params.read_bytes() == before


@pytest.mark.parametrize("link", ["symlink", "hardlink"])
def test_output_through_a_link_to_the_input_is_refused(tmp_path, link):
    run = speed_csv(tmp_path / "run.csv")
    alias = tmp_path / "alias.json"
    (os.symlink if link == "symlink" else os.link)(run, alias)
    before = run.read_bytes()
    code, _, err = run_cli(["track", run, "--json", alias])
    line = assert_clean_failure(code, err)
    assert "alias.json" in line and "run.csv" in line
    assert run.read_bytes() == before


def test_report_html_onto_the_runs_index_is_refused(tmp_path):
    results = tmp_path / "R"
    (results / "ingest").mkdir(parents=True)
    index = results / "ingest" / "runs.csv"
    index.write_text("run,file,start_s,end_s,gear,load,throttle\nr1,x.mcap,0,1,10,full,wot\n")
    before = index.read_bytes()
    code, _, err = run_cli(["report", results, "--html", index])
    assert_clean_failure(code, err)
    assert index.read_bytes() == before


def test_simulate_never_overwrites_a_measured_log_without_force(tmp_path):
    measured = write_can_log(tmp_path / "measured.mcap")
    before = measured.read_bytes()
    code, _, err = run_cli(["simulate", "--end-time", "0.05", "--out", measured])
    line = assert_clean_failure(code, err)
    assert "measured log" in line and "--force" in line
    assert measured.read_bytes() == before


def test_check_outputs_names_both_paths(tmp_path):
    a = tmp_path / "a.csv"
    a.write_text("time [s],x [rpm]\n0,1\n")
    with pytest.raises(fileio.OutputError, match=r"--json .*a\.csv.*input .*a\.csv"):
        output_checks.check_outputs({"--json": a}, [a])
    output_checks.check_outputs({"--json": tmp_path / "b.json"}, [a])  # another file: fine


# --- pt 2: results folders as units of work ---------------------------------------------------


def _stage_write(folder, names, stage="ingest"):
    with fileio.results_stage(folder, stage):
        for name in names:
            fileio.write_atomic(folder / name, name.encode())


def test_stale_files_of_the_same_stage_removed_foreign_files_kept(tmp_path):
    _stage_write(tmp_path, ["runs/a.csv", "runs/b.csv", "runs.csv"])
    (tmp_path / "runs" / "mine.txt").write_text("the user's note")
    _stage_write(tmp_path, ["runs/a.csv", "runs.csv"])
    assert not (tmp_path / "runs" / "b.csv").exists()  # written by the earlier ingest only
    assert (tmp_path / "runs" / "a.csv").read_text() == "runs/a.csv"
    assert (tmp_path / "runs" / "mine.txt").read_text() == "the user's note"
    index = json.loads((tmp_path / fileio.INDEX_NAME).read_text())
    assert index["stages"]["ingest"]["files"] == ["runs.csv", "runs/a.csv"]
    assert fileio.incomplete_stage(tmp_path) is None


def test_a_crash_marks_the_folder_incomplete_and_a_rerun_cleans_up(tmp_path):
    _stage_write(tmp_path, ["runs/a.csv", "runs.csv"])
    with pytest.raises(RuntimeError), fileio.results_stage(tmp_path, "ingest"):
        fileio.write_atomic(tmp_path / "runs" / "new.csv", b"half")
        # an orphan temporary file of an interrupted write
        fileio.temp_name(tmp_path / "runs.csv").write_bytes(b"partial")
        raise RuntimeError("killed")
    assert fileio.incomplete_stage(tmp_path) == "ingest"
    _stage_write(tmp_path, ["runs/a.csv", "runs.csv"])
    assert fileio.incomplete_stage(tmp_path) is None
    assert not (tmp_path / "runs" / "new.csv").exists()
    assert not list(tmp_path.glob(".*.tmp"))


def test_a_second_writer_is_refused_while_the_first_runs(tmp_path):
    holder = subprocess.Popen(
        [
            sys.executable,
            "-c",
            "import sys, time; from torsion import fileio\n"
            f"with fileio.results_stage({str(tmp_path)!r}, 'ingest'):\n"
            "    print('locked', flush=True); time.sleep(30)",
        ],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        assert holder.stdout.readline().strip() == "locked"
        with pytest.raises(fileio.OutputError, match="another torsion command is writing"):
            _stage_write(tmp_path, ["x.csv"])
        code, _, err = run_cli(["ingest", SAMPLE / "logs" / "g10_full_wot.mcap", "--out", tmp_path])
        line = assert_clean_failure(code, err)
        assert "another torsion command" in line
    finally:
        holder.kill()
        holder.wait()
    _stage_write(tmp_path, ["x.csv"])  # the lock died with its holder (flock)


def test_report_says_a_folder_is_incomplete(tmp_path):
    results = tmp_path / "R"
    ingest_dir = results / "ingest"
    _stage_write(ingest_dir, ["runs.csv"])
    (ingest_dir / "runs.csv").write_text("run,gear\nr1,10\n")
    with pytest.raises(KeyboardInterrupt), fileio.results_stage(ingest_dir, "ingest"):
        raise KeyboardInterrupt
    from torsion.reports.report.results import load_results

    results_read = load_results(results)
    assert any("INCOMPLETE" in w and "ingest" in w for w in results_read.warnings)


# --- pt 3: names from data, links out of the results folder -----------------------------------


def test_plot_file_names_from_channel_names_stay_inside(tmp_path):
    for name in ("../../escape", "/any/dir/x", "a/../../b", "..", ".hidden", "x" * 400):
        path = fileio.inside(tmp_path, f"{name}_order_map.png")
        assert path.parent == tmp_path and path.resolve().is_relative_to(tmp_path.resolve())
        assert path.name.endswith(".png") and len(path.name.encode()) <= 255


def test_track_plot_with_hostile_channel_names_writes_only_inside(tmp_path):
    run = tmp_path / "run.csv"
    speed_csv(run)
    run.write_text(run.read_text().replace("gearbox_input [rpm]", "../../escape/x [rpm]", 1))
    outside = tree_snapshot(tmp_path)
    plots = tmp_path / "plots"
    code, _out, err = run_cli(["track", run, "--reference", "flywheel", "--plot", plots])
    after = tree_snapshot(tmp_path)
    new = sorted(set(after) - set(outside))
    assert code == 0, err
    assert any("order_map" in p for p in new), new
    assert all(p.startswith("plots/") and p.count("/") == 1 for p in new), new
    assert "Traceback" not in err


def test_report_does_not_follow_links_or_run_names_out_of_the_folder(tmp_path):
    secret = tmp_path / "secret"
    secret.mkdir()
    (secret / "leak.csv").write_text("time [s],gearbox_input [rpm]\n0,123456789\n0.1,1\n")
    (secret / "leak.json").write_text(json.dumps({"channels": {"SECRET_CHANNEL": {"orders": {}}}}))
    results = tmp_path / "R"
    (results / "ingest" / "runs").mkdir(parents=True)
    (results / "tracking").mkdir()
    (results / "ingest" / "runs.csv").write_text(
        "run,file,gear,load,throttle\n../../secret/leak,x,10,full,wot\nok,x,10,full,wot\n"
    )
    os.symlink(secret / "leak.json", results / "tracking" / "ok.json")
    from torsion.reports.report.results import load_results

    read = load_results(results)
    assert [c.run for c in read.cases] == ["ok"]
    assert read.cases[0].measured is None
    text = "\n".join(read.warnings)
    assert "not a file name" in text and "points out of the results folder" in text


def test_report_on_a_tracking_json_with_channels_as_a_list(tmp_path):
    results = tmp_path / "R"
    (results / "tracking").mkdir(parents=True)
    (results / "tracking" / "r1.json").write_text(json.dumps({"channels": ["a", "b"]}))
    code, _, err = run_cli(["report", results, "--html", tmp_path / "r.html", "--workers", "1"])
    assert code == 0, err
    assert "Traceback" not in err
    from torsion.reports.report.results import load_results

    assert any("'channels' must be an object" in w for w in load_results(results).warnings)


# --- pt 9: modes follow the umask, temporary names within NAME_MAX ----------------------------


@pytest.mark.parametrize("umask", [0o022, 0o002, 0o077])
def test_written_files_follow_the_umask(tmp_path, umask):
    old = os.umask(umask)
    try:
        path = fileio.write_atomic(tmp_path / "x.json", b"{}")
        _stage_write(tmp_path / "stage", ["runs.csv"])
    finally:
        os.umask(old)
    assert path.stat().st_mode & 0o777 == 0o666 & ~umask
    assert (tmp_path / "stage" / "runs.csv").stat().st_mode & 0o777 == 0o666 & ~umask


def test_temp_names_of_244_byte_names_fit_name_max(tmp_path):
    name = "r" * 240 + ".csv"  # 244 bytes: a legal name
    assert len(name.encode()) == 244
    assert len(fileio.temp_name(tmp_path / name).name.encode()) <= 255
    fileio.write_atomic(tmp_path / name, b"x")
    assert (tmp_path / name).read_bytes() == b"x"
    import numpy as np
    from torsion.ingest.sampled import write_sampled_csv

    write_sampled_csv(tmp_path / ("s" * 240 + ".csv"), np.arange(3.0), {"a [rpm]": np.ones(3)})
    wide = "é" * 122  # 244 bytes in UTF-8
    fileio.write_atomic(tmp_path / wide, b"y")
    assert (tmp_path / wide).read_bytes() == b"y"


def test_concurrent_ingests_into_one_folder_one_refused(tmp_path):
    out = tmp_path / "out"
    log = SAMPLE / "logs" / "g10_full_wot.mcap"
    cmd = [
        sys.executable,
        "-m",
        "torsion.cli.main",
        "ingest",
        str(log),
        "--out",
        str(out),
        "--quiet",
    ]
    first = subprocess.Popen(cmd, stderr=subprocess.PIPE, text=True)
    time.sleep(0.05)
    results = []
    while first.poll() is None and not (out / fileio.LOCK_NAME).exists():
        time.sleep(0.01)
    second = subprocess.run(cmd, stderr=subprocess.PIPE, text=True)
    first_err = first.communicate()[1]
    results = [first.returncode, second.returncode]
    # either they did not overlap (both 0) or the second was refused with the message
    if second.returncode != 0:
        assert "another torsion command is writing" in second.stderr
    assert 0 in results, (first_err, second.stderr)
    assert fileio.incomplete_stage(out) is None
    index = json.loads((out / fileio.INDEX_NAME).read_text())["stages"]["ingest"]["files"]
    assert all((out / f).is_file() for f in index)
