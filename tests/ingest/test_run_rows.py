"""CAN ingest keeps a reduced form of what run detection reads (issue 15: memory bounded by the
chunk): gear, clutch and shift states as their changes, the speeds and the pedal sample by
sample (float32 where exact), one source address per SPN. The runs must not change.

The truth is the second, whole-file method: ``read`` (every frame), ``j1939.decode`` of all of
them, ``find_runs`` and ``gear_shifts`` on every decoded row, as the workbench ingested before
the reduction. It is compared exactly: every column of ``runs.csv`` (boundaries, gear, load,
throttle, pedal mean, the pedal onsets ``onset_s / ramp_s / onset_rpm``), the gear shifts, and
the run channels.
"""

from __future__ import annotations

from itertools import pairwise

import numpy as np
import pandas as pd
import pytest

RATIOS = {6: 4.0, 7: 3.2}  # overall engine / gearbox-output ratios of the two gears


def _profile(t: np.ndarray):
    """Engine speed [rpm], pedal [%], gear, clutch pressed, shift in process, driveline engaged,
    clutch slip [%] of a drive: a WOT run-up in 6th, a shift to 7th with the clutch pressed, a
    partial-throttle run-up, a tip-in, and a WOT run-up in 7th from steady speed."""
    rpm = np.full_like(t, 700.0)
    pedal = np.zeros_like(t)
    gear = np.where(t < 21.2, 6, 7)
    shifting = (t >= 20.5) & (t < 22.0)
    rise = (t >= 8.3) & (t < 20.0)
    rpm[rise] = 700.0 + 1200.0 * (t[rise] - 8.3) / 11.7
    fall = (t >= 20.0) & (t < 22.5)
    rpm[fall] = 1900.0 - 500.0 * (t[fall] - 20.0) / 2.5
    rpm[(t >= 22.5) & (t < 23.0)] = 1400.0
    pot = (t >= 23.0) & (t < 31.0)
    rpm[pot] = 1400.0 + 400.0 * (t[pot] - 23.0) / 8.0
    settle = (t >= 31.0) & (t < 33.0)
    rpm[settle] = 1800.0 - 800.0 * (t[settle] - 31.0) / 2.0
    rpm[(t >= 33.0) & (t < 36.0)] = 1000.0
    tip = (t >= 36.0) & (t < 40.0)
    rpm[tip] = 1000.0 + 60.0 * np.sin(np.pi * (t[tip] - 36.0) / 4.0)
    rpm[(t >= 40.0) & (t < 44.0)] = 1000.0
    wot = (t >= 44.0) & (t < 58.0)
    rpm[wot] = 1000.0 + 1000.0 * (t[wot] - 44.0) / 14.0
    rpm[t >= 58.0] = 2000.0 - 600.0 * np.clip(t[t >= 58.0] - 58.0, 0, 2) / 2
    rpm += 8.0 * np.sin(2 * np.pi * 3 * rpm / 60.0 * t)  # a 3rd-order ripple
    pedal = np.interp(
        t,
        [0, 8.0, 8.4, 20.0, 20.2, 22.5, 23.1, 31.0, 31.2, 36.0, 36.2, 38.2, 38.4, 43.5, 44.2,
         58.0, 58.2, 70.0],
        [0, 0, 100, 100, 0, 0, 50, 50, 0, 0, 60, 60, 0, 0, 100, 100, 0, 0],
    )  # fmt: skip
    clutch = shifting.astype(int)
    return rpm, pedal, gear, clutch, shifting.astype(int), 1 - clutch, np.where(shifting, 40.0, 0.0)


