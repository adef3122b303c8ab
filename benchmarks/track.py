"""Benchmark of order tracking: a 10 s, 5-channel run to all colormaps and 3rd-order cuts.

Prints wall times (best of several repeats, after a warm-up that pays the imports), samples per
second, and ratios against baselines measured in the same run on the same machine:

* the memory floor: one numpy pass over the same samples (sum of squares of every channel);
* a naive tracked STFT: a Python loop over rpm increments with one FFT per frame;
* a dense Vold-Kalman solve (``numpy.linalg.solve`` on the full normal matrix) on a short span,
  against the banded solve on the same span;
* for the Vold-Kalman cuts (issue 12: at most 20 % slower than before the half-order work), a
  minimal reference implementation of the single-order tracking as it was before issue 12
  (``reference_single_order`` below: one order alone, no neighbours, 8 samples per period after
  an 8th-order anti-alias low-pass, the banded system assembled with numpy and solved by
  ``scipy.linalg.solveh_banded``), on the same run. The old code path itself is gone; the
  ratio ``vkf / reference`` it gave is stated (``PRE_ISSUE_12_RATIO``, measured with this
  script's reference against the library at commit c2d5eb6, same machine, alternating runs),
  and the figure to watch is the ratio of the two ratios (<= 1.20).

Run: ``python benchmarks/track.py [--rate 5120] [--repeat 5]``.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from torsion.ingest.tracking import synthetic, track_run
from torsion.ingest.tracking.fluctuation import reference_angle_rev, speed_fluctuation, speed_trend
from torsion.ingest.tracking.maps import tracking_points
from torsion.ingest.tracking.vkf import vkf_normal_matrix, vold_kalman

# ``track_run(orders=(3,), method="vkf", maps=False)`` / ``reference_single_order`` at commit
# c2d5eb6 (before issue 12), 5120 Hz study-like run, interleaved best of 10, three runs.
PRE_ISSUE_12_RATIO = 2.47  # 2.51, 2.45, 2.46 in three runs (process CPU time)


def reference_single_order(run, order: float = 3.0) -> dict[str, np.ndarray]:
    """Minimal reference: the pre-issue-12 Vold-Kalman cut of one order on every channel.

    Per channel: trend (4th-order zero-phase Butterworth at 2 Hz), fluctuation, one order alone
    with the first-pass automatic band ``max(4 sqrt(order sweep rate), 2 Hz)`` capped at half
    the order frequency; decimation to 8 samples per period of order frequency plus band after
    an 8th-order zero-phase anti-alias low-pass at 0.8 of the new Nyquist frequency; the
    2nd-order structural equation assembled in banded storage with numpy, solved by
    ``scipy.linalg.solveh_banded``; the envelope interpolated back and its peak amplitude.
    Filter designs are made once (cached), as the library does.
    """
    from scipy import linalg, signal

    fs = run.rate_hz
    ref = np.asarray(run.speeds_rpm[run.reference], dtype=float)
    rev_hz = np.maximum(ref / 60.0, 1e-6)
    angle = np.concatenate(([0.0], np.cumsum(0.5 * (rev_hz[1:] + rev_hz[:-1]) / fs)))
    n = len(ref)
    sweep = (ref[-1] - ref[0]) / (n / fs)
    alpha = order * abs(sweep) / 60.0
    band = np.minimum(max(4.0 * np.sqrt(alpha), 2.0), 0.5 * order * rev_hz)
    f_top = float(np.max(order * rev_hz + band))
    q = max(1, int(fs // (8.0 * f_top)))
    trend_sos = _design(4, 2.0, fs)
    aa_sos = _design(8, 0.8 * fs / (2 * q), fs)
    angle_d, band_d = angle[::q], band[::q]
    rate_d = fs / q
    x_b = 2.0 * np.sin(np.pi * band_d / (2.0 * rate_d))
    w = (np.sqrt(2.0) - 1.0) / (2.0 * x_b**4)
    coef = np.array([1.0, -2.0, 1.0])
    phase = 2 * np.pi * order * angle_d
    nd = len(angle_d)
    g = np.empty((nd, 2))
    g[:, 0], g[:, 1] = np.cos(phase), -np.sin(phase)
    t_full = np.arange(n, dtype=float)
    out = {}
    for name, speed in run.speeds_rpm.items():
        speed = np.asarray(speed, dtype=float)
        x = speed - signal.sosfiltfilt(trend_sos, speed)
        y = signal.sosfiltfilt(aa_sos, x)[::q] if q > 1 else x
        ab = np.zeros((5, 2 * nd))
        ab[0].reshape(nd, 2)[:] += g * g
        ab[1].reshape(nd, 2)[:, 0] += g[:, 0] * g[:, 1]
        rows = nd - 2
        for e in range(3):
            diag = np.zeros(nd)
            for b in range(3 - e):
                diag[b : b + rows] += coef[b] * coef[b + e] * w[:rows]
            for v in range(2):
                ab[2 * e].reshape(nd, 2)[:, v] += diag
        rhs = (g * y[:, None]).ravel()
        u = linalg.solveh_banded(ab, rhs, lower=True, check_finite=False).reshape(nd, 2)
        env = np.interp(t_full, t_full[::q], u[:, 0]) + 1j * np.interp(t_full, t_full[::q], u[:, 1])
        out[name] = np.abs(env)
    return out


_DESIGNS: dict = {}


def _design(order: int, cutoff: float, fs: float):
    from scipy import signal

    key = (order, cutoff, fs)
    if key not in _DESIGNS:
        _DESIGNS[key] = signal.butter(order, cutoff, fs=fs, output="sos")
    return _DESIGNS[key]


def best_of(fn, repeat: int, clock=time.perf_counter) -> float:
    times = []
    for _ in range(repeat):
        t0 = clock()
        fn()
        times.append(clock() - t0)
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

    def vkf_only():
        return track_run(run, orders=(3,), method="vkf", maps=False)

    t_vkf = best_of(vkf_only, args.repeat)
    t_both = best_of(both_methods, args.repeat)
    t_vkf3 = best_of(
        lambda: track_run(run, orders=(3, 6, 9), method="vkf", maps=False), args.repeat
    )

    reference_single_order(run)  # warm-up (filter designs)
    # Interleaved, so that both see the same load on a shared machine; best of each, in
    # process CPU time (time spent descheduled by other processes does not count).
    t_vkf_i, t_ref = math.inf, math.inf
    for _ in range(max(2 * args.repeat, 10)):
        t_vkf_i = min(t_vkf_i, best_of(vkf_only, 1, time.process_time))
        t_ref = min(t_ref, best_of(lambda: reference_single_order(run), 1, time.process_time))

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
    ratio = t_vkf_i / t_ref
    against = (
        f", against the pre-issue-12 ratio {PRE_ISSUE_12_RATIO:.2f}: "
        f"{ratio / PRE_ISSUE_12_RATIO:.2f} (issue 12 allows <= 1.20)"
        if PRE_ISSUE_12_RATIO
        else ""
    )
    print(
        f"reference: pre-issue-12 single-order VKF, minimal   {t_ref * 1e3:8.1f} ms   "
        f"ratio vkf / reference = {ratio:.2f}{against}"
    )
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
