"""Benchmark of order tracking: a 10 s, 5-channel run to all colormaps and 3rd-order cuts.

Prints wall times (best of several repeats, after a warm-up that pays the imports), samples per
second, and ratios against baselines measured in the same run on the same machine:

* the memory floor: one numpy pass over the same samples (sum of squares of every channel);
* a naive tracked STFT: a Python loop over rpm increments with one FFT per frame;
* a dense Vold-Kalman solve (``numpy.linalg.solve`` on the full normal matrix) on a short span,
  against the banded solve on the same span.

Run: ``python benchmarks/track.py [--rate 5120] [--repeat 5]``.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from torsion.ingest.tracking import synthetic, track_run
from torsion.ingest.tracking.fluctuation import reference_angle_rev, speed_fluctuation, speed_trend
from torsion.ingest.tracking.maps import tracking_points
from torsion.ingest.tracking.vkf import vkf_normal_matrix, vold_kalman


def best_of(fn, repeat: int) -> float:
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return min(times)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rate", type=float, default=5120.0, help="sample rate [Hz]")
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args(argv)

    run = synthetic.study_like_run(1.0, rate_hz=args.rate)
    n = len(run.time_s)
    channels = len(run.speeds_rpm)
    samples = n * channels

    def both_methods():
        result = track_run(run, orders=(3,), method="vkf")  # all maps + Vold-Kalman cuts
        for ch in result.channels.values():  # + map cuts from the same maps
            ch.order_map.cut(3.0)
            ch.frequency_map.cut(3.0)
        return result

    both_methods()  # warm-up: imports, caches
    t_map = best_of(lambda: track_run(run, orders=(3,), method="map"), args.repeat)
    t_vkf = best_of(lambda: track_run(run, orders=(3,), method="vkf", maps=False), args.repeat)
    t_both = best_of(both_methods, args.repeat)
    t_vkf3 = best_of(
        lambda: track_run(run, orders=(3, 6, 9), method="vkf", maps=False), args.repeat
    )

    stacked = np.stack(list(run.speeds_rpm.values()))
    t_floor = best_of(lambda: float(np.sum(stacked * stacked)), max(args.repeat, 20))

    # Naive tracked STFT: Python loop, one rfft per frame, same frames as the map.
    fs = run.rate_hz
    flucts = [speed_fluctuation(v, fs) for v in run.speeds_rpm.values()]
    points = tracking_points(speed_trend(run.speeds_rpm["flywheel"], fs), fs, 5.0)
    frame = round(0.296 * fs)
    window = np.hanning(frame)

    def naive_maps():
        for x in flucts:
            rows = []
            for t in points.time_s:
                start = round(t * fs - frame / 2)
                if start < 0 or start + frame > len(x):
                    continue
                rows.append(np.abs(np.fft.rfft(x[start : start + frame] * window)))
        return rows

    t_naive = best_of(naive_maps, 2)

    # Dense vs banded Vold-Kalman on a short span (3 orders jointly).
    span = round(0.2 * fs)
    angle = reference_angle_rev(run.speeds_rpm["flywheel"][:span], fs)
    y = flucts[1][:span]
    orders = (3.0, 6.0, 9.0)

    def dense():
        a = vkf_normal_matrix(angle, orders, fs, 10.0).toarray()
        g = np.empty((span, 2 * len(orders)))
        g[:, 0::2] = np.cos(2 * np.pi * np.outer(angle, orders))
        g[:, 1::2] = -np.sin(2 * np.pi * np.outer(angle, orders))
        return np.linalg.solve(a, (g * y[:, None]).ravel())

    t_dense = best_of(dense, 2)
    t_banded = best_of(
        lambda: vold_kalman(y, fs, angle, orders, bandwidth_hz=10.0, decimate=False), 5
    )

    print(
        f"run: {n / fs:.1f} s, {channels} channels at {fs:g} Hz = {samples:,} samples, "
        f"650 -> 2000 rpm"
    )
    print(f"map  (all colormaps + 3rd-order map cuts)        {t_map * 1e3:8.1f} ms")
    print(f"vkf  (3rd-order Vold-Kalman cuts, no maps)        {t_vkf * 1e3:8.1f} ms")
    print(f"vkf  (orders 3, 6, 9 jointly, no maps)            {t_vkf3 * 1e3:8.1f} ms")
    print(
        f"both (all colormaps + 3rd-order cuts, both)       {t_both * 1e3:8.1f} ms   "
        f"{samples / t_both / 1e6:.1f} M samples/s   (issue 5 target: <= 1000 ms)"
    )
    print(
        f"memory floor (one numpy pass over the samples)    {t_floor * 1e3:8.3f} ms   "
        f"ratio both / floor = {t_both / t_floor:.0f}"
    )
    print(
        f"naive per-frame loop STFT (frequency maps only)   {t_naive * 1e3:8.1f} ms   "
        f"ratio naive / map = {t_naive / t_map:.2f}"
    )
    print(
        f"Vold-Kalman on {span} samples, 3 orders: dense {t_dense * 1e3:.1f} ms, banded "
        f"{t_banded * 1e3:.2f} ms, ratio {t_dense / t_banded:.0f} "
        f"(dense grows as N^3: the full run would take ~{t_dense * (n / span) ** 3 / 3600:.0f} h)"
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
