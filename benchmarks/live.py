"""Benchmark of live mode (issue 28): every acceptance figure, printed.

1. Equivalence: the sample campaign's 10th-gear full-load WOT log replayed at --rate max (CAN
   through MessageSync onto a virtual bus, the 51.2 kHz pickups in 0.1 s chunks, saved as it
   arrives) against offline ingest (the sample manifest) + ``track_run`` of the same data: the
   largest relative difference of critical speed, frequency and peak over the five channels
   (target <= 0.5 %); the saved MCAP ingested again (same runs); a real CAN log (SystemsCyber
   truck drive, 19,957 frames) replayed at max: its frames back identical, its runs found live
   and offline.
2. Real time: the WOT log at --rate 1, wall clock: latency from a datum's due time to its value
   reaching the sink, p50 / p99 (target p99 <= 250 ms), excluding the order cut's stated
   window (half its revolutions: 240 ms at 1000 rpm, 8 revolutions).
3. Throughput: 5 pickup channels at 51.2 kHz plus 2,000 CAN frames/s (the log's 151 frames/s
   and filler frames of a proprietary PGN) at --rate max: data seconds per wall second (target
   >= 5x), drops reported.
4. Memory: a long replay at max rate in a process of its own (the WOT log looped back to back,
   ``--minutes``, default 30): the peak RSS (the kernel's high-water mark) when the data
   reached 2 min and at the end (target ratio <= 1.2).
5. Recording: the WOT replay with ``--params`` (sample_data/truth.toml standing in for a
   calibration) into ``--rrd``: ``rerun rrd verify`` and the prediction overlay's rows.

Run: ``python benchmarks/live.py [--minutes 30] [--skip memory,latency]`` from the repository
root (an installed venv). Timings depend on the machine's load: CPU time is printed beside wall.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import threading
import time
import tomllib
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
WOT = ROOT / "sample_data" / "logs" / "g10_full_wot.mcap"
EXTERNAL = (
    Path(os.environ.get("TORSION_TEST_DATA", ""))
    if os.environ.get("TORSION_TEST_DATA")
    else next(
        (
            b / "shared" / "data" / "external"
            for b in (ROOT.parent, ROOT.parent.parent)
            if (b / "shared" / "data" / "external").is_dir()
        ),
        ROOT.parent / "shared" / "data" / "external",
    )
)  # beside the clone (or beside the clone a worktree belongs to), as the tests look
TRUCK = EXTERNAL / "systemscyber" / "truck_drive_normal.log"


def sensors() -> dict:
    manifest = tomllib.loads((ROOT / "sample_data" / "manifest.toml").read_text())
    return {
        s["channel"]: {k: v for k, v in s.items() if k != "channel"} for s in manifest["sensors"]
    }


def session(source, clock=None, save=None, viewer=None, update_s=0.5, params=None):
    from torsion.workflow.live import LiveSession, LiveSettings

    settings = LiveSettings(
        sensors=sensors(), name_prefix=source.path.stem, update_s=update_s, params=params
    )
    return LiveSession([source], settings, clock=clock, save=save, viewer=viewer)


def rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def offline(path: Path, folder: Path):
    from torsion.ingest.folder import read_speed_csv
    from torsion.ingest.manifest import load_manifest
    from torsion.ingest.pipeline import ingest_batch
    from torsion.ingest.tracking.track import track_run

    text = (ROOT / "sample_data" / "manifest.toml").read_text().split("[[files]]")[0]
    text += f'[[files]]\npath = "{path}"\nload = "full"\ngear = 10\nthrottle = "wot"\n'
    (folder / "m.toml").write_text(text)
    ingest_batch(load_manifest(folder / "m.toml"), folder / "out")
    runs = [read_speed_csv(p) for p in sorted((folder / "out" / "runs").glob("*.csv"))]
    return runs, [track_run(r) for r in runs]


def equivalence(tmp: Path) -> None:
    from torsion.ingest.testlog import read_testlog

    from torsion.workflow.live import ManualClock, SystemClock
    from torsion.workflow.live.sources import ReplaySource

    print("== 1. equivalence (--rate max)")
    saved = tmp / "saved.mcap"
    start, cpu = time.perf_counter(), time.process_time()
    summary = session(ReplaySource(WOT, rate=None), ManualClock(), save=saved).run()
    print(
        f"replay of {WOT.name} (10.46 s of data): {time.perf_counter() - start:.2f} s wall, "
        f"{time.process_time() - cpu:.2f} s CPU (imports and kernel loading included)"
    )
    (tmp / "orig").mkdir()
    runs, tracked = offline(WOT, tmp / "orig")
    worst = 0.0
    for live, truth in zip(summary["runs"], tracked, strict=True):
        for name, channel in truth.channels.items():
            r = channel.orders[3.0].resonance
            got = live["channels"][name]["3"]
            diffs = [
                abs(got[k] / getattr(r, k) - 1)
                for k in ("critical_rpm", "frequency_hz", "peak_amplitude_rpm")
            ]
            worst = max(worst, *diffs)
            print(
                f"  {name:15s} live {got['critical_rpm']:8.2f} rpm {got['frequency_hz']:6.3f} Hz "
                f"{got['peak_amplitude_rpm']:7.3f} rpm | offline {r.critical_rpm:8.2f} "
                f"{r.frequency_hz:6.3f} {r.peak_amplitude_rpm:7.3f} | max diff "
                f"{100 * max(diffs):.3f} %"
            )
    print(
        f"runs live {len(summary['runs'])}, offline {len(runs)}; largest difference "
        f"{100 * worst:.3f} % (target <= 0.5 %)"
    )
    (tmp / "back").mkdir()
    back_runs, _ = offline(saved, tmp / "back")
    same = [
        (round(a.start_s, 9), len(a.time_s)) == (round(b.start_s, 9), len(b.time_s))
        and all(np.array_equal(a.speeds_rpm[k], b.speeds_rpm[k]) for k in a.speeds_rpm)
        for a, b in zip(runs, back_runs, strict=True)
    ]
    print(f"saved MCAP ingested again: {len(back_runs)} runs, identical speeds: {all(same)}")
    original, written = read_testlog(WOT), read_testlog(saved)
    k = original.channels.items()
    print(
        f"saved MCAP: frames identical {written.can_frames.equals(original.can_frames)}, "
        f"samples identical {all(np.array_equal(written.channels[n].data, c.data) for n, c in k)}"
    )
    if not TRUCK.is_file():
        print(f"real CAN log not found ({TRUCK}): skipped")
        return
    from torsion.ingest.readers import read

    frames = read(TRUCK).can_frames
    start = time.perf_counter()
    truck = session(ReplaySource(TRUCK, rate=None), SystemClock(), save=tmp / "truck.mcap").run()
    back = read_testlog(tmp / "truck.mcap").can_frames
    spans = [(r["name"], round(r["start_s"], 2), round(r["end_s"], 2)) for r in truck["runs"]]
    same = all(
        np.array_equal(back[c].to_numpy(), frames[c].to_numpy())
        for c in ("time_s", "arbitration_id", "is_extended", "dlc", "channel")
    )
    same = same and list(back["data"]) == list(frames["data"])
    print(
        f"real CAN log {TRUCK.name}: {len(frames)} frames replayed in "
        f"{time.perf_counter() - start:.2f} s, back identical: {same}, dropped "
        f"{truck['dropped']}; runs live {spans}"
    )


def latency() -> None:
    from torsion.workflow.live import SystemClock
    from torsion.workflow.live.sources import ReplaySource

    print("== 2. real time (--rate 1, wall clock)")
    from torsion.workflow.live import ManualClock

    # imports and the kernels' loading first (a replay at max rate), not inside the real time
    session(ReplaySource(WOT, rate=None), ManualClock()).run()
    print(f"load average before: {os.getloadavg()[0]:.2f}")
    cpu = time.process_time()
    summary = session(ReplaySource(WOT, rate=1.0), SystemClock(), update_s=0.1).run()
    print(f"CPU time of the 10.46 s real-time replay: {time.process_time() - cpu:.2f} s")
    print(
        f"latency p50 {summary['latency_p50_ms']:.1f} ms, p99 {summary['latency_p99_ms']:.1f} "
        f"ms (target p99 <= 250 ms); excluded: the order cut's window, "
        f"{summary['order_cut_window_latency_ms_at_1000_rpm']:.0f} ms at 1000 rpm "
        f"({summary['order_cut_window_revolutions']} revolutions); dropped {summary['dropped']}"
    )


def busy_log(frames_per_s: float = 2000.0):
    """The WOT log with filler frames (PGN 0xFF10, proprietary B) to ``frames_per_s``."""
    import pandas as pd
    from torsion.ingest.frames import frames_table
    from torsion.ingest.testlog import read_testlog

    log = read_testlog(WOT)
    own = log.can_frames
    duration = 535426 / 51200.0
    extra = int(frames_per_s * duration) - len(own)
    t = np.sort(np.random.default_rng(1).uniform(0, duration, extra))
    filler = frames_table(
        t, [0x18FF1021] * extra, [True] * extra, [8] * extra, [bytes(8)] * extra, [""] * extra
    )
    log.can_frames = (
        pd.concat([own, filler], ignore_index=True)
        .sort_values("time_s", kind="stable")
        .reset_index(drop=True)
    )
    return log, duration


def throughput() -> None:
    from torsion.workflow.live import SystemClock
    from torsion.workflow.live.sources import ReplaySource

    print("== 3. throughput (--rate max: 5 pickups at 51.2 kHz + 2000 CAN frames/s)")
    print(f"load average before: {os.getloadavg()[0]:.2f}")
    log, duration = busy_log()
    session(ReplaySource(WOT, rate=None, log=log), SystemClock()).run()  # imports, kernels
    walls, cpus, dropped, dropped_records = [], [], {}, {}
    for _ in range(5):  # the min of 5: the machine is shared
        start, cpu = time.perf_counter(), time.process_time()
        summary = session(ReplaySource(WOT, rate=None, log=log), SystemClock()).run()
        walls.append(time.perf_counter() - start)
        cpus.append(time.process_time() - cpu)
        for name, count in summary["dropped"].items():
            dropped[name] = dropped.get(name, 0) + count
        for name, count in summary["dropped_records"].items():
            dropped_records[name] = dropped_records.get(name, 0) + count
    wall, used = min(walls), min(cpus)
    received = summary["received"]["replay:g10_full_wot.mcap"]
    print(
        f"{duration:.2f} s of data ({len(log.can_frames)} frames, 5 x 535426 samples) in "
        f"{wall:.2f} s wall ({used:.2f} s CPU), min of 5 (walls "
        f"{', '.join(f'{w:.2f}' for w in walls)} s): {duration / wall:.1f}x real time "
        f"(CPU: {duration / used:.1f}x; target >= 5x); records received {received} per run; "
        f"dropped over the 5 runs {dropped} (items), {dropped_records} (records); load average "
        f"after: {os.getloadavg()[0]:.2f}"
    )


def peak_rss_mb() -> float:
    """The process's peak resident size so far (the kernel's high-water mark, VmHWM)."""
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmHWM:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def memory_child(minutes: float) -> None:
    """The long replay in this (fresh) process; prints one JSON line of what it measured."""
    import json

    from torsion.workflow.live import SystemClock
    from torsion.workflow.live.sources import ReplaySource

    duration = 535426 / 51200.0
    repeat = int(np.ceil(minutes * 60.0 / duration))
    live = session(ReplaySource(WOT, rate=None, repeat=repeat), SystemClock())
    marks: dict = {"start": peak_rss_mb()}
    done = threading.Event()

    def watch() -> None:
        while not done.wait(0.2):
            reached = live.watermark()
            for label, at_s in (("2 min", 120.0), ("10 min", 600.0)):
                if label not in marks and reached >= at_s:
                    marks[label] = peak_rss_mb()

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    start = time.perf_counter()
    summary = live.run()
    done.set()
    watcher.join()
    marks["end"] = peak_rss_mb()
    record = {
        "data_s": repeat * duration,
        "repeat": repeat,
        "wall_s": time.perf_counter() - start,
        "runs": len(summary["runs"]),
        "dropped": summary["dropped"],
        "peak_rss_mb": marks,
        "rss_now_mb": rss_mb(),
    }
    print(json.dumps(record))


def memory(minutes: float) -> None:
    """Peak RSS of a long replay, in a process of its own (the other sections' memory is not
    in it): the WOT log looped ``repeat`` times back to back (ReplaySource(repeat=...)), at
    max rate, no viewer."""
    import json

    print(f"== 4. memory ({minutes:g} min of data: the WOT log looped, max rate)")
    print(f"load average before: {os.getloadavg()[0]:.2f}")
    child = subprocess.run(
        [sys.executable, str(Path(__file__).resolve()), "--memory-child", str(minutes)],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    if child.returncode != 0:
        print(f"memory child failed (rc {child.returncode}): {child.stderr.strip()[-2000:]}")
        return
    r = json.loads(child.stdout.strip().splitlines()[-1])
    peak = r["peak_rss_mb"]
    two, end = peak.get("2 min", float("nan")), peak["end"]
    print(
        f"{r['data_s'] / 60:.1f} min of data ({r['repeat']} x the 10.46 s log) in "
        f"{r['wall_s']:.0f} s ({r['data_s'] / r['wall_s']:.1f}x real time), {r['runs']} runs; "
        f"peak RSS: at the start {peak['start']:.0f} MB, at 2 min {two:.0f} MB, at 10 min "
        f"{peak.get('10 min', float('nan')):.0f} MB, at {r['data_s'] / 60:.0f} min {end:.0f} MB; "
        f"ratio {end / two:.3f} (target <= 1.2); RSS at the end {r['rss_now_mb']:.0f} MB; "
        f"dropped {r['dropped']}; load average after: {os.getloadavg()[0]:.2f}"
    )


def recording(tmp: Path) -> None:
    from torsion.workflow.live import SystemClock
    from torsion.workflow.live.sources import ReplaySource
    from torsion.workflow.live.viewer import LiveViewer, recording_rows

    print("== 5. recording (--rrd, with --params sample_data/truth.toml)")
    rrd = tmp / "live.rrd"
    start = time.perf_counter()
    summary = session(
        ReplaySource(WOT, rate=None),
        SystemClock(),
        viewer=LiveViewer(str(rrd)),
        params=str(ROOT / "sample_data" / "truth.toml"),
    ).run()
    env = {**os.environ, "HOME": str(tmp)}
    rerun = Path(sys.executable).with_name("rerun")
    verify = subprocess.run(
        [str(rerun), "rrd", "verify", str(rrd)], capture_output=True, text=True, env=env
    )
    rows = recording_rows(rrd)
    print(
        f"written in {time.perf_counter() - start:.1f} s (the prediction simulated in a worker "
        f"process); rerun rrd verify: rc {verify.returncode} "
        f"({(verify.stdout + verify.stderr).strip().splitlines()[-1]}); prediction overlay "
        f"rows {rows.get('/order_cut/prediction', 0)}, band rows "
        f"{rows.get('/order_cut/band_high', 0)}; order-cut rows "
        f"{rows.get('/order_cut/flywheel/order_3', 0)}; warnings {summary['warnings']}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, default=30.0)
    parser.add_argument("--memory-child", type=float, help=argparse.SUPPRESS)
    parser.add_argument(
        "--skip",
        default="",
        help="comma-separated: equivalence, latency, throughput, memory, recording",
    )
    args = parser.parse_args()
    if args.memory_child:
        memory_child(args.memory_child)
        return
    skip = {s.strip() for s in args.skip.split(",") if s.strip()}
    with tempfile.TemporaryDirectory() as folder:
        tmp = Path(folder)
        if "equivalence" not in skip:
            equivalence(tmp)
        if "latency" not in skip:
            latency()
        if "throughput" not in skip:
            throughput()
        if "recording" not in skip:
            recording(tmp)
        if "memory" not in skip:
            memory(args.minutes)


if __name__ == "__main__":
    main()
