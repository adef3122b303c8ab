"""Benchmark: pulse trains → speed for a 10 s, 5-channel, 51.2 kHz run.

Prints the time of the workbench's path (numba edge kernel + vectorized speed) and the ratio
against a baseline measured in the same run: a plain per-sample Python Schmitt trigger with a
per-edge Python speed loop, timed on a 0.5 s slice and scaled to the full length.

Run: ``python benchmarks/ingest.py [--seconds 10] [--channels 5] [--repeats 15] [--steps]``. The
issue asks for at most 0.5 s for the whole run (2.56 M samples).

It also prints one channel's pulses -> speed (10 s at 51.2 kHz, 120 teeth, 800 -> 2200 rpm)
against a numpy floor measured in the same run, min of ``--repeats`` interleaved calls (issue 29:
within 2x; ``--steps`` adds the time of each step, interleaved with the floor). The floor does
the same work the shortest way: the rising crossings of the signal's
mid-range refined to a sub-sample time by linear interpolation (the workbench's edge time), the
speed 60 / (teeth dt) [rpm] at the intervals' middles, resampled by ``np.interp`` onto the same
output grid (the same rate the workbench chose). What the floor leaves out: the
envelope-following trigger, dropout and extra-pulse repair, tooth-spacing compensation, the
fourth-order cell-average correction and the cubic spline, the diagnostics.

``--candump-mb N`` (default 200; 0 skips it) also prints the peak memory (maximum resident set
size, from ``wait4``) of a CAN ingest (``ingest_batch``, streamed in ``--chunk-frames`` chunks)
of a generated candump log of about N MB, with its ratio to the file size and to the largest
chunk (its frames and signals tables in memory), above the floor of the same ingest of a 3 MB
log; the baseline, measured in the same run on a ``--baseline-mb`` log, is the same ingest as
one whole-file chunk (issue 15: CAN ingest held 14-28x the file size). Issue 15's target: under
3x the largest chunk, and a 1 GB candump (``--candump-mb 1000``) within 2 GB.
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


def numpy_floor(signal: np.ndarray, rate_hz: float, teeth: int, out_rate_hz: float):
    """Pulses -> speed the shortest numpy way: interpolated rising crossings of the mid-range,
    60 / (teeth dt) at the intervals' middles, linear resampling onto ``out_rate_hz``'s grid."""
    low, high = np.percentile(signal[::16], [1.0, 99.0])
    centre = 0.5 * (low + high)
    above = signal >= centre
    up = np.flatnonzero(~above[:-1] & above[1:])
    a, b = signal[up].astype(np.float64), signal[up + 1].astype(np.float64)
    t = (up + (centre - a) / (b - a)) / rate_hz
    rpm = 60.0 / (teeth * np.diff(t))
    grid = np.arange(np.ceil(t[0] * out_rate_hz), np.floor(t[-1] * out_rate_hz) + 1) / out_rate_hz
    return grid, np.interp(grid, 0.5 * (t[:-1] + t[1:]), rpm)


def one_channel_ratio(rate_hz: float, seconds: float, repeats: int) -> None:
    """One channel's pulses -> speed against :func:`numpy_floor`, min of interleaved calls."""
    import os

    from torsion.ingest.speed import pulses_to_speed

    teeth = 120
    signal = pulse_train(rate_hz, seconds, teeth, 800, 2200, seed=29)
    result = pulses_to_speed(signal, rate_hz, teeth)  # warm: numba cache loaded
    grid, floor_rpm = numpy_floor(signal, rate_hz, teeth, result.rate_hz)
    ours, floor = [], []  # (wall, CPU) of each call
    for _ in range(repeats):
        ours.append(_timed(lambda: pulses_to_speed(signal, rate_hz, teeth)))
        floor.append(_timed(lambda: numpy_floor(signal, rate_hz, teeth, result.rate_hz)))
    inside = (grid >= result.time_s[0]) & (grid <= result.time_s[-1])
    common = np.interp(grid[inside], result.time_s, result.speed_rpm)
    differs = np.max(np.abs(common - floor_rpm[inside]))
    wall, cpu = (min(t[0] for t in ours), min(t[1] for t in ours))
    floor_wall, floor_cpu = (min(t[0] for t in floor), min(t[1] for t in floor))
    print(
        f"pulses -> speed, one channel, {seconds:g} s at {rate_hz:g} Hz ({len(signal):,} samples, "
        f"{teeth} teeth): torsion {wall * 1e3:.2f} ms (edge refinement, repair, tooth-spacing "
        f"compensation, cubic resampling, diagnostics); numpy floor {floor_wall * 1e3:.2f} ms "
        f"(interpolated crossings, rpm, linear resampling onto the same {result.rate_hz:g} Hz "
        f"grid, {len(grid):,} points); ratio {wall / floor_wall:.1f}x (issue 29: <= 2x; min "
        f"of {repeats} interleaved; load average {os.getloadavg()[0]:.1f}); the two speeds differ "
        f"by at most {differs:.2f} rpm"
    )
    print(
        f"  the same calls' CPU time (the thread's, which a loaded machine's preemptions do not "
        f"count): torsion {cpu * 1e3:.2f} ms, floor {floor_cpu * 1e3:.2f} ms, ratio "
        f"{cpu / floor_cpu:.2f}x"
    )


