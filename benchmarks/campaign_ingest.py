"""The sample campaign's MCAP ingest against the decode-and-speed floor (issue 29: <= 2x in
time and in peak memory).

Both run in fresh processes, alternately, ``--repeats`` times each; the min of each is printed
(wall time from the process's first import to its end, and its peak resident memory):

- torsion: ``ingest_batch`` of ``sample_data/manifest.toml`` (20 format-2 MCAP logs: pulse
  trains or counter-card edges of five wheels, and the J1939 frames) into a temporary folder,
  as ``torsion ingest`` runs it;
- the floor: the same work done the shortest way numpy allows. Every message of the same logs
  decoded with ``mcap``'s reader (raw chunks by ``np.frombuffer``, JSON CAN frames by
  ``json.loads``); each wheel's edges (pulse trains: the rising crossings of the signal's
  mid-range, refined to a sub-sample time by linear interpolation, as the workbench's edges are;
  counter cards: the edge times as recorded), its speed 60 / (teeth dt) [rpm] at the intervals'
  middles, resampled (``np.interp``) onto the campaign's grid (``speed_rate_hz``, 2048 Hz): the
  same output columns at the same rate; those columns written, one float64 ``.npy`` per log (the
  fastest writer numpy has). Not done by the floor: the envelope-following trigger, dropout and
  extra-pulse repair, tooth-spacing compensation, the cubic resampling, J1939 decoding and
  ``signals.parquet``, run detection, the CSV text and the results folder's journal.
- the libraries' start alone, in a third fresh process per round: what the ingest imports
  (numpy, mcap, pandas with pyarrow, scipy.linalg) and numba with its pulse kernels (edges and
  speed) loaded from the cache by one small pulse train, no work: the part of the ratio that is
  start-up, not ingest.

Run: python benchmarks/campaign_ingest.py [--repeats 5]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
MANIFEST = ROOT / "sample_data" / "manifest.toml"

_OURS = """
import time; t0 = time.perf_counter()
import json, resource, sys
from torsion.ingest.manifest import load_manifest
from torsion.ingest.pipeline import ingest_batch
ingest_batch(load_manifest(sys.argv[1]), sys.argv[2], progress=False)
print(json.dumps({"wall": time.perf_counter() - t0,
                  "rss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024}))
"""

_FLOOR = """
import time; t0 = time.perf_counter()
import json, resource, struct, sys, tomllib
from pathlib import Path
import numpy as np
from mcap.reader import make_reader
manifest, out = Path(sys.argv[1]), Path(sys.argv[2])
out.mkdir(parents=True, exist_ok=True)
spec = tomllib.loads(manifest.read_text())
rate = spec["campaign"]["speed_rate_hz"]
teeth = {s["channel"]: s["teeth"] for s in spec["sensors"]}
sampled, edges_header = struct.Struct("<4sHHQQdd"), struct.Struct("<4sHHQQ")
rpm_points = 0

def crossings(start, rate_hz, x):
    low, high = np.percentile(x[::16], [1.0, 99.0])
    centre = 0.5 * (low + high)
    above = x >= centre
    up = np.flatnonzero(~above[:-1] & above[1:])
    a, b = x[up].astype(np.float64), x[up + 1].astype(np.float64)
    return start + (up + (centre - a) / (b - a)) / rate_hz

for entry in spec["files"]:
    chunks, edges, frames = {}, {}, []
    with open(manifest.parent / entry["path"], "rb") as handle:
        for schema, channel, message in make_reader(handle).iter_messages():
            data = message.data
            if schema.name == "torsion.SampledChunkRaw":
                _, _, kind, _, count, start, rate_hz = sampled.unpack_from(data)
                dtype = "<f4" if kind == 1 else "<f8"
                x = np.frombuffer(data, dtype, count, sampled.size)
                chunks.setdefault(channel.metadata["name"], []).append((start, rate_hz, x))
            elif schema.name == "torsion.EdgeChunkRaw":
                count = edges_header.unpack_from(data)[4]
                t = np.frombuffer(data, "<f8", count, edges_header.size)
                edges.setdefault(channel.metadata["name"], []).append(t)
            else:
                frames.append(json.loads(data))
    times = {n: crossings(p[0][0], p[0][1], np.concatenate([c[2] for c in p]))
             for n, p in chunks.items()}
    times.update({n: np.concatenate(p) for n, p in edges.items()})
    columns = []
    for name, t in times.items():
        rpm = 60.0 / (teeth[name] * np.diff(t))
        grid = np.arange(np.ceil(t[0] * rate), np.floor(t[-1] * rate) + 1) / rate
        columns.append((grid, np.interp(grid, 0.5 * (t[:-1] + t[1:]), rpm)))
        rpm_points += len(grid)
    written = np.concatenate([c for pair in columns for c in pair])
    np.save(out / (Path(entry["path"]).stem + ".npy"), written)
print(json.dumps({"wall": time.perf_counter() - t0, "points": rpm_points,
                  "rss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024}))
"""


_LIBRARIES = """
import time; t0 = time.perf_counter()
import json, resource
import numpy as np
import mcap.reader, pandas, pyarrow.parquet, scipy.linalg
t1 = time.perf_counter()
from torsion.ingest.speed import pulses_to_speed
pulses_to_speed(np.sin(np.arange(20000) * 0.3).astype(np.float32), 51200.0, 10)
print(json.dumps({"wall": time.perf_counter() - t0, "imports": t1 - t0,
                  "rss": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024}))
"""


def _run(code: str, *args: str) -> dict:
    done = subprocess.run(
        [sys.executable, "-c", code, *args], capture_output=True, text=True, check=True
    )
    return json.loads(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    load = os.getloadavg()[0]
    print(f"load average at the start: {load:.1f} on {os.cpu_count()} cores")
    with tempfile.TemporaryDirectory() as tmp:
        _run(_OURS, str(MANIFEST), f"{tmp}/warm")  # kernels compiled, .pyc written
        _run(_FLOOR, str(MANIFEST), f"{tmp}/floor_warm")
        ours, floor, libraries = [], [], []
        for i in range(args.repeats):
            ours.append(_run(_OURS, str(MANIFEST), f"{tmp}/out{i}"))
            floor.append(_run(_FLOOR, str(MANIFEST), f"{tmp}/floor{i}"))
            libraries.append(_run(_LIBRARIES))
    wall, rss = min(r["wall"] for r in ours), min(r["rss"] for r in ours)
    f_wall, f_rss = min(r["wall"] for r in floor), min(r["rss"] for r in floor)
    print(
        f"sample campaign (20 MCAP logs) ingest: torsion {wall:.2f} s, peak {rss / 1e6:.0f} MB; "
        f"floor (mcap decode + numpy edges, rpm at {floor[0]['points']} points of the 2048 Hz "
        f"grid, written as .npy) {f_wall:.2f} s, "
        f"peak {f_rss / 1e6:.0f} MB; ratio {wall / f_wall:.1f}x the time, "
        f"{rss / f_rss:.1f}x the memory (issue 29: <= 2x both; min of {args.repeats} "
        "interleaved fresh processes, imports included)"
    )
    l_wall, l_rss = min(r["wall"] for r in libraries), min(r["rss"] for r in libraries)
    l_imports = min(r["imports"] for r in libraries)
    print(
        f"of it the libraries' start alone (a fresh process importing numpy, mcap, pandas, "
        f"pyarrow.parquet and scipy.linalg: {l_imports:.2f} s; then numba and the pulse kernels "
        f"loaded from the cache by one small pulse train): {l_wall:.2f} s, peak "
        f"{l_rss / 1e6:.0f} MB = {l_wall / f_wall:.1f}x the floor's time, "
        f"{l_rss / f_rss:.1f}x its memory before any work"
    )
    print(f"load average at the end: {os.getloadavg()[0]:.1f}")


if __name__ == "__main__":
    main()
