"""CAN ingest streamed in chunks (issue 15): the chunked result equals the whole-file result
exactly, and memory stays bounded by the chunk, not the file.

The truth for the equality is the second, whole-file method: ``read`` (the frames of the whole
log in one table), ``j1939.decode`` of that table and ``find_runs`` on every decoded signal, as
the workbench ingested before streaming.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

ROOT = Path(__file__).resolve().parents[2]


def write_truck_log(path: Path, seconds: float = 130.0, extras: bool = True) -> Path:
    """A candump ``-L`` log as a truck's bus carries it: EEC1 (engine speed ramping 700 to 2100
    rpm and back every 60 s), EEC2 (pedal 100 %), CCVS1 at 100 Hz, ETC2 (10th gear) at 10 Hz, and
    proprietary frames. ``extras``: a transport-protocol (BAM) session of CVW whose two packets
    straddle chunk boundaries, an interrupted BAM, non-monotonic and duplicated frames, a
    malformed line and an error frame."""
    lines = []
    n = int(seconds * 1000)
    etc2 = "87FFFF87FFFFFFFF"
    for i in range(n):
        t = 1_700_000_000.0 + i * 1e-3
        slot = i % 10
        if slot == 0:
            phase = (i * 1e-3) % 60.0
            raw = int((700 + 1400 * min(phase, 60 - phase) / 30) / 0.125)
            body = f"0CF00400#FF7D7D{raw & 0xFF:02X}{raw >> 8:02X}FFFFFF"
        elif slot == 1:
            body = "0CF00300#FFFAFFFFFFFFFFFF"  # EEC2: pedal 250 * 0.4 % = 100 %
        elif slot == 2:
            body = "18FEF100#FF0032FFFFFFFFFF"  # CCVS1: 50 km/h
        elif slot == 3 and i % 100 == 3:
            body = f"18F00503#{etc2}"
        else:
            body = f"18FF{slot:02X}21#{(i * 2654435761) & 0xFFFFFFFFFFFFFFFF:016X}"
        lines.append(f"({t:.6f}) can0 {body}\n")
    if extras:
        # CVW (PGN 65136 = 0xFE70) in a BAM of 9 bytes from 0x21: weight 0x0FA0 * 10 kg = 40 t
        bam = "18ECFF21#20090002FF70FE00"
        lines[5004] = f"({1_700_000_000 + 5.004:.6f}) can0 {bam}\n"
        lines[5054] = f"({1_700_000_000 + 5.054:.6f}) can0 18EBFF21#01FFFFA00FFFFFFF\n"
        lines[5104] = f"({1_700_000_000 + 5.104:.6f}) can0 18EBFF21#02FFFFFFFFFFFFFF\n"
        # a BAM interrupted by a new announcement, and one open at the end of the log
        lines[9004] = f"({1_700_000_000 + 9.004:.6f}) can0 18ECFF22#20090002FF70FE00\n"
        lines[9504] = f"({1_700_000_000 + 9.504:.6f}) can0 18ECFF22#20090002FF70FE00\n"
        lines[n - 6] = f"({1_700_000_000 + (n - 6) * 1e-3:.6f}) can0 18ECFF23#20090002FF70FE00\n"
        # two frames swapped (non-monotonic), a duplicate, a malformed line, an error frame
        lines[20005], lines[20006] = lines[20006], lines[20005]
        lines.insert(30007, lines[30007])
        lines.insert(40008, "(1700000040.008500) can0 XYZ#00\n")
        lines.insert(50009, "(1700000050.009500) can0 20000004#0000000000000000\n")
    path.write_text("".join(lines))
    return path


def _plain(table: pd.DataFrame) -> pd.DataFrame:
    """Values only: categoricals as text, the nullable SPN as plain numbers."""
    out = table.reset_index(drop=True).copy()
    for column in out.columns:
        if isinstance(out[column].dtype, pd.CategoricalDtype) or out[column].dtype == object:
            out[column] = out[column].astype(str)
    out["spn"] = out["spn"].astype("float64")
    return out


@pytest.mark.slow  # 10 s or more on 2 shared cores (issue 27's quick tier)
def test_chunked_ingest_equals_the_whole_file(tmp_path):
    from torsion.ingest import j1939
    from torsion.ingest.manifest import manifest_from_files
    from torsion.ingest.pipeline import ingest_batch
    from torsion.ingest.readers import read
    from torsion.ingest.runs import find_runs, runs_table

    log_path = write_truck_log(tmp_path / "truck.log")
    # the whole-file method
    log = read(log_path)
    warnings = list(log.warnings)
    whole = j1939.decode(log.can_frames, warnings=warnings, source=str(log_path))
    runs = find_runs(whole, {}, file=str(log_path), name_prefix="truck")
    assert len(runs) >= 2  # the log holds two rising ramps
    assert (whole["spn"] == 1760).sum() == 1  # the BAM straddling chunks was reassembled
    assert len(log.can_frames) > 100_000

    chunk = 997  # chunks end inside the BAM session, the swap and the duplicate's neighbourhood
    summary = ingest_batch(
        manifest_from_files([log_path]), tmp_path / "out", progress=False, chunk_frames=chunk
    )
    entry = summary["files"][0]
    assert entry["chunks"]["count"] > 100
    assert entry["frames"] == len(log.can_frames)
    # identical warnings, text for text (frame checks and transport sessions across chunks)
    # (beside the order-reach note of the whole file, ingest.orders)
    decoding = [w for w in entry["warnings"] if "carries engine order" not in w]
    assert decoding == warnings
    assert any("non-monotonic" in w for w in warnings)
    assert any("duplicate frames" in w for w in warnings)
    assert any("interrupted by a new announcement" in w for w in warnings)
    assert any("incomplete at the end of the log" in w for w in warnings)
    assert any("malformed lines" in w for w in warnings)
    assert any("error frames" in w for w in warnings)

    chunked = pd.read_parquet(tmp_path / "out" / "signals.parquet")
    assert set(chunked["file"].astype(str)) == {str(log_path)}
    pd.testing.assert_frame_equal(
        _plain(chunked.drop(columns="file")), _plain(whole), check_exact=True
    )
    expected_runs = runs_table(runs)
    got_runs = pd.read_csv(tmp_path / "out" / "runs.csv")
    assert list(got_runs["run"]) == list(expected_runs["run"])
    for column in ("start_s", "end_s", "start_rpm", "end_rpm"):
        assert got_runs[column].to_numpy() == pytest.approx(expected_runs[column].to_numpy())
    for run in runs:
        saved = np.loadtxt(tmp_path / "out" / "runs" / f"{run.name}.csv", delimiter=",", skiprows=1)
        reference = next(iter(run.speeds_rpm.values()))
        assert saved[:, 1] == pytest.approx(reference, rel=1e-9)
    # the ranges of the summary, from chunks, equal the whole table's
    rpm = whole.loc[whole["role"] == "engine_speed", "value"].dropna()
    assert entry["ranges"]["engine_speed [rpm]"] == [rpm.min(), rpm.max()]


def test_run_detection_reads_every_spn_it_uses():
    """The SPNs kept in memory for run detection cover every SPN ``ingest/runs.py`` reads."""
    from torsion.ingest.spill import RUN_SPNS

    source = (ROOT / "ingest" / "runs.py").read_text(encoding="utf-8")
    used = {int(n) for n in re.findall(r"_spn_series\(\s*signals\s*,\s*(\d+)\s*\)", source)}
    for line in re.findall(r"for spn, \w+ in \(([^\n]*)\):", source):  # SPNs read in a loop
        used |= {int(n) for n in re.findall(r"\((\d+),", line)}
    assert used, "no SPN found in ingest/runs.py"
    assert used <= set(RUN_SPNS), sorted(used - set(RUN_SPNS))


_MEASURE = """
import json, sys, tracemalloc
import pyarrow as pa
from torsion.ingest.manifest import manifest_from_files
from torsion.ingest.pipeline import ingest_batch
warm, log, out, chunk = sys.argv[1], sys.argv[2], sys.argv[3], int(sys.argv[4])
ingest_batch(manifest_from_files([warm]), out + "_warm", progress=False, chunk_frames=chunk)
tracemalloc.start()
summary = ingest_batch(manifest_from_files([log]), out, progress=False, chunk_frames=chunk)
python_peak = tracemalloc.get_traced_memory()[1]
print(json.dumps({"python": python_peak, "arrow": pa.default_memory_pool().max_memory(),
                  "chunk": summary["files"][0]["chunks"]["largest_bytes"],
                  "count": summary["files"][0]["chunks"]["count"]}))