def _timed(call) -> tuple[float, float]:
    """Wall and thread CPU time [s] of ``call()``."""
    wall, cpu = time.perf_counter(), time.thread_time()
    call()
    return time.perf_counter() - wall, time.thread_time() - cpu


def step_table(rate_hz: float, seconds: float, repeats: int) -> None:
    """The one channel's pulses -> speed step by step (min of ``repeats`` calls each), with
    the floor of the same run: where the ratio's remainder goes."""
    import os

    from torsion.ingest import speed
    from torsion.ingest.diagnostics import timing_snr_db
    from torsion.ingest.edge_repair import _repair_edges
    from torsion.ingest.edges import EdgeDetector, detect_edges
    from torsion.ingest.tooth_spacing import estimate_tooth_spacing

    teeth = 120
    signal = pulse_train(rate_hz, seconds, teeth, 800, 2200, seed=29)
    result = speed.pulses_to_speed(signal, rate_hz, teeth)
    edges = detect_edges(signal, rate_hz)
    times, spacing = result.edge_times_s, result.tooth_spacing

    def trigger():
        detector = EdgeDetector(rate_hz, refine=False)
        detector.feed(signal)
        return detector.edge_times_s()

    steps = {
        "numpy floor (the whole of its work)": lambda: numpy_floor(
            signal, rate_hz, teeth, result.rate_hz
        ),
        "pulses -> speed (the whole)": lambda: speed.pulses_to_speed(signal, rate_hz, teeth),
        "edges: the envelope-following trigger alone": trigger,
        "edges: trigger + flank refinement": lambda: detect_edges(signal, rate_hz),
        "edges -> speed (the whole)": lambda: speed.edges_to_speed(edges, teeth),
        "  repair (running median, spread, runs)": lambda: _repair_edges(edges, None, 4, 9),
        "  tooth-spacing estimate": lambda: estimate_tooth_spacing(times, teeth),
        "  resampling (point speeds, spline, grid, rpm)": lambda: speed._resampled_speed(
            times, teeth, spacing, [], speed.SpeedSettings(), 0.0
        ),
        "  timing SNR (diagnostics)": lambda: timing_snr_db(times, teeth, spacing),
    }
    wall, cpu = dict.fromkeys(steps, np.inf), dict.fromkeys(steps, np.inf)
    for _ in range(repeats):  # interleaved: every step once per round
        for name, step in steps.items():
            w, c = _timed(step)
            wall[name], cpu[name] = min(wall[name], w), min(cpu[name], c)
    floor = "numpy floor (the whole of its work)"
    print(
        f"steps, min of {repeats} interleaved rounds (load average {os.getloadavg()[0]:.1f}), "
        "wall and thread CPU time:"
    )
    for name in steps:
        print(
            f"  {name:48s} {wall[name] * 1e3:6.3f} ms {wall[name] / wall[floor]:5.2f}x | CPU "
            f"{cpu[name] * 1e3:6.3f} ms {cpu[name] / cpu[floor]:5.2f}x the floor"
        )


def main() -> None:
    from torsion.ingest.speed import pulses_to_speed

    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--channels", type=int, default=5)
    parser.add_argument("--rate", type=float, default=51200.0)
    parser.add_argument("--candump-mb", type=float, default=200.0)
    parser.add_argument("--chunk-frames", type=int, default=0, help="0: the default chunk")
    parser.add_argument("--baseline-mb", type=float, default=20.0)
    parser.add_argument("--repeats", type=int, default=15, help="interleaved calls of the ratio")
    parser.add_argument("--steps", action="store_true", help="also the per-step table")
    args = parser.parse_args()
    one_channel_ratio(args.rate, args.seconds, args.repeats)
    if args.steps:
        step_table(args.rate, args.seconds, args.repeats)
    if args.candump_mb > 0:
        candump_memory(args.candump_mb, args.chunk_frames, args.baseline_mb)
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

    child = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    _, status, usage = os.wait4(child.pid, 0)
    if status:
        raise SystemExit(f"{' '.join(cmd)} failed ({status}): {child.stderr.read().decode()}")
    return usage.ru_maxrss * 1024.0


