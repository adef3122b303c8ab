"""``torsion run``: the whole chain on a hand-written manifest.

Independent truths: the separate stages (``torsion calibrate`` on the same ingested folder gives
the same calibrated parameters as the chain), the resume rule (a second run with ``--resume``
skips every finished stage and changes no result), and real CAN logs (CAN-only runs cannot
carry the 3rd order: the chain ends with a clear message, exit 2 and no traceback).
"""

from __future__ import annotations

import json
import math
import os
import tomllib
from pathlib import Path

import pytest

from torsion.cli.main import main

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "sample_data"
EXTERNAL = Path(os.environ.get("TORSION_TEST_DATA", ROOT.parent / "shared" / "data" / "external"))


def _manifest(tmp_path: Path, runs: list[str], tip_ins: tuple[str, ...] = ()) -> Path:
    sensors = (SAMPLE / "manifest.toml").read_text(encoding="utf-8")
    head = sensors[: sensors.index("[[files]]")]
    text = head.replace('name = "6x4 truck', 'name = "two runs of the 6x4 truck')
    for stem in runs:
        gear = int(stem[1:3])
        load, throttle = stem.split("_")[1:3]
        text += (
            f'\n[[files]]\npath = "{(SAMPLE / "logs" / stem).as_posix()}.mcap"\n'
            f'gear = {gear}\nload = "{load}"\nthrottle = "{throttle}"\n'
        )
    for stem in tip_ins:
        text += (
            f'\n[[files]]\npath = "{(SAMPLE / "logs" / stem).as_posix()}.mcap"\n'
            f'gear = {int(stem[1:3])}\nload = "{stem.split("_")[1]}"\nthrottle = "wot"\n'
        )
    text += (
        '\n[tracking]\norders = [3]\nmethod = "vkf"\n'
        '\n[calibration]\nfree = ["damper.main_stiffness"]\nfidelity = "modal"\nfits = "joint"\n'
    )
    path = tmp_path / "campaign.toml"
    path.write_text(text, encoding="utf-8")
    return path


@pytest.mark.slow
def test_run_matches_the_separate_stages_and_resumes(tmp_path, capsys):
    if not (SAMPLE / "logs" / "g10_full_wot.mcap").is_file():
        pytest.skip("sample campaign not present")
    manifest = _manifest(tmp_path, ["g10_full_wot", "g10_empty_wot"], ("t10_full_tipin",))
    out = tmp_path / "results"
    assert main(["run", str(manifest), "--out", str(out), "--no-rrd", "--workers", "2"]) == 0
    printed = capsys.readouterr()
    assert "two runs of the 6x4 truck" in printed.out
    for part in ("ingest/runs.csv", "calibration/parameters.toml", "report.html"):
        assert (out / part).is_file(), part
    runs = (out / "ingest" / "runs.csv").read_text().splitlines()[1:]
    assert len(runs) == 3
    # every run is tracked once, the tip-in too: the report re-tracks none of them
    tip_in = [r.split(",")[0] for r in runs if ",tip_in," in r]
    assert len(tip_in) == 1 and (out / "tracking" / f"{tip_in[0]}.json").is_file()
    assert "had no tracking JSON" not in (out / "warnings.txt").read_text(encoding="utf-8")
    for run in (r.split(",")[0] for r in runs if ",tip_in," not in r):
        measured = json.loads((out / "tracking" / f"{run}.json").read_text())
        simulated = json.loads((out / "simulation" / f"{run}.json").read_text())
        # the simulation is tracked with the measurement's settings, stored with both
        assert measured["settings"]["tracking"] == simulated["settings"]["tracking"]
        assert measured["settings"]["tracking"]["method"] == "vkf"
        # saved with its arrays: the report draws from it without tracking the run again
        from torsion.reports.report.figures import tracked_for_figures

        saved = out / "tracking" / f"{run}.json"
        loaded = tracked_for_figures(
            str(tmp_path / "no-such.csv"), measured, ["gearbox_input"], str(saved)
        )
        assert loaded.channels["gearbox_input"].frequency_map is not None
    html = (out / "report.html").read_text(encoding="utf-8")
    assert "two runs of the 6x4 truck" in html  # the title is the campaign's name

    # the separate stage on the same ingested runs gives the same calibration
    separate = tmp_path / "separate"
    args = ["calibrate", str(out / "ingest"), "--free", "damper.main_stiffness"]
    args += ["--tracking", "vkf", "--fits", "joint", "--out", str(separate), "--quiet"]
    args += ["--fidelity", "modal"]  # the run's [calibration] default (calibrate's is corrected)
    assert main(args) == 0
    chain = tomllib.loads((out / "calibration" / "parameters.toml").read_text())
    alone = tomllib.loads((separate / "parameters.toml").read_text())
    assert chain["damper"]["main_stiffness"] == alone["damper"]["main_stiffness"]

    # --resume: every stage finished with the same inputs is skipped, results unchanged
    before = (out / "calibration" / "calibration.json").read_bytes()
    report = (out / "report.html").stat().st_mtime_ns
    warnings = (out / "warnings.txt").read_text(encoding="utf-8")
    assert main(["run", str(manifest), "--out", str(out), "--no-rrd", "--resume"]) == 0
    printed = capsys.readouterr()
    # the report too: made from the same stages, it is not rendered again (issue 27)
    assert "skipped (--resume): ingest, track, calibrate, simulate, report" in printed.out
    assert (out / "calibration" / "calibration.json").read_bytes() == before
    assert (out / "report.html").stat().st_mtime_ns == report
    assert (out / "warnings.txt").read_text(encoding="utf-8") == warnings  # the report's too
    # torsion run says what it found: each calibrated value with its error, unit and change
    found = next(line for line in printed.out.splitlines() if line.startswith("damper.main_"))
    saved = tomllib.loads((out / "calibration" / "parameters.toml").read_text())
    si = float(saved["damper"]["main_stiffness"].split()[0])  # "23681.27 N*m/rad"
    assert "Nm/deg" in found and "%" in found and "fit quality: chi2/dof" in printed.out
    assert float(found.split()[2]) == pytest.approx(si * math.pi / 180, abs=0.05)  # 4 digits


