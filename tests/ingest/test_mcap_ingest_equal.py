"""The sample campaign's MCAP ingest after its speed-ups (issue 29) against the path before them,
and a format-1 log kept as a fixture.

- ``tests/ingest/data/t10_full_tipin_format1.mcap``: the sample tip-in
  ``sample_data/logs/t10_full_tipin.mcap`` written in format 1 (base64 payloads in JSON, what
  the sample campaign was before it became format 2): both read to the same log, and ingest to
  the same run files.
- The ingest of two sample logs (a pulse-train run-up and a counter-card tip-in) compared with
  the same ingest through the code the speed-ups replaced, put back for the comparison:
  scipy's ``CubicSpline`` for the resampling spline and ``%.17g`` text for the run CSVs. Every
  output file is the same byte for byte, the run CSVs number for number (every float64 bit).
"""

from __future__ import annotations

import filecmp
from pathlib import Path

import numpy as np
from torsion.ingest.manifest import load_manifest
from torsion.ingest.pipeline import ingest_batch
from torsion.ingest.testlog import read_testlog

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "sample_data" / "manifest.toml"
FORMAT1 = Path(__file__).resolve().parent / "data" / "t10_full_tipin_format1.mcap"
FORMAT2 = ROOT / "sample_data" / "logs" / "t10_full_tipin.mcap"
STAGE_FILES = {".torsion-stage.json", ".torsion.lock"}  # hold sizes and hashes of the CSVs


def _format_version(path: Path) -> str:
    from mcap.reader import make_reader

    with open(path, "rb") as handle:
        for record in make_reader(handle).iter_metadata():
            if record.name == "torsion.format":
                return record.metadata["version"]
    return ""


def _ingest(out: Path, names: list[str], manifest_path: Path = SAMPLE, paths=None) -> Path:
    manifest = load_manifest(manifest_path)
    manifest.files = [f for f in manifest.files if f.path.name in names]
    assert len(manifest.files) == len(names)
    if paths is not None:
        for entry in manifest.files:
            entry.path = paths[entry.path.name]
    ingest_batch(manifest, out, progress=False)
    return out


def _speed_columns(path: Path) -> tuple[str, np.ndarray]:
    header = path.read_text().splitlines()[0]
    return header, np.loadtxt(path, delimiter=",", skiprows=1, ndmin=2)


def _assert_same_outputs(a: Path, b: Path) -> int:
    """Every file of ingest folder ``a`` equal to ``b``'s (run CSVs number for number, the
    summary but for the file names); returns the number of run CSVs compared."""
    names = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    assert names == sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    csvs = 0
    for rel in names:
        if rel.name in STAGE_FILES:
            continue
        if rel.suffix == ".csv" and rel.name != "runs.csv":
            (head_a, x), (head_b, y) = _speed_columns(a / rel), _speed_columns(b / rel)
            assert head_a == head_b, rel
            assert x.shape == y.shape and len(x) > 1000, rel
            assert np.array_equal(x.view(np.int64), y.view(np.int64)), rel  # NaN cells too
            csvs += 1
        elif rel.name != "summary.json":
            assert filecmp.cmp(a / rel, b / rel, shallow=False), rel
    return csvs


def test_the_format1_fixture_reads_as_the_format2_sample_log():
    assert _format_version(FORMAT1) == "1" and _format_version(FORMAT2) == "2"
    old, new = read_testlog(FORMAT1), read_testlog(FORMAT2)
    assert not old.warnings and not new.warnings
    assert old.metadata == new.metadata and old.metadata["gear"] == 10
    assert (
        sorted(old.edges)
        == sorted(new.edges)
        == [
            "flywheel",
            "gearbox_input",
            "gearbox_output",
            "middle_axle",
            "rear_axle",
        ]
    )
    for name, channel in new.edges.items():
        assert np.array_equal(old.edges[name].edge_times_s, channel.edge_times_s), name
        assert old.edges[name].meta == channel.meta, name
    assert len(new.can_frames) == 604 and old.can_frames.equals(new.can_frames)


def test_the_format1_fixture_ingests_to_the_same_runs(tmp_path):
    copy = tmp_path / "format1" / FORMAT2.name  # its runs named as the sample log's
    copy.parent.mkdir()
    copy.write_bytes(FORMAT1.read_bytes())
    new = _ingest(tmp_path / "new", [FORMAT2.name])
    old = _ingest(tmp_path / "old", [FORMAT2.name], paths={FORMAT2.name: copy})
    assert _assert_same_outputs(old / "runs", new / "runs") == 1
    runs = (old / "runs.csv").read_text().replace(str(copy), str(FORMAT2))
    assert runs == (new / "runs.csv").read_text() and "t10_full_tipin_t01" in runs


def _ingest_before(out: Path, names: list[str], monkeypatch) -> Path:
    with monkeypatch.context() as patch:
        import io

        from scipy.interpolate import CubicSpline
        from torsion.ingest import folder, speed

        from torsion import fileio

        patch.setattr(
            speed,
            "natural_spline",
            lambda x, y, at: CubicSpline(x, y, bc_type="natural", extrapolate=False)(at),
        )

        def savetxt_rows(values, stream):
            text = io.StringIO()
            fileio.write_csv_rows(text, np.column_stack(values), "%.17g")
            stream.write(text.getvalue().encode())

        patch.setattr(folder, "_write_exact_csv_rows", savetxt_rows)
        return _ingest(out, names)


def test_sample_logs_ingest_as_before_the_speed_ups(tmp_path, monkeypatch):
    names = ["g10_full_wot.mcap", "t10_full_tipin.mcap"]  # pulse trains; counter-card edges
    new = _ingest(tmp_path / "new", names)
    old = _ingest_before(tmp_path / "old", names, monkeypatch)
    assert _assert_same_outputs(old, new) == 2
    # the old path wrote %.17g text, the new one the shortest text of the same float64s
    csv = next((old / "runs").glob("g10*.csv")).relative_to(old)
    old_cells = (old / csv).read_text().splitlines()[1].split(",")
    new_cells = (new / csv).read_text().splitlines()[1].split(",")
    assert old_cells == [f"{float(c):.17g}" for c in old_cells]
    assert [float(c) for c in new_cells] == [float(c) for c in old_cells]
    assert sum(map(len, new_cells)) < sum(map(len, old_cells))


def test_an_ingest_of_edge_logs_loads_no_numba_nor_scipy_interpolate(tmp_path):
    """numba comes with the first pulse signal (ingest.edges), scipy.interpolate not at all (the
    spline is ingest.speed.natural_spline): a fresh process ingesting a counter-card log has
    neither, and gives its run."""
    import json
    import subprocess
    import sys

    code = f"""
import json, sys
from torsion.ingest.manifest import load_manifest
from torsion.ingest.pipeline import ingest_batch
manifest = load_manifest({str(SAMPLE)!r})
manifest.files = [f for f in manifest.files if f.path.name == "t10_full_tipin.mcap"]
summary = ingest_batch(manifest, {str(tmp_path / "out")!r}, progress=False)
print(json.dumps([summary["runs"], "numba" in sys.modules, "scipy.interpolate" in sys.modules]))
"""
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, check=True, timeout=300
    )
    runs, numba, interpolate = json.loads(done.stdout.strip().splitlines()[-1])
    assert runs == 1 and not numba and not interpolate
