"""Reading a 300 s pulse test log: the raw binary payload (format version 2) against the JSON
payload of format version 1 (base64 samples in JSON), both written by this run.

Target (issue 16): reading the 300 s pulse MCAP at least 3x faster than with the JSON payload.
The log: five magnetic-pickup channels at 51.2 kHz (the simulated test system's), written
streamed with ``TestLogWriter`` (so the benchmark's own memory stays bounded while writing).

Run: python benchmarks/testlog.py [seconds]
"""

from __future__ import annotations

import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from torsion.ingest.testlog import TestLogWriter, read_testlog

RATE = 51_200.0
PLACES = {"flywheel": 132, "gearbox_input": 60, "gearbox_output": 128, "middle_axle": 128,
          "rear_axle": 128}  # fmt: skip


def write(path: Path, seconds: float, payload: str) -> float:
    channels = {p: ("V", RATE, 0.0, {"location": p, "teeth": z}) for p, z in PLACES.items()}
    t0 = time.perf_counter()
    with TestLogWriter(path, {"source": "benchmark"}, channels, payload=payload) as writer:
        block = int(RATE)
        for first in range(0, int(seconds * RATE), block):
            t = (first + np.arange(block)) / RATE
            speed = 70.0 + 5.0 * t / seconds  # rad/s, a slow run-up
            angle = speed * t
            for place, teeth in PLACES.items():
                volts = (speed / 104.7) * np.sin(teeth * angle)
                writer.append(place, volts.astype(np.float32))
    return time.perf_counter() - t0


def main() -> None:
    seconds = float(sys.argv[1]) if len(sys.argv) > 1 else 300.0
    with tempfile.TemporaryDirectory() as folder:
        paths = {p: Path(folder) / f"{p}.mcap" for p in ("json", "raw")}
        writes = {p: write(path, seconds, p) for p, path in paths.items()}
        reads = {}
        for payload, path in paths.items():
            best = np.inf
            for _ in range(2):
                t0 = time.perf_counter()
                log = read_testlog(path)
                best = min(best, time.perf_counter() - t0)
                samples = sum(len(c.data) for c in log.channels.values())
                del log
            reads[payload] = best
        sizes = {p: path.stat().st_size / 1e6 for p, path in paths.items()}
    print(
        f"{seconds:.0f} s pulse test log, {len(PLACES)} channels at 51.2 kHz "
        f"({samples / 1e6:.1f} M "
        f"samples): read JSON payload {reads['json']:.2f} s ({sizes['json']:.0f} MB), raw payload "
        f"{reads['raw']:.2f} s ({sizes['raw']:.0f} MB): {reads['json'] / reads['raw']:.1f}x faster "
        f"(target >= 3x); write {writes['json']:.2f} s / {writes['raw']:.2f} s"
    )


if __name__ == "__main__":
    main()