def write_candump(path: Path, megabytes: float) -> int:
    """A candump ``-L`` log of about ``megabytes`` MB as a truck's J1939 bus carries it: 1000
    frames/s, EEC1 (engine speed ramping 700 to 2100 rpm and back every 60 s), EEC2 (pedal),
    ETC1, CCVS1 at 100 Hz, ETC2 (10th gear) at 10 Hz, the rest proprietary frames the DBC does
    not know. Returns the number of frames."""
    lines = int(megabytes * 1e6 / 44)
    etc2 = bytes([135, 0xFF, 0xFF, 135, 0xFF, 0xFF, 0xFF, 0xFF]).hex().upper()
    fixed = {
        1: f"0CF00300#FF{80:02X}FFFFFFFFFFFF",  # EEC2, pedal 32 %
        2: "0CF00203#FFFFFFFFFFFFFFFF",  # ETC1
        3: "18FEF100#FF0032FFFFFFFFFF",  # CCVS1, 50 km/h
    }
    with open(path, "w") as handle:
        t0 = 1_600_000_000.0
        block = 100_000
        for first in range(0, lines, block):
            index = first + np.arange(min(block, lines - first))
            t = t0 + index * 1e-3
            phase = (index * 1e-3) % 60.0
            rpm = 700 + 1400 * np.minimum(phase, 60 - phase) / 30
            raw = (rpm / 0.125).astype(np.int64)
            out = []
            for ti, i, r in zip(t.tolist(), index.tolist(), raw.tolist(), strict=True):
                slot = i % 10
                if slot == 0:
                    body = f"0CF00400#FF7D7D{r & 0xFF:02X}{r >> 8:02X}FFFFFF"
                elif slot in fixed:
                    body = fixed[slot]
                elif slot == 9 and i % 100 == 9:
                    body = f"18F00503#{etc2}"
                else:
                    body = f"18FF{slot:02X}21#{(i * 2654435761) & 0xFFFFFFFFFFFFFFFF:016X}"
                out.append(f"({ti:.6f}) can0 {body}\n")
            handle.writelines(out)
    return lines


_INGEST = (
    "import sys, json; from torsion.ingest.manifest import manifest_from_files; "
    "from torsion.ingest.pipeline import ingest_batch; "
    "s = ingest_batch(manifest_from_files([sys.argv[1]]), sys.argv[2], progress=False, "
    "chunk_frames=int(sys.argv[3])); "
    "open(sys.argv[4], 'w').write(json.dumps(s['files'][0]['chunks']))"
)


def _ingest_peak(log: Path, out: Path, chunk_frames: int) -> tuple[float, float, dict]:
    import json

    note = out.with_suffix(".json")
    start = time.perf_counter()
    peak = _peak_rss(
        [sys.executable, "-c", _INGEST, str(log), str(out), str(chunk_frames), str(note)]
    )
    chunks = json.loads(note.read_text())
    return peak, time.perf_counter() - start, chunks


def candump_memory(megabytes: float, chunk_frames: int, baseline_mb: float) -> None:
    import tempfile

    from torsion.ingest.canlogs import DEFAULT_CHUNK_FRAMES

    chunk_frames = chunk_frames or DEFAULT_CHUNK_FRAMES
    with tempfile.TemporaryDirectory() as folder:
        folder = Path(folder)
        # the floor: the same ingest of a 72 s log holding one run (imports, DBC, the run
        # detection's and CSV writer's fixed costs)
        tiny = folder / "tiny.log"
        write_candump(tiny, 3.2)
        floor, _, _ = _ingest_peak(tiny, folder / "tiny", chunk_frames)
        small = folder / "small.log"
        small_frames = write_candump(small, baseline_mb)
        small_size = small.stat().st_size
        whole, whole_s, _ = _ingest_peak(small, folder / "whole", 10**12)
        chunked_small, _, _ = _ingest_peak(small, folder / "chunked_small", chunk_frames)

        log = folder / "large.log"
        frames = write_candump(log, megabytes)
        size = log.stat().st_size
        peak, seconds, chunks = _ingest_peak(log, folder / "out", chunk_frames)
    largest = chunks["largest_bytes"]
    print(
        f"candump ingest, streamed in chunks of {chunk_frames:,} frames: {size / 1e6:.0f} MB "
        f"file, {frames:,} frames, {chunks['count']} chunks, {seconds:.1f} s"
    )
    print(
        f"  peak memory {peak / 1e6:.0f} MB = {peak / size:.2f}x the file size; above the floor "
        f"(the same ingest of a 3 MB log: {floor / 1e6:.0f} MB): {(peak - floor) / 1e6:.0f} MB = "
        f"{(peak - floor) / size:.2f}x the file size, {(peak - floor) / largest:.2f}x the largest "
        f"chunk ({largest / 1e6:.0f} MB of frames + signals in memory; target < 3x)"
    )
    print(
        f"  baseline, the same ingest as one whole-file chunk on a {small_size / 1e6:.0f} MB log "
        f"({small_frames:,} frames, {whole_s:.1f} s): peak {whole / 1e6:.0f} MB, above the floor "
        f"{(whole - floor) / small_size:.1f}x the file size (streamed: "
        f"{(chunked_small - floor) / small_size:.1f}x)"
    )
    if megabytes >= 1000:
        print(f"  1 GB candump within 2 GB: {'met' if peak <= 2e9 else 'NOT met'}")


if __name__ == "__main__":
    main()
