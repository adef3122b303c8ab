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
    scipy.optimize or numba in the process (numba is imported by the first Vold-Kalman solve;
    the map method has no compiled kernel)."""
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
    assert not (loaded["pint"] or loaded["scipy.signal"] or loaded["scipy.optimize"]), loaded
    assert not loaded["numba"], loaded


def test_vkf_module_loads_numba_only_when_it_solves():
    """Importing the tracking (and its Vold-Kalman module) loads no numba; the first solve does,
    and gives the envelope of a constant-amplitude order (2 rpm peak, the synthetic truth)."""
    loaded = _loaded_after(
        """
        import sys
        import numpy as np
        import torsion.ingest.tracking.track
        from torsion.ingest.tracking.vkf import vold_kalman
        assert "numba" not in sys.modules
        rate = 512.0
        t = np.arange(4096) / rate
        angle = 20.0 * t
        y = 2.0 * np.cos(2 * np.pi * 3.0 * angle)
        env = vold_kalman(y, rate, angle, [3.0], bandwidth_hz=4.0).envelope[0]
        mid = np.abs(env[1000:3000])
        assert np.all(np.abs(mid - 2.0) < 1e-3), (mid.min(), mid.max())
        """
    )
    assert loaded["numba"], loaded


def test_preset_is_cached_resolved_to_si(tmp_path):
    """A second process reads the preset from the cache without pint, and the cached set is the
    one the TOML gives (every key, value, unit and note equal to a fresh parse)."""
    import os

    env = {**os.environ, "TORSION_CACHE_DIR": str(tmp_path / "cache")}
    probe = textwrap.dedent(
        """
        import json, sys
        import numpy as np
        from torsion.model.params import load_parameters
        p = load_parameters()
        rows = [[r["key"], r["si_value"], r["si_unit"], r["unit"], r["source"]] for r in
                [dict(key=q.key, si_value=np.asarray(q.value).tolist(), si_unit=q.si_unit,
                      unit=q.unit, source=q.source) for q in p]]
        print(json.dumps({"pint": "pint" in sys.modules, "rows": rows}))
        """
    )

    def run():
        out = subprocess.run(
            [sys.executable, "-c", probe],
            capture_output=True,
            text=True,
            check=True,
            env=env,
            timeout=120,
        )
        return json.loads(out.stdout.strip().splitlines()[-1])

    first, second = run(), run()
    assert list((tmp_path / "cache").glob("preset-*.pickle"))
    assert not second["pint"]  # read from the cache
    assert second["rows"] == first["rows"]
    from torsion.model.params import ParameterSet

    fresh = ParameterSet.from_toml(ParameterSet.preset().origin)
    expected = [[q.key, np.asarray(q.value).tolist(), q.si_unit, q.unit, q.source] for q in fresh]
    assert second["rows"] == expected


def test_modal_command_imports_no_scipy_optimize_or_pint():
    """`torsion modes`: the damper's operating twist is found by torsion.numerics.brentq (scipy's
    algorithm) and the preset comes from the cache: no scipy.optimize, no pint."""
    from torsion.model.params import load_parameters

    load_parameters()  # the first reading of the preset (here) writes the cache
    loaded = _loaded_after(
        """
        import contextlib, io
        import torsion.cli.main as m
        with contextlib.redirect_stdout(io.StringIO()):
            assert m.main(["modes", "--gear", "10"]) == 0
        """
    )
    assert not loaded["scipy.optimize"] and not loaded["pint"], loaded
