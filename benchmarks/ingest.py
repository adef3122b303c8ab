"""Benchmark: pulse trains → speed for a 10 s, 5-channel, 51.2 kHz run.

Prints the time of the workbench's path (numba edge kernel + vectorized speed) and the ratio
against a baseline measured in the same run: a plain per-sample Python Schmitt trigger with a
per-edge Python speed loop, timed on a 0.5 s slice and scaled to the full length.

Run: ``python benchmarks/ingest.py [--seconds 10] [--channels 5]``. The issue asks for at most
0.5 s for the whole run (2.56 M samples).

``--candump-mb N`` (default 40; 0 skips it) also prints the peak memory (maximum resident set
size, from ``wait4``) of ``torsion ingest`` on a generated candump log of about N MB, with its
ratio to the file size, against the floor of a process that only imports what ingest imports,
measured in the same run (issue 15: CAN ingest held about 14x the file size).
"""

from __future__ import annotations

import argparse
import sys
import time
from itertools import pairwise
from pathlib import Path

import numpy as np

# This file is named like the package: run as a script, its own folder would shadow ``ingest``.
sys.path[0] = str(Path(__file__).resolve().parents[1])


def pulse_train(rate_hz: float, seconds: float, teeth: int, rpm0: float, rpm1: float, seed: int):
    t = np.arange(int(rate_hz * seconds)) / rate_hz
    rpm = rpm0 + (rpm1 - rpm0) * t / seconds
    angle = np.cumsum(rpm) / rate_hz * 2 * np.pi / 60
    noise = 0.01 * np.random.default_rng(seed).standard_normal(len(t))
    return (np.sin(teeth * angle) + noise).astype(np.float32)


def baseline(signal: np.ndarray, rate_hz: float, teeth: int) -> np.ndarray:
    """The naive way: a Python loop per sample, then a Python loop per edge."""
    edges, armed, previous, crossing = [], False, float(signal[0]), None
    for i, value in enumerate(signal.tolist()):
        if previous < 0.0 <= value:
            crossing = i - 1 + (0.0 - previous) / (value - previous)
        if armed and value >= 0.2:
            armed = False
            if crossing is not None:
                edges.append(crossing / rate_hz)
        elif value <= -0.2:
            armed = True
        previous = value
    return np.array([60.0 / teeth / (b - a) for a, b in pairwise(edges)])


def main() -> None:
    from torsion.ingest.speed import pulses_to_speed

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--channels", type=int, default=5)
    parser.add_argument("--rate", type=float, default=51200.0)
    parser.add_argument("--candump-mb", type=float, default=40.0)
    args = parser.parse_args()
    if args.candump_mb > 0:
        candump_memory(args.candump_mb)
    plan = [(120, 800, 2200), (60, 800, 2200), (60, 200, 700), (40, 70, 250), (40, 70, 250)]
    plan = (plan * (args.channels // len(plan) + 1))[: args.channels]
    signals = [pulse_train(args.rate, args.seconds, *p, seed=i) for i, p in enumerate(plan)]
    samples = sum(len(s) for s in signals)

    start = time.perf_counter()
    pulses_to_speed(signals[0][:51200], args.rate, plan[0][0])  # compile / load the numba cache
    warm_up = time.perf_counter() - start

    start = time.perf_counter()
    for signal, (teeth, _, _) in zip(signals, plan, strict=True):
        pulses_to_speed(signal, args.rate, teeth, out_rate_hz=4096)
    workbench = time.perf_counter() - start

    slice_samples = int(0.5 * args.rate)
    start = time.perf_counter()
    for signal, (teeth, _, _) in zip(signals, plan, strict=True):
        baseline(signal[:slice_samples], args.rate, teeth)
    naive = (time.perf_counter() - start) * len(signals[0]) / slice_samples

    print(
        f"pulses -> speed: {args.channels} channels x {len(signals[0]):,} samples "
        f"({samples / 1e6:.2f} M samples, {args.seconds:g} s at {args.rate:g} Hz)"
    )
    print(
        f"  workbench: {workbench:.3f} s ({samples / workbench / 1e6:.0f} M samples/s), "
        f"first call incl. numba cache load {warm_up:.2f} s"
    )
    print(f"  baseline (Python per-sample loop, scaled from 0.5 s): {naive:.2f} s")
    print(
        f"  speed-up: {naive / workbench:.0f}x; target <= 0.5 s: "
        f"{'met' if workbench <= 0.5 else 'NOT met'}"
    )


def _peak_rss(cmd: list[str]) -> float:
    """Maximum resident set size [bytes] of one child process (``wait4``'s rusage)."""
    import os
    import subprocess

    child = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    _, status, usage = os.wait4(child.pid, 0)
    if status:
        raise SystemExit(f"{' '.join(cmd)} failed ({status})")
    return usage.ru_maxrss * 1024.0


def candump_memory(megabytes: float) -> None:
    import tempfile

    with tempfile.TemporaryDirectory() as folder:
        log = Path(folder) / "large.log"
        # candump -L lines at 1 ms, about 44 bytes a line: EEC1 (engine speed ramping 700 to
        # 2100 rpm and back every 60 s) and ETC2 (10th gear), as a truck's bus carries them
        lines = int(megabytes * 1e6 / 44)
        etc2 = bytes([135, 0xFF, 0xFF, 135, 0xFF, 0xFF, 0xFF, 0xFF]).hex().upper()
        with open(log, "w") as handle:
            t0 = 1_600_000_000.0
            block = 100_000
            for first in range(0, lines, block):
                index = first + np.arange(min(block, lines - first))
                t = t0 + index * 1e-3
                phase = (index * 1e-3) % 60.0
                rpm = 700 + 1400 * np.minimum(phase, 60 - phase) / 30
                raw = (rpm / 0.125).astype(np.int64)
                handle.writelines(
                    f"({ti:.6f}) can0 0CF00400#FF7D7D{r & 0xFF:02X}{r >> 8:02X}FFFFFF\n"
                    if i % 2
                    else f"({ti:.6f}) can0 18F00503#{etc2}\n"
                    for ti, i, r in zip(t, index, raw, strict=True)
                )
        size = log.stat().st_size
        python = sys.executable
        floor = _peak_rss(
            [
                python,
                "-c",
                "import pandas, can, cantools, torsion.ingest.pipeline, "
                "torsion.ingest.j1939, torsion.ingest.canlogs",
            ]
        )
        start = time.perf_counter()
        peak = _peak_rss(
            [
                python,
                "-m",
                "torsion.cli.main",
                "ingest",
                str(log),
                "--out",
                str(Path(folder) / "out"),
                "--quiet",
            ]
        )
        seconds = time.perf_counter() - start
    print(f"candump ingest: {size / 1e6:.1f} MB file, {lines:,} frames, {seconds:.1f} s")
    print(
        f"  peak memory {peak / 1e6:.0f} MB = {peak / size:.1f}x the file size; above the "
        f"import floor ({floor / 1e6:.0f} MB): {(peak - floor) / 1e6:.0f} MB = "
        f"{(peak - floor) / size:.1f}x the file size"
    )


if __name__ == "__main__":
    main()
