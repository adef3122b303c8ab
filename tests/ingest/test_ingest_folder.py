"""The ingest folder as a type (ingest.folder): typed runs.csv rows, the one speed-CSV reader and
writer, NaN gaps, the sensors sidecar and saved tracking. Real files on disk; the truths are the
values written."""

from __future__ import annotations

import math

import numpy as np
import pytest
from torsion.ingest.errors import IngestFolderError, SpeedFileError
from torsion.ingest.folder import (
    IngestFolder,
    PedalOnset,
    read_runs_csv,
    read_speed_csv,
    read_speed_table,
    write_sensors,
    write_speed_csv,
)

HEADER = (
    "run,file,start_s,end_s,gear,load,throttle,start_rpm,end_rpm,pedal_mean_pct,kind,ramp_s,"
    "onset_s,onset_rpm,pedal_held_pct"
)


def _folder(tmp_path, rows):
    (tmp_path / "runs").mkdir(parents=True, exist_ok=True)
    (tmp_path / "runs.csv").write_text(HEADER + "\n" + "\n".join(rows) + "\n", encoding="utf-8")
    return IngestFolder(tmp_path)


def test_rows_are_typed(tmp_path):
    folder = _folder(
        tmp_path,
        [
            "g10_r01,a.mcap,12.5,20.0,10,full,wot,700,1400,98.5,run_up,0.4,11.9,690.5,99",
            "t10_t01,b.mcap,3.0,6.0,10.0,empty,0.7,900,950,70,tip_in,0.2,,,",
            "x_r01,c.mcap,1,2,,,,,,,,,,,",
        ],
    )
    first, tip, bare = folder.runs
    assert (first.run, first.gear, first.load, first.throttle) == ("g10_r01", 10, "full", "wot")
    assert first.duration_s == pytest.approx(7.5) and first.line == 2
    assert first.onset() == PedalOnset(onset_rpm=690.5, ramp_s=0.4, lead_s=pytest.approx(0.6))
    assert tip.is_tip_in and tip.gear == 10 and tip.throttle == "0.7" and tip.onset() is None
    assert math.isnan(tip.onset_s) and tip.text["onset_s"] == ""
    assert bare.kind == "run_up" and bare.missing_conditions() == ["gear", "load", "throttle"]
    assert folder.row("t10_t01") is tip and folder.row("nope") is None


@pytest.mark.parametrize(
    ("cell", "column", "message"),
    [
        ("gear", 5, "expected a whole gear number, found '10.5'"),
        ("start_s", 3, "expected a number, found 'soon'"),
        ("kind", 11, "expected run_up or tip_in, found 'coast'"),
    ],
)
def test_a_bad_cell_names_file_line_and_column(tmp_path, cell, column, message):
    good = "g10_r01,a.mcap,12.5,20.0,10,full,wot,700,1400,98.5,run_up,0.4,11.9,690.5,99"
    cells = good.split(",")
    cells[column - 1] = {"gear": "10.5", "start_s": "soon", "kind": "coast"}[cell]
    folder = _folder(tmp_path, [good, ",".join(cells)])
    where = f"{folder.runs_csv}, line 3, column {column} ({cell}): {message}"
    with pytest.raises(IngestFolderError) as info:
        folder.runs  # noqa: B018 (the property reads the file)
    assert str(info.value) == where
    # lenient (the report): the cell left empty, the same words as a warning
    warnings: list[str] = []
    rows = read_runs_csv(folder.runs_csv, warnings)
    assert len(rows) == 2 and warnings == [where]


def test_not_a_folder_and_no_run_column(tmp_path):
    with pytest.raises(IngestFolderError, match="not an ingest folder"):
        IngestFolder.open(tmp_path)
    (tmp_path / "runs").mkdir()
    (tmp_path / "runs.csv").write_text("name_of_run,gear\nx,3\n", encoding="utf-8")
    with pytest.raises(IngestFolderError, match=r"runs\.csv, line 1: no 'run' column"):
        IngestFolder.open(tmp_path).runs  # noqa: B018
    with pytest.raises(IngestFolderError, match="lists no run with a CSV"):
        IngestFolder.open(tmp_path).speed_files()


def _speeds(n=64, rate=100.0):
    t = 1.0 + np.arange(n) / rate
    return t, {"flywheel [rpm]": 800.0 + 3.0 * t, "gearbox_input [rpm]": 790.0 + 3.0 * t}


def test_writer_and_reader_round_trip(tmp_path):
    t, columns = _speeds()
    path = write_speed_csv(tmp_path / "runs" / "g10_r01.csv", t, columns)
    run = read_speed_csv(path)
    # %.17g: every float64 bit comes back
    assert np.array_equal(run.speeds_rpm["flywheel"], columns["flywheel [rpm]"])
    assert run.start_s == t[0] and run.rate_hz == pytest.approx(100.0)
    short = write_speed_csv(tmp_path / "short.csv", t, columns, digits=9)
    back = read_speed_csv(short)
    assert np.allclose(back.speeds_rpm["flywheel"], columns["flywheel [rpm]"], rtol=1e-9, atol=0)
    assert short.read_text().splitlines()[1] == "1,803,793"  # 9 significant digits, as printed


