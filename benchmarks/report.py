"""Benchmark of the validation report: a 16 gears × 2 loads campaign to one HTML file.

The campaign (written first, not timed) has 32 cases of 10 s run-ups at 4096 Hz, five places
each, measured and simulated, with tracking JSONs and a calibration folder (the synthetic
campaign of ``tests/reports/campaign.py``). Timed: ``write_report`` from the folder to the file —
reading, the colormaps (tracking the run CSVs again for the maps), every figure, the template.

Prints the wall time of the report with figures drawn in a process pool on every core, the same
with ``workers=1`` (the serial baseline, measured in the same run on the same machine), their
ratio, the size of the file, and the acceptance bound (30 s). With ``--rrd``: the recording's
size and time at the display rate against the same campaign recorded at up to 2048 Hz.

Run: ``python benchmarks/report.py [--gears 16] [--duration 10] [--rate 4096] [--workers N]
[--rrd]``.
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from torsion.reports.report.html import write_report

from tests.reports.campaign import write_calibration, write_case, write_index

ACCEPTANCE_S = 30.0


def _case(args):
    return write_case(*args)


def build_campaign(root: Path, gears: int, duration_s: float, rate_hz: float, workers: int):
    jobs = [
        (root, gear, load, "wot", duration_s, rate_hz)
        for load in ("full", "empty")
        for gear in range(1, gears + 1)
    ]
    with ProcessPoolExecutor(max_workers=workers) as pool:
        rows = list(pool.map(_case, jobs))
    write_index(root, rows)
    write_calibration(root / "calibration", range(1, gears + 1), ("full", "empty"))
    return rows


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--gears", type=int, default=16)
    parser.add_argument("--duration", type=float, default=10.0, help="run length [s]")
    parser.add_argument("--rate", type=float, default=4096.0, help="sample rate [Hz]")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--no-serial", action="store_true", help="skip the serial baseline")
    parser.add_argument("--rrd", action="store_true", help="also time the rerun recording")
    args = parser.parse_args(argv)

    with tempfile.TemporaryDirectory(prefix="torsion-report-bench-") as tmp:
        root = Path(tmp) / "results"
        t0 = time.perf_counter()
        rows = build_campaign(root, args.gears, args.duration, args.rate, args.workers)
        print(
            f"campaign: {len(rows)} cases ({args.gears} gears x 2 loads), {args.duration:g} s at "
            f"{args.rate:g} Hz, 5 places, measured + simulated; written in "
            f"{time.perf_counter() - t0:.1f} s (not timed)"
        )
        parallel = write_report(root, Path(tmp) / "parallel.html", workers=args.workers)
        print(
            f"report, {parallel.workers} workers: {parallel.seconds:6.2f} s  "
            f"({parallel.cases} cases, {parallel.figures} figures, "
            f"{parallel.bytes / 1e6:.1f} MB)  acceptance <= {ACCEPTANCE_S:g} s: "
            f"{'met' if parallel.seconds <= ACCEPTANCE_S else 'NOT met'}"
        )
        if not args.no_serial:
            serial = write_report(root, Path(tmp) / "serial.html", workers=1)
            print(f"report, serial:    {serial.seconds:6.2f} s  (baseline)")
            print(f"speed-up parallel / serial: {serial.seconds / parallel.seconds:.2f}x")
        if args.rrd:
            from torsion.reports.recording import record_results

            t0 = time.perf_counter()
            path = record_results(root, Path(tmp) / "campaign.rrd")
            seconds = time.perf_counter() - t0
            # the baseline, same run: every sample up to 2048 Hz (the recording before issue 14)
            t0 = time.perf_counter()
            full = record_results(root, Path(tmp) / "full-rate.rrd", max_rate_hz=2048.0)
            full_seconds = time.perf_counter() - t0
            size, full_size = path.stat().st_size / 1e6, full.stat().st_size / 1e6
            print(
                f"recording, display rate: {seconds:6.2f} s, {size:.1f} MB  (fluctuations at the "
                "tracked orders' display rate, speeds at a 20 Hz band, float32 values)"
            )
            print(f"recording, up to 2048 Hz: {full_seconds:6.2f} s, {full_size:.1f} MB (baseline)")
            print(f"size ratio display / baseline: {size / full_size:.3f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
