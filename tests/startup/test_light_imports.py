"""Light start-up (issue 16): the command line and the tracking path import no scipy.signal,
no scipy.optimize and no pint. Checked on sys.modules of a fresh interpreter (a subprocess), so
what earlier tests imported does not count."""

from __future__ import annotations

import json
import subprocess
import sys
import textwrap

import numpy as np

HEAVY = ("pint", "scipy.signal", "scipy.optimize", "scipy.interpolate", "numba")


def _loaded_after(code: str) -> dict:
    probe = textwrap.dedent(code) + textwrap.dedent(
        f"""
        import json, sys
        print(json.dumps({{m: m in sys.modules for m in {HEAVY!r}}}))
        """
    )
    out = subprocess.run(
        [sys.executable, "-c", probe], capture_output=True, text=True, check=True, timeout=120
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_command_line_module_imports_nothing_heavy():
    loaded = _loaded_after("import torsion.cli.main")
    assert not any(loaded.values()), loaded


def test_parsing_every_command_imports_nothing_heavy():
    loaded = _loaded_after(
        """
        import torsion.cli.main as m
        m.build_parser().parse_args(["track", "run.csv"])
        """
    )
    assert not any(loaded.values()), loaded


def test_tracking_a_speed_csv_imports_no_pint_scipy_signal_or_optimize(tmp_path):
    """`torsion track RUN.csv`: read, track (map), print — without pint, scipy.signal,
    scipy.optimize, scipy.interpolate or numba in the process."""
    rate, seconds = 1024.0, 8.0
    t = np.arange(int(rate * seconds)) / rate
    rpm = 700.0 + 100.0 * t
    angle = np.cumsum(rpm / 60.0) / rate
    lines = ["time [s],flywheel [rpm],gearbox_input [rpm]"]
    for ti, r, a in zip(t, rpm, angle, strict=True):
        fluct = 2.0 * np.sin(2 * np.pi * 3.0 * a)
        lines.append(f"{ti:.6f},{r + fluct:.5f},{r + 3.0 * fluct:.5f}")
    run = tmp_path / "run.csv"
    run.write_text("\n".join(lines) + "\n", encoding="utf-8")
    loaded = _loaded_after(
        f"""
        import contextlib, io
        import torsion.cli.main as m
        with contextlib.redirect_stdout(io.StringIO()):
            code = m.main(["track", {str(run)!r}])
        assert code == 0, code
        """
    )
    assert not any(loaded.values()), loaded
