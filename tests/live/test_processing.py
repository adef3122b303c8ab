"""The incremental pieces on signals whose answer is known: the edge ring, the tooth-spacing
roll, the live speed against ingest's speed of the whole record, and the order column's
amplitude of an analytic order."""

from __future__ import annotations

import numpy as np
import pytest


def _wheel_edges(teeth: int, rpm, duration_s: float, pitch=None, order=0.0, amp_rpm=0.0):
    """Edge times of a ``teeth`` wheel turning at ``rpm + amp sin(order θ)`` (θ the angle),
    with relative tooth pitch ``pitch`` (mean 1): the exact inverse of the angle."""
    pitch = np.ones(teeth) if pitch is None else np.asarray(pitch)
    revs = rpm / 60.0 * duration_s * 1.2
    n = int(revs * teeth)
    angle = np.concatenate(([0.0], np.cumsum(np.tile(pitch, n // teeth + 1)[:n]))) / teeth
    # dt/dθ = 1 / speed(θ) [rev/s]: integrate on a fine grid of the angle
    fine = np.linspace(0.0, angle[-1], 50 * len(angle))
    speed = (rpm + amp_rpm * np.sin(2 * np.pi * order * fine)) / 60.0
    t = np.concatenate(([0.0], np.cumsum(np.diff(fine) * 0.5 * (1 / speed[1:] + 1 / speed[:-1]))))
    times = np.interp(angle, fine, t)
    return times[times <= duration_s]


def _fed_in_chunks(live, edges: np.ndarray, seconds: float = 6.0, chunk_s: float = 0.1):
    """(time, speed) a :class:`LiveSpeed` gives when ``edges`` arrive ``chunk_s`` at a time."""
    times, speeds = [], []
    for lo in np.arange(0.0, seconds, chunk_s):
        live.feed_edges(edges[(edges >= lo) & (edges < lo + chunk_s)])
        update = live.update()
        if update is not None:
            times.append(update.time_s)
            speeds.append(update.speed_rpm)
    return np.concatenate(times), np.concatenate(speeds)


def test_edge_ring_keeps_the_newest_in_order():
    from torsion.workflow.live.speed import EdgeRing

    ring = EdgeRing(100)
    values = np.arange(1000.0)
    for lo in range(0, 1000, 37):
        ring.add(values[lo : lo + 37])
    assert ring.total == 1000 and len(ring) == 100
    assert np.array_equal(ring.window(), values[-100:])
    assert np.array_equal(ring.window(950.0, 960.0), values[950:961])
    assert ring.last() == 999.0


def test_spacing_roll_finds_the_tooth_after_any_start():
    from torsion.workflow.live.speed import spacing_roll

    rng = np.random.default_rng(7)
    teeth = 60
    pitch = 1 + 0.004 * rng.standard_normal(teeth)
    pitch /= pitch.mean()
    edges = _wheel_edges(teeth, 900.0, 3.0, pitch)
    for start in (0, 1, 17, 59, 60, 301):
        # the pitch after the window's first edge is tooth start % teeth
        assert spacing_roll(edges[start : start + 10 * teeth], pitch) == start % teeth


def test_live_speed_equals_ingest_speed_of_the_whole_record():
    """Edges fed in chunks, the tooth spacing learned over 40 revolutions and frozen: spacing
    and speed agree with ingest's pulse-to-speed of the whole record (its pitch estimate
    leaves out the kept order 3 and its multiples, as the live one does)."""
    from torsion.ingest.speed import edges_to_speed

    from torsion.workflow.live.speed import LiveSpeed, LiveWheel

    rng = np.random.default_rng(3)
    teeth = 132
    pitch = 1 + 0.003 * rng.standard_normal(teeth)
    pitch /= pitch.mean()
    edges = _wheel_edges(teeth, 1200.0, 6.0, pitch, order=3.0, amp_rpm=20.0)
    live = LiveSpeed("flywheel", LiveWheel(teeth, keep_orders=(3,), shaft_ratio=1.0), 2048.0)
    t, v = _fed_in_chunks(live, edges)
    assert np.all(np.diff(np.round(t * 2048)) == 1)  # one grid, no sample twice or missing
    assert live.spacing_report["applied"]
    learned = np.asarray(live.spacing_report["spacing"])
    truth = edges_to_speed(edges, teeth, out_rate_hz=2048.0, keep_orders=(3,), shaft_ratio=1.0)
    assert np.sqrt(np.mean((learned - truth.tooth_spacing) ** 2)) < 0.05 * np.std(pitch)
    late = t > live.spacing_learned_s[1] + 0.1
    expected = np.interp(t[late], truth.time_s, truth.speed_rpm)
    assert np.max(np.abs(v[late] - expected)) < 0.2  # rpm, of a 20 rpm order-3 fluctuation


def test_order_column_reads_an_analytic_order():
    """Speed 1000 rpm + 12 rpm sin(3 θ) + 5 rpm sin(6 θ): the column's order 3 is 12 rpm
    (peak), its order 6 is 5 rpm, within 0.5 %."""
    from torsion.workflow.live.detect import SpeedRing
    from torsion.workflow.live.orders import OrderColumns

    rate = 2048.0
    t = np.arange(0, 3.0, 1 / rate)
    theta = 1000.0 / 60.0 * t  # revolutions (the fluctuation's own angle change is tiny)
    speed = 1000.0 + 12.0 * np.sin(2 * np.pi * 3 * theta) + 5.0 * np.sin(2 * np.pi * 6 * theta)
    ring = SpeedRing(rate, 10.0)
    ring.add(t, speed)
    columns = OrderColumns("flywheel", orders=(3.0, 6.0), revolutions=8)
    column = columns._column({"flywheel": ring}, float(t[-1]), 1000.0)
    assert column.cut_rpm["flywheel"][3.0] == pytest.approx(12.0, rel=5e-3)
    assert column.cut_rpm["flywheel"][6.0] == pytest.approx(5.0, rel=5e-3)
    assert OrderColumns.window_latency_s(1000.0, 8) == pytest.approx(0.24)


def _run_up(rate: float, amplitudes: dict):
    """1 s at 650 rpm, then a ramp to 2000 rpm over 8 s, with ``amp sin(3 θ)`` per channel (θ
    the angle of the shared ramp, in revolutions): (time, {channel: speed})."""
    t = np.arange(0.0, 9.0, 1 / rate)
    ramp = np.where(t < 1.0, 650.0, 650.0 + (2000.0 - 650.0) * (t - 1.0) / 8.0)
    theta = np.concatenate(([0.0], np.cumsum(0.5 * (ramp[1:] + ramp[:-1]) / 60.0 / rate)))
    return t, {n: ramp + a * np.sin(2 * np.pi * 3 * theta) for n, a in amplitudes.items()}


def _columns_as_fed(t, speeds, rate, watermarks, lags):
    """The columns of :class:`OrderColumns` when the speeds reach each watermark in turn, the
    second channel ``lag`` seconds behind it (as a channel whose speed waits for update_s),
    then all of them and a final update."""
    from torsion.workflow.live.detect import SpeedRing
    from torsion.workflow.live.orders import OrderColumns

    rings = {name: SpeedRing(rate, 20.0) for name in speeds}
    filled = dict.fromkeys(speeds, 0)
    columns = OrderColumns("flywheel", orders=(3.0,), revolutions=8, hold_s=0.75)
    found = []

    def fill(name, until_s):
        stop = int(np.searchsorted(t, until_s, side="right"))
        if stop > filled[name]:
            rings[name].add(t[filled[name] : stop], speeds[name][filled[name] : stop])
            filled[name] = stop

    for watermark, lag in zip(watermarks, lags, strict=True):
        fill("flywheel", watermark)
        fill("gearbox_input", watermark - lag)
        found += columns.update(rings, watermark)
    for name in speeds:
        fill(name, t[-1])
    found += columns.update(rings, float(t[-1]), final=True)
    return [(c.time_s, c.rpm, c.cut_rpm) for c in found]


def test_order_columns_do_not_depend_on_how_the_data_arrived():
    """A run-up 650 -> 2000 rpm whose speeds arrive three ways: every 50 ms with the second
    channel up to 0.5 s behind the reference (its speed not yet computed), every 0.7 s (the
    first update later: where the bins start must not move), and all at once at the end. The
    columns are the same, value for value; their number is the closed form (the level starts
    in the 650 rpm bin, a column at each 25 rpm boundary crossed after its first half: 687.5,
    712.5, ... 1987.5 rpm, 53 columns named 675 ... 1975 rpm); each reads the order's 20 and
    5 rpm (peak) within the leak of the ramp's trend into order 3 (a rise R over the window's
    8 revolutions: R / (pi 24) on line 24, 1.6 rpm at 675 rpm) and 2 %. Before,
    where the first update fell moved the first column, and a channel behind the reference
    was read clipped to where its speed ended (up to 60 % off in a replay)."""
    rate = 2048.0
    t, speeds = _run_up(rate, {"flywheel": 20.0, "gearbox_input": 5.0})
    fine = np.arange(0.3, 9.0, 0.05)
    lags = 0.5 * np.abs(np.sin(np.arange(len(fine))))  # 0 to 0.5 s, varying
    coarse = np.arange(1.7, 9.0, 0.7)
    ways = [
        _columns_as_fed(t, speeds, rate, fine, lags),
        _columns_as_fed(t, speeds, rate, coarse, np.zeros(len(coarse))),
        _columns_as_fed(t, speeds, rate, [], []),
    ]
    assert ways[0] == ways[1] == ways[2]
    rpms = [rpm for _, rpm, _ in ways[0]]
    assert rpms == [25.0 * k for k in range(27, 80)]  # 675 ... 1975 rpm: 53 columns
    for _, rpm, cut in ways[0]:
        rise = (2000.0 - 650.0) / 8.0 * 8 * 60.0 / rpm  # over the window's 8 revolutions
        for name, amplitude in (("flywheel", 20.0), ("gearbox_input", 5.0)):
            leak = rise / (np.pi * 24) + 0.02 * amplitude
            assert abs(cut[name][3.0] - amplitude) <= leak, (rpm, name, cut[name][3.0])


def test_edge_ring_window_of_a_wrapped_ring_is_the_span_asked_for():
    """Every span of a ring that has wrapped (its newest edges at the array's start) equals
    the same span of the edges themselves."""
    from torsion.workflow.live.speed import EdgeRing

    values = np.cumsum(np.random.default_rng(5).uniform(0.5, 1.5, 1000))
    for capacity in (37, 100, 999):
        ring = EdgeRing(capacity)
        for lo in range(0, 1000, 13):
            ring.add(values[lo : lo + 13])
            held = values[max(0, min(lo + 13, 1000) - capacity) : lo + 13]
            for a, b in ((-np.inf, np.inf), (held[0] + 3.5, held[-1] - 2.0), (held[-1] + 1, 9e9)):
                assert np.array_equal(ring.window(a, b), held[(held >= a) & (held <= b)])


def test_latency_percentiles_from_the_bounded_histogram():
    """p50 and p99 of 100,000 log-normal latencies, added in chunks, equal numpy's
    nearest-rank percentiles within the histogram's stated 0.05 %; its size stays fixed."""
    from torsion.workflow.live.stream import LatencyHistogram

    latencies = np.random.default_rng(1).lognormal(np.log(0.05), 1.0, 100_001)
    histogram = LatencyHistogram()
    size = histogram.counts.nbytes
    for chunk in np.array_split(latencies, 37):
        histogram.add(chunk)
    assert len(histogram) == len(latencies) and histogram.counts.nbytes == size
    for q in (1, 50, 99, 100):
        exact = np.percentile(latencies, q, method="inverted_cdf")
        assert histogram.percentile(q) == pytest.approx(exact, rel=5e-4), q
    zero = LatencyHistogram()
    zero.add(np.zeros(10))  # an injected clock: no time passes
    assert zero.percentile(99) == 0.0 and LatencyHistogram().percentile(50) is None


def _gap_wheel_edges(teeth: int, missing: int, pitch, seconds: float = 6.0):
    """A missing-tooth wheel's edges: the gap's positions removed (tooth 0 at angle 0)."""
    edges = _wheel_edges(teeth, 1200.0, seconds, pitch, order=3.0, amp_rpm=20.0)
    return edges[np.arange(len(edges)) % teeth < teeth - missing]


@pytest.mark.parametrize("given", [False, True])
def test_live_speed_of_a_missing_tooth_wheel_equals_ingest(given):
    """A 60-2 wheel fed in chunks: its gap is each window's reference, not a dropout; learned
    (or given: the wheel's measured spacing) and frozen, the speed equals ingest's of the whole
    record."""
    from torsion.ingest.speed import edges_to_speed

    from torsion.workflow.live.speed import LiveSpeed, LiveWheel

    rng = np.random.default_rng(5)
    teeth, missing = 60, 2
    pitch = 1 + 0.003 * rng.standard_normal(teeth)
    pitch /= pitch.mean()
    edges = _gap_wheel_edges(teeth, missing, pitch)
    extra = {"tooth_spacing": pitch} if given else {}
    meta = {"teeth": teeth, "missing": missing, "keep_orders": [3], **extra}
    live = LiveSpeed("flywheel", LiveWheel.from_meta(meta, shaft_ratio=1.0), 2048.0)
    t, v = _fed_in_chunks(live, edges)
    assert np.all(np.diff(np.round(t * 2048)) == 1)
    assert live.spacing_report["applied"] and live.spacing_report.get("given", False) == given
    assert live.dropouts == 0
    truth = edges_to_speed(edges, teeth, out_rate_hz=2048.0, keep_orders=(3,), shaft_ratio=1.0,
                           missing=missing, **extra)  # fmt: skip
    late = t > live.spacing_learned_s[1] + 0.1
    expected = np.interp(t[late], truth.time_s, truth.speed_rpm)
    assert np.max(np.abs(v[late] - expected)) < 0.2  # rpm, of a 20 rpm order-3 fluctuation
    if given:  # and it is the true speed: the measured pitches removed from it
        full = _wheel_edges(teeth, 1200.0, 6.0, pitch, order=3.0, amp_rpm=20.0)
        angle = np.concatenate(([0.0], np.cumsum(np.tile(pitch, len(full) // teeth + 1))))
        theta = np.interp(t[late], full, angle[: len(full)] / teeth)  # revolutions
        true = 1200.0 + 20.0 * np.sin(2 * np.pi * 3.0 * theta)
        assert np.sqrt(np.mean((v[late] - true) ** 2)) < 0.1
