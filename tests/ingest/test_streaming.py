"""Files larger than memory: MCAP test logs read one channel chunk at a time give the speeds the
in-memory path gives (second method: the same pulse train read whole)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from torsion.ingest.testlog import read_testlog

SAMPLE = Path(__file__).resolve().parents[2] / "sample_data" / "logs" / "g10_full_wot.mcap"
SENSORS = "".join(
    f'[[sensors]]\nchannel = "{name}"\nteeth = {teeth}\n{keep}\n'
    for name, teeth, keep in (
        ("flywheel", 132, "keep_orders = [3]"),
        ("gearbox_input", 60, "keep_orders = [3]"),
        ("gearbox_output", 128, ""),
        ("middle_axle", 128, ""),
        ("rear_axle", 128, ""),
    )
)


def _manifest(folder: Path, stream_above_mb: float) -> Path:
    path = folder / f"manifest_{stream_above_mb:g}.toml"
    path.write_text(
        f'[campaign]\nname = "stream"\nspeed_rate_hz = 2048\nstream_above_mb = {stream_above_mb}\n'
        f'{SENSORS}[[files]]\npath = "{SAMPLE}"\nload = "full"\n'
    )
    return path


def test_streamed_ingest_equals_the_in_memory_ingest(tmp_path):
    if not SAMPLE.is_file():
        pytest.skip(f"sample log {SAMPLE} not present")
    from torsion.ingest.manifest import load_manifest
    from torsion.ingest.pipeline import ingest_batch

    # the header-only read holds no samples
    header = read_testlog(SAMPLE, samples=False)
    assert header.channels["flywheel"].data.size == 0
    assert header.channels["flywheel"].meta["samples"] > 100_000
    results = {}
    for limit in (0.0, 1e6):  # 0: stream every file; 1e6 MB: read it whole
        out = tmp_path / f"out_{limit:g}"
        ingest_batch(load_manifest(_manifest(tmp_path, limit)), out, progress=False)
        runs = sorted((out / "runs").glob("*.csv"))
        assert len(runs) == 1
        results[limit] = np.loadtxt(runs[0], delimiter=",", skiprows=1)
    streamed, whole = results[0.0], results[1e6]
    assert streamed.shape == whole.shape
    assert streamed[:, 0] == pytest.approx(whole[:, 0])
    for column in range(1, whole.shape[1]):
        difference = np.sqrt(np.nanmean((streamed[:, column] - whole[:, column]) ** 2))
        assert difference < 1e-3 * np.nanmean(whole[:, column])


def _runs(folder: Path) -> list[np.ndarray]:
    return [np.loadtxt(p, delimiter=",", skiprows=1) for p in sorted(folder.glob("runs/*.csv"))]


@pytest.mark.parametrize("message_samples", [3000, 65536])
def test_streamed_and_in_memory_mcap_agree_within_0_01_rpm(tmp_path, monkeypatch, message_samples):
    """Issue 15: the same MCAP ingested streamed and in memory gave speeds up to several rpm
    apart. The cause: the envelope-following edge detector takes its start values (centre,
    amplitude, tooth period) from the first 8192 samples it is fed; an MCAP written in messages
    shorter than that (3000 samples here) started the streamed detector on one message only.
    The second method is the in-memory ingest of the same file."""
    if not SAMPLE.is_file():
        pytest.skip(f"sample log {SAMPLE} not present")
    import torsion.ingest.testlog_writer as testlog_writer
    from torsion.ingest.manifest import load_manifest
    from torsion.ingest.pipeline import ingest_batch
    from torsion.ingest.testlog import iter_channel_chunks

    log = read_testlog(SAMPLE)
    monkeypatch.setattr(testlog_writer, "CHUNK_SAMPLES", message_samples)
    small = testlog_writer.write_testlog(tmp_path / "small_messages.mcap", log)
    # the messages are of the size the test is about (the writer reads its own module's limit)
    name = next(iter(log.channels))
    sizes = [len(piece.data) for piece in iter_channel_chunks(small, name)]
    assert max(sizes) == min(message_samples, len(log.channels[name].data))
    manifest = tmp_path / "m.toml"
    results = {}
    for limit in (0.0, 1e6):
        text = _manifest(tmp_path, limit).read_text().replace(str(SAMPLE), str(small))
        manifest.write_text(text)
        ingest_batch(load_manifest(manifest), tmp_path / f"out_{limit:g}", progress=False)
        results[limit] = _runs(tmp_path / f"out_{limit:g}")
    assert len(results[0.0]) == len(results[1e6]) == 1
    streamed, whole = results[0.0][0], results[1e6][0]
    assert streamed.shape == whole.shape
    assert np.nanmax(np.abs(streamed - whole)) <= 0.01
