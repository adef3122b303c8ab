"""Strict reading of speed CSVs and ingested runs (real files on disk)."""

from __future__ import annotations

import numpy as np
import pytest
from torsion.ingest.tracking.errors import SpeedFileError
from torsion.ingest.tracking.io import load_run, read_speed_csv


def _write(path, header, rows):
    path.write_text(header + "\n" + "\n".join(",".join(map(str, r)) for r in rows) + "\n")
    return path


def _rows(n=64, rate=1000.0):
    t = np.arange(n) / rate
    return [(f"{ti:.6f}", f"{900 + ti:.4f}", f"{900 - ti:.4f}") for ti in t]


def test_reads_speed_csv_into_a_run(tmp_path):
    p = _write(tmp_path / "run1.csv", "time [s],flywheel [rpm],gearbox_input [rpm]", _rows())
    run = read_speed_csv(p)
    assert run.name == "run1" and run.reference == "flywheel"
    assert run.rate_hz == pytest.approx(1000.0)
    assert list(run.speeds_rpm) == ["flywheel", "gearbox_input"]
    assert run.speeds_rpm["gearbox_input"][1] == pytest.approx(900 - 0.001, abs=1e-4)


def test_rad_per_s_converts_to_rpm(tmp_path):
    rows = [(f"{i / 100:.2f}", "10.0") for i in range(32)]
    run = read_speed_csv(_write(tmp_path / "r.csv", "time [s],flywheel [rad/s]", rows))
    assert run.speeds_rpm["flywheel"][0] == pytest.approx(10 * 60 / (2 * np.pi))


@pytest.mark.parametrize(
    "header, mutate, message",
    [
        (
            "time [s],flywheel,gearbox_input [rpm]",
            None,
            r"line 1, column 2: header 'flywheel' has no unit",
        ),
        (
            "time [s],flywheel [V],gearbox_input [rpm]",
            None,
            r"line 1, column 2: .*'V'; expected rpm",
        ),
        ("t_s,flywheel [rpm],gearbox_input [rpm]", None, r"line 1, column 1"),
        (
            "time [s],flywheel [rpm],gearbox_input [rpm]",
            (5, 2, "abc"),
            r"line 7, column 3: expected a number, found 'abc'",
        ),
        (
            "time [s],flywheel [rpm],gearbox_input [rpm]",
            (9, 1, "nan"),
            r"line 11, column 2: expected a finite number",
        ),
        (
            "time [s],flywheel [rpm],gearbox_input [rpm]",
            (20, 0, "0.001"),
            r"line 22, column 1: time must increase",
        ),
    ],
)
def test_errors_name_file_line_and_column(tmp_path, header, mutate, message):
    rows = [list(r) for r in _rows()]
    if mutate:
        row, col, value = mutate
        rows[row][col] = value
    p = _write(tmp_path / "bad.csv", header, rows)
    with pytest.raises(SpeedFileError, match=message) as info:
        read_speed_csv(p)
    assert "bad.csv" in str(info.value)


def test_short_row_and_non_uniform_time(tmp_path):
    rows = [list(r) for r in _rows()]
    rows[3] = rows[3][:2]
    with pytest.raises(SpeedFileError, match="line 5: expected 3 values, found 2"):
        read_speed_csv(
            _write(tmp_path / "a.csv", "time [s],flywheel [rpm],gearbox_input [rpm]", rows)
        )
    rows = [list(r) for r in _rows()]
    rows[30][0] = "0.0305"
    with pytest.raises(SpeedFileError, match="line 32, column 1: time is not uniformly sampled"):
        read_speed_csv(
            _write(tmp_path / "b.csv", "time [s],flywheel [rpm],gearbox_input [rpm]", rows)
        )


def test_ingested_run_directory(tmp_path):
    (tmp_path / "out" / "runs").mkdir(parents=True)
    _write(tmp_path / "out" / "runs" / "wot_g10.csv", "time [s],flywheel [rpm]", _rows(32)[:])
    # one column of speeds only: cut rows to time + flywheel
    p = tmp_path / "out" / "runs" / "wot_g10.csv"
    p.write_text(
        "time [s],flywheel [rpm]\n"
        + "\n".join(f"{i / 100:.2f},{900 + i}" for i in range(32))
        + "\n"
    )
    assert load_run(tmp_path / "out").name == "wot_g10"
    (tmp_path / "out" / "runs" / "pot_g10.csv").write_text(p.read_text())
    with pytest.raises(SpeedFileError, match="holds 2 runs"):
        load_run(tmp_path / "out")
    with pytest.raises(SpeedFileError, match=r"unknown kind of file .\.bin."):
        (tmp_path / "x.bin").write_bytes(b"\0")
        load_run(tmp_path / "x.bin")


def test_mcap_test_log_round_trip(tmp_path):
    testlog = pytest.importorskip("torsion.ingest.testlog")
    from torsion.ingest.types import SampledChannel, TestLog

    rate = 1000.0
    t = np.arange(2000) / rate
    log = TestLog(
        source="synthetic",
        channels={
            "flywheel": SampledChannel("flywheel", "rpm", 0.0, rate, 900 + 50 * t),
            "gearbox_input": SampledChannel("gearbox_input", "rpm", 0.0, rate, 900 + 50 * t + 1),
            "pickup": SampledChannel("pickup", "V", 0.0, rate, np.sin(t)),
        },
        metadata={"gear": 10},
    )
    path = testlog.write_testlog(tmp_path / "wot.mcap", log)
    run = load_run(path)
    assert sorted(run.speeds_rpm) == ["flywheel", "gearbox_input"]  # the V channel is no speed
    assert run.rate_hz == pytest.approx(rate) and run.reference == "flywheel"
    np.testing.assert_allclose(run.speeds_rpm["gearbox_input"], 901 + 50 * t, rtol=1e-6)