def test_can_only_logs_end_with_a_clear_message(tmp_path, capsys):
    log = EXTERNAL / "systemscyber" / "truck_drive_normal.log"
    if not log.is_file():
        pytest.skip(f"real CAN log {log} not present (set TORSION_TEST_DATA)")
    manifest = tmp_path / "can.toml"
    manifest.write_text(
        f'[campaign]\nname = "CAN only"\nload = "full"\n\n[[files]]\npath = "{log.as_posix()}"\n'
        '\n[calibration]\nfree = ["damper.main_stiffness"]\n',
        encoding="utf-8",
    )
    rc = main(["run", str(manifest), "--out", str(tmp_path / "out"), "--no-rrd", "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2
    assert "Traceback" not in err
    assert "pickup or encoder" in err and "truck_drive_normal_r01" in err
    # --orders: the campaign's orders, tracked and calibrated. Order 1 reaches 28 Hz at the
    # runs' 1700 rpm, beyond 45 % of the 50 Hz CAN engine speed (EEC1 every 20 ms): refused,
    # naming that rate; order 0.5 is tracked from it, and the chain still ends with a message
    # naming what is missing
    args = ["run", str(manifest), "--no-rrd", "--quiet", "--orders"]
    rc = main([*args, "1", "--out", str(tmp_path / "one")])
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err and "pickup or encoder" in err
    assert "source rate of channel 'engine_speed'" in err
    out = tmp_path / "low"
    rc = main([*args, "0.5", "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2 and "Traceback" not in err and "pickup or encoder" in err
    saved = out / "tracking" / "truck_drive_normal_r01.json"
    tracked = json.loads(saved.read_text(encoding="utf-8"))
    assert tracked["settings"]["tracking"]["orders"] == [0.5]
    # calibrate alone says why there is no target, run by run
    args = ["calibrate", str(out / "ingest"), "--orders", "0.5", "--out", str(tmp_path / "c")]
    assert main([*args, "--quiet"]) == 2
    err = capsys.readouterr().err
    assert "no target in these runs (run truck_drive_normal_r01: " in err


@pytest.mark.slow  # 10 s or more on 2 shared cores (issue 27's quick tier)
def test_run_without_calibration_says_so(tmp_path, capsys):
    if not (SAMPLE / "logs" / "g10_full_wot.mcap").is_file():
        pytest.skip("sample campaign not present")
    manifest = _manifest(tmp_path, ["g10_full_wot"])
    text = manifest.read_text(encoding="utf-8")
    manifest.write_text(text[: text.index("[calibration]")], encoding="utf-8")
    out = tmp_path / "results"
    assert main(["run", str(manifest), "--out", str(out), "--no-rrd", "--quiet"]) == 0
    printed = capsys.readouterr().out
    assert "calibrate: none: " in printed and "no [calibration] table" in printed
    assert not (out / "calibration").exists()
    # simulated with the preset: the simulation is there, tracked like the measurement
    run = (out / "ingest" / "runs.csv").read_text().splitlines()[1].split(",")[0]
    assert (out / "simulation" / f"{run}.json").is_file()
    assert (out / "report.html").is_file()