"""


def _peak(warm: Path, log: Path, out: Path, chunk: int) -> dict:
    done = subprocess.run(
        [sys.executable, "-c", _MEASURE, str(warm), str(log), str(out), str(chunk)],
        capture_output=True,
        text=True,
        check=True,
    )
    return json.loads(done.stdout.strip().splitlines()[-1])


@pytest.mark.slow  # 10 s or more on 2 shared cores (issue 27's quick tier)
def test_streamed_ingest_memory_is_bounded_by_the_chunk(tmp_path):
    """Peak allocations (Python and NumPy objects by tracemalloc, Arrow's pool by its high-water
    mark) of a 400 000-frame ingest in 50 000-frame chunks stay under 3x the largest chunk's
    frames + signals tables (issue 15); read as one chunk, the same file needs far more, so
    the bound is the chunk's and not a property of the file."""
    warm = write_truck_log(tmp_path / "warm.log", seconds=2.0, extras=False)
    log = write_truck_log(tmp_path / "big.log", seconds=400.0, extras=False)
    streamed = _peak(warm, log, tmp_path / "streamed", 50_000)
    assert streamed["count"] >= 8
    assert streamed["python"] + streamed["arrow"] < 3 * streamed["chunk"], streamed
    whole = _peak(warm, log, tmp_path / "whole", 10**9)
    assert whole["count"] == 1
    assert whole["python"] > 4 * (streamed["python"] + streamed["arrow"]), (whole, streamed)


