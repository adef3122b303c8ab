"""Ingest records file paths as the user gave them, not resolved through symlinks (issue 14
item 8): with the test data reached through a symlinked folder (as a symlinked
TORSION_TEST_DATA does), the summary, runs.csv and signals.parquet name the symlinked path."""

from __future__ import annotations

import json
import os

import pandas as pd
import pytest

from .conftest import external_file

LOG = "systemscyber/truck_drive_normal.log"


@pytest.fixture
def linked(tmp_path):
    """The real data folder reached through a symlink; returns (link folder, log through it)."""
    real = external_file(LOG)
    data = real.parents[1]
    link = tmp_path / "linked_data"
    os.symlink(data, link, target_is_directory=True)
    given = link / LOG
    assert given.resolve() == real.resolve() and str(given) != str(given.resolve())
    return link, given


def _recorded(out) -> tuple[str, set[str], set[str]]:
    summary = json.loads((out / "summary.json").read_text())
    runs = pd.read_csv(out / "runs.csv")
    signals = pd.read_parquet(out / "signals.parquet", columns=["file"])
    return (
        summary["files"][0]["file"],
        set(runs["file"].astype(str)),
        set(signals["file"].astype(str)),
    )


def test_files_on_the_command_line_are_recorded_as_given(linked, tmp_path):
    from torsion.cli.main import main

    _, given = linked
    out = tmp_path / "out"
    assert main(["ingest", str(given), "--out", str(out), "--quiet"]) == 0
    file, runs, signals = _recorded(out)
    assert file == str(given)
    assert runs == {str(given)}  # the log holds runs (truck_drive_normal_r01 …)
    assert signals == {str(given)}


def test_manifest_paths_are_joined_to_the_manifest_folder_not_resolved(linked, tmp_path):
    from torsion.ingest.manifest import load_manifest
    from torsion.ingest.pipeline import ingest_batch

    link, given = linked
    manifest = tmp_path / "campaign.toml"
    manifest.write_text(f'[[files]]\npath = "{link.name}/{LOG}"\nload = "full"\n')
    entry = load_manifest(manifest).files[0]
    assert str(entry.path) == str(tmp_path / link.name / LOG)
    out = tmp_path / "out"
    ingest_batch(load_manifest(manifest), out, progress=False)
    file, runs, signals = _recorded(out)
    assert file == str(given) and runs == {str(given)} and signals == {str(given)}


def test_a_symlinked_input_is_still_protected(linked, tmp_path):
    """Paths are kept as given, but inputs are compared resolved: an output folder that is the
    input's real folder, reached another way, is still refused."""
    from torsion.cli.main import main

    _, given = linked
    code = main(["ingest", str(given), "--out", str(given.resolve().parent), "--quiet"])
    assert code == 2