def write_drive_log(path, seconds: float = 66.0, engine_period_ms: int = 10):
    """A candump ``-L`` log of the drive of :func:`_profile`: EEC1 (engine speed, every
    ``engine_period_ms``, a multiple of 10) and EEC2
    (pedal) at 100 Hz from the engine (0x00), EEC1 also at 20 Hz from a second source (0x01,
    with other values: run detection reads the source sending the most), ETC1 (engaged, shift in
    process, output shaft speed, clutch slip) and CCVS1 (clutch switch) at 100 Hz, ETC2 (current
    gear) at 10 Hz, the rest proprietary frames."""
    n = int(seconds * 1000)
    i = np.arange(n)
    t = i * 1e-3
    rpm, pedal, gear, clutch, shift, engaged, slip = _profile(t)
    lines = []
    for k in range(n):
        slot = k % 10
        time = 1_700_000_000.0 + t[k]
        if slot == 0 and k % engine_period_ms == 0:
            raw = round(rpm[k] / 0.125)
            body = f"0CF00400#FF7D7D{raw & 0xFF:02X}{raw >> 8:02X}FFFFFF"
        elif slot == 1:
            body = f"0CF00300#FF{round(pedal[k] / 0.4):02X}FFFFFFFFFFFF"
        elif slot == 2:
            out = round(rpm[k] / RATIOS[int(gear[k])] / 0.125)
            byte0 = int(engaged[k]) | 0b1100 | (int(shift[k]) << 4) | 0b11000000
            slip_raw = round(slip[k] / 0.4)
            body = f"0CF00203#{byte0:02X}{out & 0xFF:02X}{out >> 8:02X}{slip_raw:02X}FFFFFFFF"
        elif slot == 3:
            body = f"18FEF100#FF0032{0x0C | (int(clutch[k]) << 6):02X}FFFFFFFF"
        elif slot == 4 and k % 100 == 4:
            g = int(gear[k]) + 125
            body = f"18F00503#{g:02X}FFFF{g:02X}FFFFFFFF"
        elif slot == 5 and k % 50 == 5:
            raw = round((rpm[k] + 50.0) / 0.125)  # another sender, fewer frames
            body = f"0CF00401#FF7D7D{raw & 0xFF:02X}{raw >> 8:02X}FFFFFF"
        else:
            body = f"18FF{slot:02X}21#{(k * 2654435761) & 0xFFFFFFFFFFFFFFFF:016X}"
        lines.append(f"({time:.6f}) can0 {body}\n")
    path.write_text("".join(lines))
    return path


@pytest.mark.slow  # 10 s or more on 2 shared cores (issue 27's quick tier)
@pytest.mark.parametrize("chunk", [997, 20_000])
def test_reduced_run_rows_give_the_whole_files_runs(tmp_path, chunk):
    from torsion.ingest import j1939
    from torsion.ingest.manifest import manifest_from_files
    from torsion.ingest.pipeline import ingest_batch
    from torsion.ingest.readers import read
    from torsion.ingest.runs import find_runs, gear_shifts, runs_table

    log_path = write_drive_log(tmp_path / "drive.log")
    log = read(log_path)
    whole = j1939.decode(log.can_frames, source=str(log_path))
    runs = find_runs(whole, {}, file=str(log_path), name_prefix="drive")
    expected = runs_table(runs)
    # the drive holds what the reduction must keep: run-ups with pedal onsets, a tip-in, a
    # partial-throttle run, a gear change
    assert {"run_up", "tip_in"} <= set(expected["kind"])
    assert expected["onset_s"].notna().sum() >= 3
    assert set(expected["throttle"]) == {"wot", "pot"}
    assert set(expected["gear"]) == {6, 7}
    shifts = gear_shifts(whole)
    assert len(shifts) == 1

    summary = ingest_batch(
        manifest_from_files([log_path]), tmp_path / "out", progress=False, chunk_frames=chunk
    )
    entry = summary["files"][0]
    assert entry["chunks"]["count"] >= len(log.can_frames) // chunk
    got = pd.read_csv(tmp_path / "out" / "runs.csv")
    want = pd.read_csv(pd.io.common.StringIO(expected.to_csv(index=False)))
    pd.testing.assert_frame_equal(got, want, check_exact=True)
    assert entry["gear_shifts"] == shifts.to_dict(orient="records")
    for run in runs:
        saved = pd.read_csv(tmp_path / "out" / "runs" / f"{run.name}.csv")
        assert saved.iloc[:, 1].to_numpy() == pytest.approx(run.speeds_rpm["engine_speed"])


