"""The results folder's journal (``torsion.fileio``): one fsync per file written (its
announcement, before its temporary exists), one for the journal's header and one for the index
at the commit; the size-and-hash lines are flushed (a killed run's journal still has them)."""

import json
import os

import pytest

from torsion import fileio


@pytest.fixture
def fsyncs(monkeypatch):
    """The file name of every fsync'd descriptor, in order."""
    names: list[str] = []
    real = os.fsync

    def counting(fd):
        names.append(os.path.basename(os.readlink(f"/proc/self/fd/{fd}")))
        real(fd)

    monkeypatch.setattr(fileio.os, "fsync", counting)
    return names


def _write(folder, name: str, text: str) -> None:
    with fileio.atomic_path(folder / name) as tmp:
        tmp.write_text(text)


def test_one_fsync_per_file_and_one_per_commit(tmp_path, fsyncs):
    with fileio.results_stage(tmp_path, "ingest"):
        for i in range(3):
            _write(tmp_path, f"f{i}.csv", f"{i}\n")
    journal = [n for n in fsyncs if n == fileio.JOURNAL_NAME]
    assert len(journal) == 1 + 3  # the header, then each file's announcement
    assert len(fsyncs) == 1 + 3 + 1  # and the index, written atomically at the commit
    index = json.loads((tmp_path / fileio.INDEX_NAME).read_text())
    assert sorted(index["stages"]["ingest"]["records"]) == ["f0.csv", "f1.csv", "f2.csv"]


def test_an_interrupted_run_keeps_its_records(tmp_path, fsyncs):
    """Killed (here: an exception) after two files: the journal holds both with size and hash,
    flushed without their own fsync, and the next run trusts them (removes them as stale)."""
    with pytest.raises(RuntimeError), fileio.results_stage(tmp_path, "ingest"):
        _write(tmp_path, "a.csv", "1\n")
        _write(tmp_path, "b.csv", "22\n")
        raise RuntimeError("killed")
    lines = (tmp_path / fileio.JOURNAL_NAME).read_text().splitlines()
    done = [json.loads(line) for line in lines[1:] if "sha256" in line]
    assert [(d["path"], d["size"]) for d in done] == [("a.csv", 2), ("b.csv", 3)]
    with fileio.results_stage(tmp_path, "ingest"):
        _write(tmp_path, "a.csv", "1\n")
    assert (tmp_path / "a.csv").exists() and not (tmp_path / "b.csv").exists()
    assert not (tmp_path / fileio.JOURNAL_NAME).exists()


def test_an_ingest_fsyncs_once_per_file(tmp_path, fsyncs):
    """A sample log's ingest: its run CSV, sensors sidecar, runs.csv, signals.parquet and
    summary.json are each fsynced once (their announcements), with the header and the index."""
    from pathlib import Path

    from torsion.ingest.manifest import load_manifest
    from torsion.ingest.pipeline import ingest_batch

    manifest = load_manifest(Path(__file__).resolve().parents[2] / "sample_data" / "manifest.toml")
    manifest.files = [f for f in manifest.files if f.path.name == "t10_full_tipin.mcap"]
    ingest_batch(manifest, tmp_path / "out", progress=False)
    index = json.loads((tmp_path / "out" / fileio.INDEX_NAME).read_text())
    written = index["stages"]["ingest"]["records"]
    assert len(written) >= 5 and any(name.endswith(".sensors.json") for name in written)
    assert fsyncs.count(fileio.JOURNAL_NAME) == 1 + len(written)
    assert len(fsyncs) == 1 + len(written) + 1