def test_nan_cells_are_gaps_the_caller_checks(tmp_path):
    t, columns = _speeds()
    columns["gearbox_input [rpm]"][10:13] = np.nan
    path = write_speed_csv(tmp_path / "gap.csv", t, columns)
    run = read_speed_table(path)  # read, not refused
    assert np.isnan(run.speeds_rpm["gearbox_input"][10:13]).all()
    assert np.isfinite(run.speeds_rpm["flywheel"]).all()
    assert run.require_finite(["flywheel"]) is run  # the channel a caller needs is whole
    # the gap named where it is: data row 10 is line 12 (header line 1), column 3
    with pytest.raises(SpeedFileError, match=r"gap\.csv, line 12, column 3: expected a finite"):
        run.require_finite(["gearbox_input"])
    with pytest.raises(SpeedFileError, match="line 12, column 3"):
        read_speed_csv(path)  # the strict reader: no gap anywhere
    # an infinite value or a gap in time is still an error, named
    text = path.read_text().splitlines()
    text[5] = "inf," + text[5].split(",", 1)[1]
    (tmp_path / "bad.csv").write_text("\n".join(text) + "\n")
    with pytest.raises(SpeedFileError, match="line 6, column 1: expected a finite number"):
        read_speed_table(tmp_path / "bad.csv")


def test_sensors_sidecar_and_folder_runs(tmp_path):
    folder = _folder(tmp_path, ["g10_r01,a.mcap,1,2,10,full,wot,700,800,99,run_up,,,,"])
    t, columns = _speeds()
    write_speed_csv(folder.run_csv("g10_r01"), t, columns)
    write_sensors(folder.sensors_json("g10_r01"), {"flywheel": 60, "gearbox_input": 48})
    assert folder.sensors("g10_r01") == {"flywheel": 60, "gearbox_input": 48}
    run = folder.run("g10_r01")
    assert run.metadata["teeth"] == {"flywheel": 60, "gearbox_input": 48}
    assert folder.speed_files() == [folder.run_csv("g10_r01")]
    folder.sensors_json("g10_r01").write_text("{}")
    with pytest.raises(SpeedFileError, match=r"g10_r01\.sensors\.json: not a sensors file"):
        folder.sensors("g10_r01")


def test_saved_tracking_is_reused_for_its_settings_only(tmp_path):
    from torsion.ingest.tracking.saved import load_or_track
    from torsion.ingest.tracking.settings import TrackingSettings

    folder = _folder(tmp_path / "ingest", ["g10_r01,a.mcap,1,2,10,full,wot,700,800,99,,,,,"])
    n, rate = 4096, 1024.0
    t = np.arange(n) / rate
    rpm = 800.0 + 200.0 * t  # a run-up with a 3rd-order ripple of 5 rpm
    angle = (800.0 * t + 100.0 * t * t) / 60.0
    ripple = 5.0 * np.sin(2 * np.pi * 3.0 * angle)
    write_speed_csv(folder.run_csv("g10_r01"), t, {"flywheel [rpm]": rpm + ripple})
    settings = TrackingSettings(orders=(3.0,))
    assert folder.tracking("g10_r01", settings) is None  # nothing saved yet
    result = load_or_track(folder.run_csv("g10_r01"), settings)
    saved = result.save(folder.tracking_dir() / "g10_r01.json")
    again = folder.tracking("g10_r01", settings)
    assert again is not None and again.tracking == settings
    assert folder.tracking("g10_r01", settings.with_(rpm_step=10.0)) is None
    # load_or_track: the saved result for its settings; other settings track the run again
    reused = load_or_track(folder.run_csv("g10_r01"), settings, saved)
    assert reused.tracking == settings
    other = load_or_track(folder.run_csv("g10_r01"), settings.with_(rpm_step=10.0), saved)
    assert other.tracking.rpm_step == 10.0
    # the tracked 3rd order is the ripple written (peak amplitude 5 rpm, within the window's
    # scalloping and the sweep's smear)
    peak = float(np.nanmax(result.order("flywheel", 3.0).amplitude_rpm))
    assert peak == pytest.approx(5.0, rel=0.01)


def test_exact_writer_gives_back_every_float64_as_savetxt_does(tmp_path):
    """The default writer's shortest round-trip text against numpy.savetxt's %.17g (the second
    method): every value, awkward ones included, reads back as the same float64 bit for bit."""
    rng = np.random.default_rng(29)
    t = 0.25 + np.arange(4000) / 2048.0
    speeds = rng.normal(1200.0, 300.0, 4000) * 10.0 ** rng.integers(-300, 300, 4000)
    speeds[:8] = [np.nan, 5e-324, -0.0, 1e16, 1e22, 0.1, 2048.0 / 3, 123456789012345678.0]
    path = write_speed_csv(tmp_path / "exact.csv", t, {"flywheel [rpm]": speeds})
    text = path.read_text().splitlines()
    assert text[0] == "time [s],flywheel [rpm]"
    back = np.loadtxt(path, delimiter=",", skiprows=1)
    reference = tmp_path / "savetxt.csv"
    np.savetxt(reference, np.column_stack([t, speeds]), delimiter=",", fmt="%.17g")
    old = np.loadtxt(reference, delimiter=",")
    assert np.array_equal(back.view(np.int64), old.view(np.int64))  # bit for bit, NaN included
    assert np.array_equal(back[:, 1].view(np.int64), speeds.view(np.int64))
    assert text[1].split(",")[1] == "nan" and len(text) == 4001