_DIE = """
import os, sys
from torsion.ingest import pipeline, signal_sink
from torsion.ingest.manifest import manifest_from_files
calls = []
original = signal_sink.SignalSink.add
def add(self, signals):
    original(self, signals)
    calls.append(1)
    if len(calls) == 3:
        os._exit(9)  # as a kill -9 would: no clean-up runs
signal_sink.SignalSink.add = add
pipeline.ingest_batch(manifest_from_files([sys.argv[1]]), sys.argv[2], progress=False,
                      chunk_frames=5000)
"""


def test_a_killed_first_ingest_leaves_no_part_file_after_the_rerun(tmp_path):
    """A process killed while streaming (the very first ingest into a folder) leaves its
    Parquet part file; the folder is marked incomplete and the next ingest removes it."""
    from torsion.ingest.manifest import manifest_from_files
    from torsion.ingest.pipeline import ingest_batch

    from torsion import fileio

    log = write_truck_log(tmp_path / "truck.log", seconds=30.0, extras=False)
    out = tmp_path / "out"
    done = subprocess.run([sys.executable, "-c", _DIE, str(log), str(out)], capture_output=True)
    assert done.returncode == 9, done.stderr
    assert list(out.glob(".signals.parquet.*.tmp"))  # the part of the killed run
    assert fileio.incomplete_stage(out) == "ingest"
    ingest_batch(manifest_from_files([log]), out, progress=False, chunk_frames=5000)
    assert not list(out.rglob("*.tmp"))
    assert fileio.incomplete_stage(out) is None
    assert len(pd.read_parquet(out / "signals.parquet")) > 0
