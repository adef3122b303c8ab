"""Start-up cost of the command line (issue 16, point 3).

Targets: ``torsion track RUN.csv`` <= 0.4 s wall for a 10 s run; ``torsion simulate`` adds
<= 0.3 s to the simulation; no scipy.signal, scipy.optimize or pint where they are not used.

Measured in fresh processes, the median of ``--repeat`` runs, with baselines in the same run:
the bare interpreter (``python -c pass``) and ``import numpy``. The simulation's own cost is
the same ``torsion simulate`` command run a second time inside one process (imports done, the
numba kernel loaded, the preset cached): the CLI overhead is the fresh command's wall time
minus that. Byte-code caching is left on for the measured processes (as on any install) and
every command runs once before it is timed, so the preset cache and ``.pyc`` files exist.

Run: python benchmarks/startup.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

_HERE = Path(__file__).resolve().parent
sys.path[:] = [str(_HERE.parent)] + [p for p in sys.path if Path(p or ".").resolve() != _HERE]

HEAVY = ("pint", "scipy.signal", "scipy.optimize", "scipy.interpolate", "numba")


def _env() -> dict:
    env = dict(os.environ)
    env.pop("PYTHONDONTWRITEBYTECODE", None)
    return env


def wall(argv: list[str], repeat: int) -> float:
    """Median wall time of ``argv`` in a fresh process (after one untimed run)."""
    env = _env()
    subprocess.run(argv, env=env, check=True, capture_output=True)
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        subprocess.run(argv, env=env, check=True, capture_output=True)
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def loaded_modules(code: str) -> dict:
    probe = (
        code + f"\nimport json, sys\nprint(json.dumps({{m: m in sys.modules for m in {HEAVY!r}}}))"
    )
    out = subprocess.run(
        [sys.executable, "-c", probe], env=_env(), check=True, capture_output=True, text=True
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def import_time_us(module: str) -> int:
    """Cumulative ``-X importtime`` of ``module`` (µs)."""
    out = subprocess.run(
        [sys.executable, "-X", "importtime", "-c", f"import {module}"],
        env=_env(),
        check=True,
        capture_output=True,
        text=True,
    )
    for line in out.stderr.splitlines()[::-1]:
        parts = [p.strip() for p in line.split("|")]
        if len(parts) == 3 and parts[2] == module:
            return int(parts[1])
    return -1


def own_imports(argv: list[str], repeat: int) -> tuple[int, float]:
    """The workbench's own modules a fresh command imports and their summed ``-X importtime``
    self times (s; the median over ``repeat`` runs): what is ours of a start-up's imports."""
    totals, count = [], 0
    for _ in range(repeat):
        out = subprocess.run(
            [sys.executable, "-X", "importtime", *argv],
            env=_env(),
            check=True,
            capture_output=True,
            text=True,
        )
        own = []
        for line in out.stderr.splitlines():
            parts = [p.strip() for p in line.removeprefix("import time:").split("|")]
            if len(parts) == 3 and parts[0].isdigit() and parts[2].startswith("torsion"):
                own.append(int(parts[0]))
        totals.append(sum(own) / 1e6)
        count = len(own)
    return count, statistics.median(totals)


SIM_PARTS = """
import json, time
T = time.perf_counter
t0 = T(); import numpy; t1 = T(); import numba; t2 = T()
from numba.core.registry import cpu_target
t3 = T(); cpu_target.target_context.refresh(); t4 = T()
from torsion.model.nonlinear import RPM, Simulator
from torsion.model.params import ParameterSet
sim = Simulator(ParameterSet.preset().with_load("full"), 10)
t5 = T(); sim.initial_state(900 * RPM); t6 = T()
sim.initial_state(900 * RPM); t7 = T()
print(json.dumps({"numpy": t1 - t0, "numba": t2 - t1, "target": t4 - t3,
                  "load": (t6 - t5) - (t7 - t6)}))
"""


