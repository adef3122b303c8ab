"""Cold compile time of the numba kernels the demo uses (issue 16, goal A of its third session).

For each entry point -- the simulation run-up (``model.nonlinear_kernel.integrate`` and the
element/engine functions it calls), the pulse edge detectors (``ingest.speed``, fixed and
adaptive thresholds, float32 and float64 samples: the pulse emulation's consumer) and the
Vold-Kalman solver (``ingest.tracking.vkf``) -- a fresh process with an empty
``NUMBA_CACHE_DIR`` runs :func:`torsion.workflow.warm.warm_kernels` for that group alone (cold:
compile and write the cache), then a second fresh process with the now filled cache does the
same (warm: load it). Both are timed inside the child (wall and CPU of the group's first call,
after the imports), so the interpreter's start is not in either figure. Printed per entry
point: cold and warm wall and CPU, their ratio, the number of compiled functions and
signatures, and the cache's files and size; then the total of the demo's entry points.

CPU times are printed beside wall times because the machine is shared: the CPU figure is the
steadier. Before this session (same machine, idle): 19.4 s wall cold for a 10 s run-up,
1.7 s warm, 18.3 s CPU of compile in a loaded run.

Run: python benchmarks/compile.py [--only simulate,edges,tracking]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

_HERE = Path(__file__).resolve().parent
sys.path[:] = [str(_HERE.parent)] + [p for p in sys.path if Path(p or ".").resolve() != _HERE]

GROUPS = ("simulate", "edges", "tracking")
LABELS = {
    "simulate": "simulate run-up (integrate + elements + engine)",
    "edges": "pulse edges (Schmitt / adaptive, float32 + float64)",
    "tracking": "Vold-Kalman (banded Cholesky)",
}

CHILD = """
import json, sys, time
from numba.core import event

compiled = {}


class Listener(event.Listener):
    def on_start(self, ev):
        pass

    def on_end(self, ev):
        d = ev.data["dispatcher"]
        name = d.py_func.__module__ + "." + d.py_func.__qualname__
        if name.startswith(("torsion.", "torsion_kernel_")):  # the generated kernels too
            compiled[name] = compiled.get(name, 0) + 1


event.register("numba:compile", Listener())
from torsion.workflow.warm import warm_kernels

group = sys.argv[1]
t0, c0 = time.perf_counter(), time.process_time()
warm_kernels((group,))
print(json.dumps({"wall": time.perf_counter() - t0, "cpu": time.process_time() - c0,
                  "compiled": compiled}))
"""


def run_group(group: str, cache: str) -> dict:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache)
    out = subprocess.run(
        [sys.executable, "-c", CHILD, group], env=env, check=True, capture_output=True, text=True
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def cache_files(cache: str) -> tuple[int, int, int]:
    """(functions' index files, compiled-object files, total bytes) in a numba cache folder."""
    index = objects = size = 0
    for path in Path(cache).rglob("*"):
        if path.suffix == ".nbi":
            index += 1
        elif path.suffix == ".nbc":
            objects += 1
        if path.is_file():
            size += path.stat().st_size
    return index, objects, size


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", default=",".join(GROUPS))
    args = parser.parse_args()
    groups = [g for g in args.only.split(",") if g]
    totals = {"cold_wall": 0.0, "cold_cpu": 0.0, "warm_wall": 0.0, "warm_cpu": 0.0}
    for group in groups:
        with tempfile.TemporaryDirectory() as cache:
            cold = run_group(group, cache)
            index, objects, size = cache_files(cache)
            warm = run_group(group, cache)
        functions = len(cold["compiled"])
        signatures = sum(cold["compiled"].values())
        several = {k.rsplit(".", 1)[-1]: v for k, v in cold["compiled"].items() if v > 1}
        print(
            f"{LABELS[group]}: cold {cold['wall']:.2f} s wall, {cold['cpu']:.2f} s CPU; warm "
            f"{warm['wall']:.2f} s wall, {warm['cpu']:.2f} s CPU; cold/warm "
            f"{cold['cpu'] / max(warm['cpu'], 1e-9):.0f}x CPU; {functions} functions, "
            f"{signatures} signatures"
            + (f" (more than one: {several})" if several else "")
            + f"; cache {index} index + {objects} object files, {size / 1e3:.0f} kB"
        )
        totals["cold_wall"] += cold["wall"]
        totals["cold_cpu"] += cold["cpu"]
        totals["warm_wall"] += warm["wall"]
        totals["warm_cpu"] += warm["cpu"]
    print(
        f"total of the demo's entry points: cold {totals['cold_wall']:.2f} s wall, "
        f"{totals['cold_cpu']:.2f} s CPU; warm {totals['warm_wall']:.2f} s wall, "
        f"{totals['warm_cpu']:.2f} s CPU (each warm figure includes numba's own start, "
        f"~0.35 s of target initialisation); load average {os.getloadavg()[0]:.1f} on "
        f"{os.cpu_count()} cores"
    )


if __name__ == "__main__":
    main()
