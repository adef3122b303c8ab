"""``torsion track`` through the real command line (files on disk, JSON, PNG)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

import torsion.cli.main

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def speed_csv(tmp_path_factory, make_run):
    run, _ = make_run(1.0)
    path = tmp_path_factory.mktemp("track") / "wot.csv"
    names = list(run.speeds_rpm)
    with path.open("w") as f:
        f.write("time [s]," + ",".join(f"{n} [rpm]" for n in names) + "\n")
        np.savetxt(
            f,
            np.column_stack([run.time_s] + [run.speeds_rpm[n] for n in names]),
            delimiter=",",
            fmt="%.7f",
        )
    return path


@pytest.mark.parametrize("method, tolerance", [("vkf", 0.02), ("map", 0.05)])
def test_track_writes_the_json_layout(speed_csv, tmp_path, capsys, method, tolerance, truth):
    out = tmp_path / "res" / "track.json"
    rc = torsion.cli.main.main(
        ["track", str(speed_csv), "--orders", "3", "--method", method, "--json", str(out)]
    )
    assert rc == 0
    printed = capsys.readouterr().out
    assert "gearbox_input" in printed and "critical [rpm]" in printed
    d = json.loads(out.read_text())
    o3 = d["channels"]["gearbox_input"]["orders"]["3"]
    assert d["reference"] == "flywheel" and o3["method"] == method
    assert o3["peak_amplitude_rpm"] == pytest.approx(truth.peak_rpm, rel=tolerance)
    assert o3["critical_rpm"] == pytest.approx(truth.critical_rpm, abs=10)
    assert not list(out.parent.glob(".*tmp"))  # atomic write leaves no temporary behind


def test_plots_and_channel_selection(speed_csv, tmp_path):
    rc = torsion.cli.main.main(
        [
            "track",
            str(speed_csv),
            "--channels",
            "gearbox_input",
            "--plot",
            str(tmp_path / "plots"),
            "--natural-frequencies",
            "42.1",
            "--amplitude",
            "rms",
        ]
    )
    assert rc == 0
    pngs = sorted(p.name for p in (tmp_path / "plots").glob("*.png"))
    assert "gearbox_input_frequency_map.png" in pngs and "order_3_cut.png" in pngs
    assert all((tmp_path / "plots" / p).read_bytes()[:4] == b"\x89PNG" for p in pngs)


def test_user_error_is_one_line_without_traceback(speed_csv, capsys):
    rc = torsion.cli.main.main(["track", str(speed_csv), "--channels", "rear_axle"])
    err = capsys.readouterr().err
    assert rc == 2 and "rear_axle" in err and "Traceback" not in err
    rc = torsion.cli.main.main(["track", str(speed_csv), "--orders", "3,x"])
    assert rc == 2 and "--orders" in capsys.readouterr().err


def test_registration_imports_nothing_heavy():
    code = (
        "import sys, argparse; import torsion.cli.track as c; "
        "c.register(argparse.ArgumentParser().add_subparsers()); "
        "print(sorted(m for m in ('numpy', 'scipy', 'matplotlib') if m in sys.modules))"
    )
    out = subprocess.run(
        [sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True
    ).stdout.strip()
    assert out == "[]"