def test_a_state_held_from_its_changes_equals_every_sample():
    """A state series reduced chunk by chunk (with chunks that overlap in time, as frames out of
    order across a boundary make them) holds on any grid exactly what every sample holds, and
    gives the same changes (samples.hold and runs.gear_shifts are the readers)."""
    from torsion.ingest.runs import gear_shifts
    from torsion.ingest.samples import hold as _hold
    from torsion.ingest.spill import Series as _Series

    rng = np.random.default_rng(7)
    t = np.sort(rng.uniform(0.0, 100.0, 5000))
    t[100:103] = t[100]  # equal times
    gear = np.repeat(rng.integers(1, 13, 60), 5000 // 60 + 1)[:5000].astype(float)
    series = _Series(523)
    bounds = [0, 700, 1500, 2500, 4100, 5000]
    for number, (a, b) in enumerate(pairwise(bounds)):
        ta = t[a:b].copy()
        if number == 2:
            ta[0] = t[a - 3]  # a frame out of order: earlier than the previous chunk's last
        series.add(ta, gear[a:b], (ta[0], number, 0))
    kept_t, kept_v = series.finish()
    assert len(kept_t) < len(t) / 20  # the changes only
    truth_t = t.copy()
    truth_t[1500] = t[1497]
    order = np.argsort(truth_t, kind="stable")
    truth_t, truth_v = truth_t[order], gear[order]
    grid = np.arange(-1.0, 101.0, 0.02)
    np.testing.assert_array_equal(_hold(grid, kept_t, kept_v), _hold(grid, truth_t, truth_v))

    def table(times, values):
        return pd.DataFrame({"time_s": times, "spn": 523, "value": values, "source_address": 3})

    pd.testing.assert_frame_equal(
        gear_shifts(table(kept_t, kept_v.astype(float))), gear_shifts(table(truth_t, truth_v))
    )


def test_rows_out_of_order_by_more_than_a_chunk():
    """A sampled SPN keeps every sample: rows that arrive more than a chunk late still end in the
    whole log's stable time order, exactly. A state reduced to its changes cannot take them back
    exactly: a warning names the SPN and the first such time."""
    from torsion.ingest.spill import RunRows as _RunRows

    t = np.arange(0.0, 30.0, 0.01)
    speed = 1000.0 + 0.125 * np.round(np.arange(len(t)) % 97)
    gear = np.where(t < 15.0, 6.0, 7.0)
    arrival = [np.arange(0, 1000), np.arange(1000, 2000), np.arange(2000, len(t))]
    late = 500  # a frame logged in the first chunk's span that arrives with the third chunk
    arrival[0] = arrival[0][arrival[0] != late]
    arrival[2] = np.concatenate(([late], arrival[2]))
    rows = _RunRows()
    for rows_in in arrival:
        # a chunk is sorted by time; the late row sorts first in its chunk
        order = np.argsort(t[rows_in], kind="stable")
        rows_in = rows_in[order]
        both = np.concatenate([rows_in, rows_in])
        spn = np.repeat([190, 523], len(rows_in))
        value = np.concatenate([speed[rows_in], gear[rows_in]])
        rows.add(t[both], spn, value, np.zeros(len(both), dtype=np.int64))
    kept_t, kept_v = rows.series[(190, 0)].finish()
    np.testing.assert_array_equal(kept_t, t)  # every sample, in the log's time order
    np.testing.assert_array_equal(kept_v, speed)
    assert kept_v.dtype == np.float32  # 0.125 rpm steps: float32 holds them exactly
    (warning,) = rows.warnings("drive.log")
    assert "SPNs 523" in warning and "t = 5.000000 s" in warning


def test_what_is_kept_for_run_detection_grows_far_slower_than_the_log(tmp_path):
    """Of the drive's run-detection rows (every decoded row of the SPNs runs.py reads) the
    reduced table keeps the speeds' samples from their main sender, and of each state only its
    changes: the recipe changes gear once, and the clutch, shift, engagement and slip twice each
    (one press)."""
    from torsion.ingest import j1939
    from torsion.ingest.readers import read
    from torsion.ingest.signal_sink import SignalSink as _SignalSink
    from torsion.ingest.signal_sink import signals_schema as _signals_schema
    from torsion.ingest.spill import RUN_SPNS

    log_path = write_drive_log(tmp_path / "drive.log")
    whole = j1939.decode(read(log_path).can_frames, source=str(log_path))
    sink = _SignalSink(tmp_path, str(log_path), _signals_schema())
    for first in range(0, len(whole), 5000):
        sink.add(whole.iloc[first : first + 5000].reset_index(drop=True))
    sink.close()
    kept = sink.run_signals()
    table = kept.to_frame()
    assert len(kept) == len(table)
    pd.testing.assert_series_equal(kept["spn"], table["spn"])  # as the table it was before
    sink.discard()
    counts = table["spn"].value_counts()
    seconds = 66.0
    assert counts[190] == pytest.approx(100 * seconds, abs=2)  # 0x00 only, not 0x01's 20 Hz
    assert counts[191] == pytest.approx(100 * seconds, abs=2)
    assert counts[91] == pytest.approx(100 * seconds, abs=2)
    assert counts[523] == 1 + 1 + 1  # the first value, the change, the last sample
    for spn in (574, 598, 560, 522):
        assert counts[spn] == 3 + 1, spn  # first, press, release, last
    every = whole[whole["spn"].isin(RUN_SPNS) & whole["value"].notna()]
    # every row: 190, 91, 191 and four states at 100 Hz, 190 again at 20 Hz, the gear at 10 Hz
    assert len(every) == pytest.approx((7 * 100 + 20 + 10) * seconds, rel=0.01)
    assert len(table) == pytest.approx(3 * 100 * seconds, abs=30)


# --- the spilled series (issue 15: speeds and pedal on disk, read back block by block) ---------


def _spilled(tmp_path, t, v, pieces):
    """A series appended to a spill in the given pieces, as the sink's final rows arrive."""
    from torsion.ingest.spill import Spill as _Spill
    from torsion.ingest.spill import SpilledSamples as _SpilledSamples

    spill = _Spill(tmp_path)
    for a, b in pairwise(pieces):
        spill.append(t[a:b], v[a:b])
    spill.finish()
    return spill, _SpilledSamples(spill)


@pytest.mark.parametrize("block, cells", [(7, 5), (64, 1000), (65_536, 16_384)])
def test_spilled_samples_read_as_the_whole_series_bit_for_bit(tmp_path, monkeypatch, block, cells):
    """The spilled reader's grid mean, hold, windows and interpolation equal those of the whole
    series in memory (runs.Samples) exactly: the trapezoid sums carried across blocks are the
    whole series' cumsum, and every interpolation sees its bracketing samples. The series has
    jittered and repeated times, a gap, and a grid reaching beyond both of its ends."""
    from torsion.ingest import spill
    from torsion.ingest.samples import Samples

    monkeypatch.setattr(spill, "SPILL_BLOCK", block)
    monkeypatch.setattr(spill, "GRID_SLICE", cells)
    rng = np.random.default_rng(3)
    t = np.sort(100.0 + np.cumsum(rng.uniform(0.002, 0.018, 4000)))
    t[200:204] = t[200]  # equal times
    t[3000:] += 7.0  # a gap
    t[1999] = t[2000]  # equal times across a piece boundary below
    v = 1200.0 + 0.125 * np.round(rng.normal(0.0, 400.0, len(t)))
    spill, spilled = _spilled(tmp_path, t, v, [0, 1, 700, 2000, 2001, 3999, 4000])
    whole = Samples(t, v)
    try:
        for grid in (
            np.arange(np.ceil(t[0] / 0.02), np.floor(t[-1] / 0.02) + 1) * 0.02,
            np.arange(4000.0, 6500.0) * 0.02,  # from before the first to after the last sample
        ):
            np.testing.assert_array_equal(spilled.cell_mean(grid), whole.cell_mean(grid))
            np.testing.assert_array_equal(spilled.hold(grid), whole.hold(grid))
        for lo, hi in ((t[0], t[10]), (t[200], t[203]), (t[1990], t[2010]), (120.3, 140.7),
                       (t[-5], t[-1]), (0.0, 99.0), (t[2999] + 1.0, t[3000] - 1.0)):  # fmt: skip
            for got, want in zip(spilled.within(lo, hi), whole.within(lo, hi), strict=True):
                np.testing.assert_array_equal(got, want)
            x = np.linspace(lo, hi, 37)
            np.testing.assert_array_equal(spilled.interp(x), whole.interp(x))
            np.testing.assert_array_equal(spilled.interp(t[200:204]), whole.interp(t[200:204]))
        assert spilled.first_t == t[0] and spilled.last_t == t[-1] and len(spilled) == len(t)
        # what the order-reach note reads (ingest.orders.log_reach), to the last bit
        assert spilled.any_finite() and whole.any_finite()
        assert spilled.nanmax() == whole.nanmax()
        assert spilled.nanmean() == whole.nanmean()
        assert spilled.rate() == whole.rate()
    finally:
        spill.remove()
    assert not list(tmp_path.iterdir())  # the temporaries are gone


@pytest.mark.slow  # 10 s or more on 2 shared cores (issue 27's quick tier)
@pytest.mark.parametrize("chunk, pedal", [(997, True), (7_919, True), (997, False)])
def test_many_spill_blocks_and_grid_slices_give_the_whole_files_runs(
    tmp_path, monkeypatch, chunk, pedal
):
    """The chunked == whole-file equality of runs.csv and the run channels with blocks and grid
    slices far smaller than the drive (every carried sum and window boundary exercised), also of
    the drive without its pedal (EEC2) frames, and no temporary left in the output folder."""
    from torsion.ingest import j1939, spill
    from torsion.ingest.manifest import manifest_from_files
    from torsion.ingest.pipeline import ingest_batch
    from torsion.ingest.readers import read
    from torsion.ingest.runs import find_runs, runs_table

    monkeypatch.setattr(spill, "SPILL_BLOCK", 37)
    monkeypatch.setattr(spill, "GRID_SLICE", 29)
    log_path = write_drive_log(tmp_path / "drive.log")
    if not pedal:
        lines = log_path.read_text().splitlines(keepends=True)
        log_path.write_text("".join(line for line in lines if "0CF00300#" not in line))
    whole = j1939.decode(read(log_path).can_frames, source=str(log_path))
    assert ((whole["spn"] == 91).sum() > 0) == pedal
    runs = find_runs(whole, {}, file=str(log_path), name_prefix="drive")
    assert len(runs) >= 3
    out = tmp_path / "out"
    ingest_batch(manifest_from_files([log_path]), out, progress=False, chunk_frames=chunk)
    got = pd.read_csv(out / "runs.csv")
    want = pd.read_csv(pd.io.common.StringIO(runs_table(runs).to_csv(index=False)))
    pd.testing.assert_frame_equal(got, want, check_exact=True)
    for run in runs:
        saved = np.loadtxt(out / "runs" / f"{run.name}.csv", delimiter=",", skiprows=1)
        np.testing.assert_array_equal(saved[:, 1], run.speeds_rpm["engine_speed"])  # %.17g: exact
    assert not [p.name for p in out.iterdir() if p.name.endswith(".tmp")]


def test_spilled_rows_out_of_order_by_more_than_a_chunk_are_sorted_back(tmp_path):
    """A spilled speed whose rows arrive more than a chunk late (its file then not in time order)
    is read back and stably sorted: every sample in the whole log's time order, as in memory."""
    from torsion.ingest.spill import RunRows as _RunRows

    t = np.arange(0.0, 30.0, 0.01)
    speed = 1000.0 + 0.125 * np.round(np.arange(len(t)) % 97)
    arrival = [np.arange(0, 1000), np.arange(1000, 2000), np.arange(2000, len(t))]
    arrival[0] = arrival[0][arrival[0] != 500]
    arrival[2] = np.concatenate(([500], arrival[2]))  # logged in the first chunk's span
    rows = _RunRows(spill_to=tmp_path)
    for rows_in in arrival:
        rows_in = rows_in[np.argsort(t[rows_in], kind="stable")]
        n = len(rows_in)
        rows.add(t[rows_in], np.full(n, 190), speed[rows_in], np.zeros(n, dtype=np.int64))
    series = rows.series[(190, 0)]
    assert series.spill is not None and series.late == 1
    kept_t, kept_v = series.samples().arrays()
    np.testing.assert_array_equal(kept_t, t)
    np.testing.assert_array_equal(kept_v, speed)
    rows.remove()
    assert not list(tmp_path.iterdir())


def test_a_failing_file_leaves_no_spilled_temporaries(tmp_path, monkeypatch):
    """Run detection failing after the speeds were spilled: the file is reported as failed and
    the output folder holds no temporary of it (removed on failure as on success)."""
    from torsion.ingest import runs
    from torsion.ingest.manifest import manifest_from_files
    from torsion.ingest.pipeline import ingest_batch

    def broken(*args, **kwargs):
        raise ValueError("run detection broke")

    monkeypatch.setattr(runs, "find_runs", broken)
    log_path = write_drive_log(tmp_path / "drive.log", seconds=12.0)
    out = tmp_path / "out"
    summary = ingest_batch(manifest_from_files([log_path]), out, progress=False, chunk_frames=3000)
    assert "run detection broke" in summary["failures"][0]["error"]
    assert not [p.name for p in out.rglob("*") if p.name.endswith(".tmp")]


def test_the_real_truck_log_spilled_in_small_blocks_gives_the_whole_files_runs(
    tmp_path, monkeypatch, truck_log
):
    """The real drive (systemscyber, 30 s, gear shifts, a second sender of "not available"
    values) ingested in 997-frame chunks with spill blocks and grid slices of a few samples
    equals the whole-file method: runs.csv exactly, the gear shifts and the order-reach note."""
    import json

    from torsion.ingest import j1939, spill
    from torsion.ingest.manifest import manifest_from_files
    from torsion.ingest.orders import log_reach
    from torsion.ingest.pipeline import ingest_batch
    from torsion.ingest.readers import read
    from torsion.ingest.runs import find_runs, gear_shifts, runs_table

    monkeypatch.setattr(spill, "SPILL_BLOCK", 11)
    monkeypatch.setattr(spill, "GRID_SLICE", 13)
    log = read(truck_log)
    whole = j1939.decode(log.can_frames, source=str(truck_log))
    runs = find_runs(whole, {}, file=str(truck_log), name_prefix="truck_drive_normal")
    assert len(runs) >= 2  # the drive's run-ups (test_testlog_and_batch names r02 in 7th)
    out = tmp_path / "out"
    summary = ingest_batch(manifest_from_files([truck_log]), out, progress=False, chunk_frames=997)
    entry = summary["files"][0]
    got = pd.read_csv(out / "runs.csv")
    want = pd.read_csv(pd.io.common.StringIO(runs_table(runs).to_csv(index=False)))
    pd.testing.assert_frame_equal(got, want, check_exact=True)
    assert entry["gear_shifts"] == gear_shifts(whole).to_dict(orient="records")
    reach = [r.to_dict() for r in log_reach(log, {}, whole, {}, 2048.0)]
    assert entry["order_reach"] == json.loads(json.dumps(reach))
