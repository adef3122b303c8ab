"""TrackingSettings as the API of track_run; TrackingResult saved and loaded with its settings."""

from __future__ import annotations

import json

import numpy as np
import pytest
from torsion.ingest.tracking import (
    TrackingError,
    TrackingResult,
    TrackingSettings,
    track_folder,
    track_run,
)
from torsion.ingest.tracking import synthetic as sy

import torsion.cli.main


@pytest.fixture(scope="module")
def run():
    return sy.study_like_run(sweep_factor=2.0, rate_hz=2048.0)


def _assert_equal_results(a: TrackingResult, b: TrackingResult) -> None:
    assert a.to_json_dict() == b.to_json_dict()
    assert a.tracking == b.tracking
    assert np.array_equal(a.time_s, b.time_s) and np.array_equal(a.reference_rpm, b.reference_rpm)
    for name, ch in a.channels.items():
        other = b.channels[name]
        for kind in ("frequency_map", "order_map"):
            ma, mb = getattr(ch, kind), getattr(other, kind)
            assert (ma is None) == (mb is None)
            if ma is not None:
                assert np.array_equal(ma.rms_lines, mb.rms_lines)
                assert np.array_equal(ma.axis, mb.axis) and ma.resolution == mb.resolution
        for o, track in ch.orders.items():
            t2 = other.orders[o]
            assert track.resonance == t2.resonance
            for f in ("rpm", "time_s", "amplitude_rpm", "phase_deg", "envelope_rpm"):
                x, y = getattr(track, f), getattr(t2, f)
                assert (x is None and y is None) or np.array_equal(x, y)


def test_settings_object_and_keywords_give_the_same_result(run):
    settings = TrackingSettings(orders=(3.0,), method="vkf", maps=False)
    by_object = track_run(run, settings)
    by_keywords = track_run(run, orders=(3,), method="vkf", maps=False)
    assert by_object.tracking == by_keywords.tracking == settings
    assert by_object.to_json_dict() == by_keywords.to_json_dict()
    # overrides apply over a settings object; a bare order sequence is still accepted
    assert track_run(run, settings, orders=(3, 6)).tracking.orders == (3.0, 6.0)
    assert track_run(run, (3,), maps=True).tracking.orders == (3.0,)
    with pytest.raises(TrackingError, match="unknown tracking setting"):
        track_run(run, settings, bandwith_hz=4.0)


@pytest.mark.parametrize("method", ["vkf", "map"])
def test_saved_result_loads_back_equal(run, tmp_path, method):
    result = track_run(run, orders=(3, 6), method=method)
    path = result.save(tmp_path)
    assert path == tmp_path / f"{run.name}.json" and path.with_suffix(".npz").is_file()
    loaded = TrackingResult.load(path)
    _assert_equal_results(result, loaded)
    # the stored settings track the run again the same way
    again = track_run(run, loaded.tracking)
    assert again.to_json_dict() == result.to_json_dict()
    d = json.loads(path.read_text())
    assert d["settings"]["tracking"]["method"] == method
    assert not list(tmp_path.glob(".*tmp"))


def test_load_names_what_is_wrong(tmp_path):
    plain = tmp_path / "plain.json"
    plain.write_text('{"reference": "flywheel"}')
    with pytest.raises(TrackingError, match="not a saved tracking result"):
        TrackingResult.load(plain)


def _write_ingest_folder(root, runs):
    (root / "runs").mkdir(parents=True)
    rows = ["run,gear,load"]
    for name, r in runs.items():
        names = list(r.speeds_rpm)
        with (root / "runs" / f"{name}.csv").open("w") as f:
            f.write("time [s]," + ",".join(f"{n} [rpm]" for n in names) + "\n")
            data = np.column_stack([r.time_s] + [r.speeds_rpm[n] for n in names])
            np.savetxt(f, data, delimiter=",", fmt="%.9f")
        rows.append(f"{name},10,full")
    (root / "runs.csv").write_text("\n".join(rows) + "\n")


def test_a_folder_is_tracked_run_by_run(tmp_path):
    runs = {
        "up": sy.study_like_run(2.0, 1024.0),
        "down": sy.study_like_run(2.0, 1024.0, direction="down"),
    }
    _write_ingest_folder(tmp_path / "ingest", runs)
    settings = TrackingSettings(orders=(3.0,), method="vkf", maps=False)
    done = track_folder(tmp_path / "ingest", tmp_path / "out", settings)
    assert [d.name for d in done] == ["up", "down"] and not any(d.error for d in done)
    for d in done:
        loaded = TrackingResult.load(d.saved)
        assert loaded.tracking == settings
        # truth: study_like_run's gearbox-input resonance at 850 rpm (synthetic.py)
        r = loaded.order("gearbox_input", 3).resonance
        assert r.is_resonance and r.critical_rpm == pytest.approx(850.0, abs=10.0)
    # the command line does the same
    rc = torsion.cli.main.main(
        ["track", str(tmp_path / "ingest"), "--method", "vkf", "--out", str(tmp_path / "cli")]
    )
    assert rc == 0
    assert sorted(p.name for p in (tmp_path / "cli").glob("*.json")) == ["down.json", "up.json"]
    assert TrackingResult.load(tmp_path / "cli" / "up.json").tracking.method == "vkf"
