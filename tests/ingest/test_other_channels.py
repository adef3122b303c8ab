"""Channels of other known quantities (a damper twist in deg, a torque in Nm) are listed once per
file as other channels, not warned about one by one; the speed channel is still the run's."""

import contextlib
import io
import json

import numpy as np

from torsion.cli.main import main


def test_other_known_channels_listed_not_warned(tmp_path):
    rate = 1000.0
    t = np.arange(int(12 * rate)) / rate
    rpm = 700.0 + 100.0 * t  # a run-up, 700 -> 1900 rpm
    twist = 2.0 + 0.5 * np.sin(2 * np.pi * 3 * t)
    torque = 1500.0 + 10.0 * t
    log = tmp_path / "bench.csv"
    rows = np.column_stack([t, rpm, twist, torque])
    header = "time [s],flywheel [rpm],damper_twist [deg],engine_torque [Nm]\n"
    log.write_text(header + "\n".join(",".join(f"{v:.6f}" for v in r) for r in rows) + "\n")
    out = tmp_path / "ingest"
    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        main(["ingest", str(log), "--out", str(out)])
    summary = json.loads((out / "summary.json").read_text())
    entry = summary["files"][0]
    assert entry["other_channels"] == {"damper_twist": "deg", "engine_torque": "Nm"}
    assert entry["speed_channels"] == ["flywheel"]
    assert not [w for w in summary["warnings"] if "damper_twist" in w or "engine_torque" in w]
    assert "other channels (in the log, not used for runs): damper_twist [deg]" in err.getvalue()