def simulate_parts(repeat: int) -> dict:
    """Median, over fresh processes, of what a simulation's start costs before its first step:
    import numpy, import numba beyond it, numba's target initialisation (its lowering
    registries, ``import scipy.linalg`` among them, done once per process before a cached
    kernel can load), and loading the cached integrator itself."""
    runs = []
    for _ in range(repeat):
        out = subprocess.run(
            [sys.executable, "-c", SIM_PARTS],
            env=_env(),
            check=True,
            capture_output=True,
            text=True,
        )
        runs.append(json.loads(out.stdout.strip().splitlines()[-1]))
    return {k: statistics.median(r[k] for r in runs) for k in runs[0]}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    py = sys.executable
    script = Path(py).with_name("torsion")
    torsion = [str(script)] if script.exists() else [py, "-m", "torsion.cli.main"]
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        run_csv = folder / "run10.csv"
        # --force: each timed run writes over the last one's CSV (a measured log otherwise)
        simulate = ["simulate", "--gear", "10", "--end-time", "10", "--force"]
        import torsion.cli.main as cli

        with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(io.StringIO()):
            assert cli.main([*simulate, "--out", str(run_csv)]) == 0
            again = []
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                assert cli.main([*simulate, "--out", str(folder / "warm.csv")]) == 0
                again.append(time.perf_counter() - t0)
            in_process = statistics.median(again)

        bare = wall([py, "-c", "pass"], args.repeat)
        numpy_s = wall([py, "-c", "import numpy"], args.repeat)
        help_s = wall([*torsion, "--help"], args.repeat)
        track_s = wall([*torsion, "track", str(run_csv)], args.repeat)
        # as before issue 16: the tracking's filters and spline from scipy.signal/interpolate
        scipy_track = (
            "import contextlib, io, scipy.signal, scipy.interpolate\n"
            "import torsion.cli.main as m\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            f"    m.main(['track', {str(run_csv)!r}])"
        )
        track_scipy_s = wall([py, "-c", scipy_track], args.repeat)
        # as before this session: numba imported with the Vold-Kalman module
        numba_track = scipy_track.replace("scipy.signal, scipy.interpolate", "numba")
        track_numba_s = wall([py, "-c", numba_track], args.repeat)
        sim_s = wall([*torsion, *simulate, "--out", str(folder / "cli.csv")], args.repeat)
        cli_us = import_time_us("torsion.cli.main")
        own_count, own_s = own_imports(
            ["-m", "torsion.cli.main", *simulate, "--out", str(folder / "own.csv")],
            args.repeat,
        )
        track_mods = loaded_modules(
            "import contextlib, io\nimport torsion.cli.main as m\n"
            "with contextlib.redirect_stdout(io.StringIO()):\n"
            f"    m.main(['track', {str(run_csv)!r}])"
        )
        sim_mods = loaded_modules(
            "import contextlib, io\nimport torsion.cli.main as m\n"
            "with contextlib.redirect_stdout(io.StringIO()), "
            "contextlib.redirect_stderr(io.StringIO()):\n"
            f"    m.main({[*simulate, '--out', str(folder / 'probe.csv')]!r})"
        )
    overhead = sim_s - in_process
    parts = simulate_parts(args.repeat)
    print(
        f"baselines: python -c pass {bare:.3f} s, import numpy {numpy_s:.3f} s; "
        f"load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} cores"
    )
    print(
        f"torsion --help {help_s:.3f} s ({help_s / bare:.1f}x the bare interpreter); "
        f"import torsion.cli.main {cli_us / 1e3:.0f} ms (-X importtime)"
    )
    print(
        f"torsion track RUN.csv (10 s run-up, 5 channels): {track_s:.3f} s wall (target <= 0.4 s; "
        f"{track_s / numpy_s:.1f}x import numpy; with scipy.signal and scipy.interpolate "
        f"imported as before {track_scipy_s:.3f} s, {track_scipy_s / track_s:.2f}x; with numba "
        f"imported as before {track_numba_s:.3f} s, {track_numba_s / track_s:.2f}x); "
        "modules loaded: " + ", ".join(f"{m} {'yes' if v else 'no'}" for m, v in track_mods.items())
    )
    print(
        f"torsion simulate (10 s WOT run-up, 10th gear, CSV): {sim_s:.3f} s wall; the same "
        f"command run again in one process {in_process:.3f} s; CLI overhead {overhead:.3f} s "
        f"(target <= 0.3 s); modules loaded: "
        + ", ".join(f"{m} {'yes' if v else 'no'}" for m, v in sim_mods.items())
    )
    numba_start = parts["numba"] + parts["target"] + parts["load"]
    print(
        f"  of which numba's own start {numba_start:.3f} s (the floor while the kernel is "
        f"numba's): import numba {parts['numba']:.3f} s beyond import numpy "
        f"{parts['numpy']:.3f} s, its target initialisation {parts['target']:.3f} s, the cached "
        f"integrator's load {parts['load']:.3f} s; the CLI overhead without it "
        f"{overhead - numba_start:.3f} s"
    )
    print(
        f"  the workbench's own imports in that command: {own_count} modules, "
        f"{own_s:.3f} s of -X importtime self time (numpy, numba, scipy not counted)"
    )


if __name__ == "__main__":
    main()
