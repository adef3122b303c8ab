"""Issue 15 acceptance: a generated corpus of bad inputs across every command.

Each case runs ``torsion.cli.main.main`` in this process and asserts: no traceback, a non-zero
exit, a one-line message (stderr ``error:``, or the ingest summary's ``failed:`` line), and
nothing written outside the case's output folder.
"""

from __future__ import annotations

import itertools
from pathlib import Path

import pytest

from .helpers import run_cli, speed_csv, tree_snapshot, write_can_log

# --- the corpus ---------------------------------------------------------------------------------

KEYS = [
    "damper.main_stiffness",
    "tyre.radius",
    "vehicle.mass",
    "driveline.final_drive_ratio",
    "damper.viscous_damping",
    "flywheel.inertia",
    "no_such.key",
]
BAD_VALUES = ["abc", "-1", "nan", "inf", "1e400", "", "5 kelvin", "true", "[1, 2]"]
BAD_NUMBERS = ["0", "-1", "nan", "inf"]

MANIFESTS = {
    "path_int": "[[files]]\npath = 5\n",
    "gear_list": '[[files]]\npath = "a.mcap"\ngear = [10]\n',
    "files_table": '[files]\npath = "a.mcap"\n',
    "gear_float": '[[files]]\npath = "a.mcap"\ngear = 10.7\n',
    "gear_99": '[[files]]\npath = "a.mcap"\ngear = 99\n',
    "gear_neg": '[[files]]\npath = "a.mcap"\ngear = -3\n',
    "gear_text": '[[files]]\npath = "a.mcap"\ngear = "ten"\n',
    "load_word": '[[files]]\npath = "a.mcap"\nload = "abc"\n',
    "load_bool": '[[files]]\npath = "a.mcap"\nload = true\n',
    "typo_gear": '[[files]]\npath = "a.mcap"\ngeer = 10\n',
    "typo_section": '[[file]]\npath = "a.mcap"\n',
    "typo_campaign": '[campaign]\nspeed_rate = 1\n[[files]]\npath = "a.mcap"\n',
    "rate_text": '[campaign]\nspeed_rate_hz = "fast"\n[[files]]\npath = "a.mcap"\n',
    "rate_zero": '[campaign]\nspeed_rate_hz = 0\n[[files]]\npath = "a.mcap"\n',
    "campaign_list": 'campaign = [1]\n[[files]]\npath = "a.mcap"\n',
    "sensor_no_channel": '[[sensors]]\nteeth = 60\n[[files]]\npath = "a.mcap"\n',
    "sensor_teeth_text": '[[sensors]]\nchannel = "x"\nteeth = "60"\n[[files]]\npath = "a"\n',
    "sensor_teeth_zero": '[[sensors]]\nchannel = "x"\nteeth = 0\n[[files]]\npath = "a"\n',
    "sensor_typo": '[[sensors]]\nchanel = "x"\n[[files]]\npath = "a.mcap"\n',
    "missing_bad": '[[sensors]]\nchannel = "x"\nteeth = 4\nmissing = 9\n[[files]]\npath = "a"',
    "keep_orders_text": '[[sensors]]\nchannel = "x"\nkeep_orders = "3"\n[[files]]\npath = "a"\n',
    "window_bad": '[[sensors]]\nchannel = "x"\ncalibration_s = [2, 1]\n[[files]]\npath = "a"\n',
    "throttle_num": '[[files]]\npath = "a.mcap"\nthrottle = 1\n',
    "throttle_word": '[[files]]\npath = "a.mcap"\nthrottle = "half"\n',
    "runs_no_name": '[[files]]\npath = "a.mcap"\n[[runs]]\ngear = 3\n',
    "runs_typo": '[[files]]\npath = "a.mcap"\n[[runs]]\nrun = "r"\ngeer = 3\n',
    "runs_gear": '[[files]]\npath = "a.mcap"\n[[runs]]\nrun = "r"\ngear = 0\n',
    "ratios_text": '[campaign.gear_ratios]\n1 = "x"\n[[files]]\npath = "a.mcap"\n',
    "ratios_neg": '[campaign.gear_ratios]\n1 = -2.0\n[[files]]\npath = "a.mcap"\n',
    "no_files": '[campaign]\nname = "x"\n',
    "not_toml": "this is [not toml\n",
    "binary": "\x00\x01\x02",
    "channels_text": '[[files]]\npath = "a.mcap"\nchannels = "flywheel"\n',
    "dbc_int": '[[files]]\npath = "a.mcap"\ndbc = 3\n',
    "stream_neg": '[campaign]\nstream_above_mb = -1\n[[files]]\npath = "a.mcap"\n',
}

LOG_SUFFIXES = [".asc", ".trc", ".csv", ".log", ".blf", ".mcap", ".mf4", ".npz", ".npy"]
JUNK = {"empty": b"", "garbage": b"\x00garbage\xff\nnot a log\n" * 30, "text": b"hello\n"}

PARAM_FILES = {
    "malformed": "[damper\nmain_stiffness = 3",
    "binary": "\x00\x01",
    "unknown_key": 'nope.key = "3 m"\n',
    "negative": 'damper.viscous_damping = "-3 Nm s/rad"\n',
    "wrong_unit": 'damper.main_stiffness = "3 kg"\n',
    "text_value": 'damper.main_stiffness = "soft"\n',
    "bool_value": "damper.main_stiffness = true\n",
    "zero_ratio": "driveline.final_drive_ratio = 0\n",
}


def _cases() -> list[tuple[str, list[str]]]:
    cases: list[tuple[str, list[str]]] = []
    for key, value in itertools.product(KEYS, BAD_VALUES):
        if key == "no_such.key" and value not in ("abc", "-1"):
            continue
        cases.append((f"modes-set-{key}-{value}", ["modes", "--set", f"{key}={value}"]))
    for command in ("params", "simulate", "campbell", "response"):
        for key, value in (("tyre.radius", "-0.5 m"), ("vehicle.mass", "nan"), ("x.y", "1")):
            argv = [command, "--set", f"{key}={value}"]
            cases.append(
                (
                    f"{command}-set-{key}",
                    argv + (["--out", "OUT/s.csv"] if command == "simulate" else []),
                )
            )
    for command in ("modes", "campbell", "response"):
        for gear in ("0", "17", "-1", "x", "1.5"):
            cases.append((f"{command}-gear-{gear}", [command, "--gear", gear]))
        for load in ("abc", "-5", "0", "nan", "inf"):
            cases.append((f"{command}-load-{load}", [command, "--load", load]))
        for name in PARAM_FILES:
            cases.append(
                (f"{command}-params-{name}", [command, "--params", f"IN/params_{name}.toml"])
            )
        cases.append((f"{command}-params-missing", [command, "--params", "IN/missing.toml"]))
        cases.append((f"{command}-params-dir", [command, "--params", "IN"]))
        cases.append((f"{command}-preset-missing", [command, "--preset", "no_such_truck"]))
    for value in ("abc", "-1", "nan", "2"):
        cases.append((f"modes-throttle-{value}", ["modes", "--throttle", value]))
    for value in BAD_NUMBERS:
        cases.append((f"modes-rpm-{value}", ["modes", "--rpm", value]))
    for command in ("campbell", "response"):
        for text in ("a:b", "5", "2200:600", "0:100", "-5:100", "1:1e9", "nan:1000", "600:inf"):
            cases.append((f"{command}-range-{text}", [command, "--rpm-range", text]))
        for step in ("0", "-1", "nan", "1e-9"):
            cases.append((f"{command}-step-{step}", [command, "--rpm-step", step]))
        for orders in ("", "a", "-3", "0", "3,,x"):
            cases.append((f"{command}-orders-{orders}", [command, "--orders", orders]))
    sim = ["simulate", "--out", "OUT/s.csv"]
    for option, values in {
        "--rate": ["0", "-1", "nan", "inf", "1e7", "5000", "1e-3"],
        "--step": ["0", "-1", "1e-12", "nan", "1"],
        "--end-time": ["0", "-1", "nan", "1e9"],
        "--end-rpm": ["0", "-5", "nan"],
        "--ramp": ["-1", "nan"],
        "--throttle": ["abc", "2", "-1"],
        "--start-rpm": ["-100", "nan"],
        "--pressure-table": ["IN/missing.csv", "IN/garbage.csv"],
        "--max-memory": ["lots", "-1GB"],
        "--max-points": ["0", "nan"],
    }.items():
        for value in values:
            cases.append((f"simulate{option}-{value}", [*sim, option, value]))
    cases.append(("simulate-out-suffix", ["simulate", "--out", "OUT/s.txt"]))
    cases.append(("simulate-pulses-csv", ["simulate", "--pulses", "--out", "OUT/s.csv"]))
    cases.append(("simulate-onto-log", ["simulate", "--out", "IN/measured.mcap"]))
    cases.append(("simulate-scenario", ["simulate", "--scenario", "jump", "--out", "OUT/s.csv"]))
    for name in MANIFESTS:
        cases.append((f"ingest-manifest-{name}", ["ingest", f"IN/m_{name}.toml", "--out", "OUT/i"]))
    for name in list(MANIFESTS)[::3]:
        cases.append((f"run-manifest-{name}", ["run", f"IN/m_{name}.toml", "--out", "OUT/r"]))
    for suffix, junk in itertools.product(LOG_SUFFIXES, JUNK):
        cases.append((f"ingest-{junk}{suffix}", ["ingest", f"IN/{junk}{suffix}", "--out", "OUT/i"]))
    cases += [
        ("ingest-missing", ["ingest", "IN/missing.mcap", "--out", "OUT/i"]),
        ("ingest-unknown-suffix", ["ingest", "IN/x.xyz", "--out", "OUT/i"]),
        ("ingest-two-manifests", ["ingest", "IN/m_no_files.toml", "IN/x.asc", "--out", "OUT/i"]),
        ("ingest-dbc-missing", ["ingest", "IN/x.asc", "--out", "OUT/i", "--dbc", "IN/none.dbc"]),
        ("ingest-out-is-input-folder", ["ingest", "IN/x.asc", "--out", "IN"]),
        ("ingest-strict-cut", ["ingest", "IN/cut.asc", "--out", "OUT/i", "--strict"]),
    ]
    track_bad = {
        "missing": ["track", "IN/missing.csv"],
        "garbage": ["track", "IN/garbage.csv"],
        "no-unit": ["track", "IN/nounit.csv"],
        "dup": ["track", "IN/dup.csv"],
        "inf": ["track", "IN/inf.csv"],
        "empty": ["track", "IN/empty.csv"],
        "onto-input": ["track", "IN/run.csv", "--json", "IN/run.csv"],
        "reference": ["track", "IN/run.csv", "--reference", "nope"],
        "channels": ["track", "IN/run.csv", "--channels", "nope"],
        "frame0": ["track", "IN/run.csv", "--frame", "0"],
        "frame-nan": ["track", "IN/run.csv", "--frame", "nan"],
        "resolution0": ["track", "IN/run.csv", "--resolution", "0"],
        "revolutions-neg": ["track", "IN/run.csv", "--revolutions", "-2"],
        "step0": ["track", "IN/run.csv", "--rpm-step", "0"],
        "step-tiny": ["track", "IN/run.csv", "--rpm-step", "1e-6"],
        "step-nan": ["track", "IN/run.csv", "--rpm-step", "nan"],
        "orders": ["track", "IN/run.csv", "--orders", "x"],
        "orders-neg": ["track", "IN/run.csv", "--orders", "-3"],
        "bandwidth": ["track", "IN/run.csv", "--method", "vkf", "--bandwidth", "abc"],
        "nofile": ["track"],
        "dir-empty": ["track", "IN/emptydir"],
        "log-not-run": ["track", "IN/x.asc"],
    }
    cases += [(f"track-{k}", v) for k, v in track_bad.items()]
    cases += [
        ("calibrate-missing", ["calibrate", "IN/missing", "--out", "OUT/c"]),
        ("calibrate-empty", ["calibrate", "IN/emptydir", "--out", "OUT/c"]),
        (
            "calibrate-both",
            ["calibrate", "IN/emptydir", "--targets", "IN/t.toml", "--out", "OUT/c"],
        ),
        ("calibrate-none", ["calibrate", "--out", "OUT/c"]),
        (
            "calibrate-targets-garbage",
            ["calibrate", "--targets", "IN/garbage.csv", "--out", "OUT/c"],
        ),
        ("calibrate-targets-missing", ["calibrate", "--targets", "IN/none.toml", "--out", "OUT/c"]),
        (
            "calibrate-free",
            ["calibrate", "--targets", "IN/t.toml", "--free", "x.y", "--out", "OUT/c"],
        ),
        (
            "calibrate-pop",
            ["calibrate", "--targets", "IN/t.toml", "--population", "0", "--out", "OUT/c"],
        ),
        (
            "calibrate-method",
            ["calibrate", "--targets", "IN/t.toml", "--method", "magic", "--out", "OUT/c"],
        ),
        ("calibrate-out-input", ["calibrate", "IN/emptydir", "--out", "IN/emptydir"]),
        ("report-missing", ["report", "IN/missing"]),
        ("report-file", ["report", "IN/run.csv"]),
        ("report-places", ["report", "IN/emptydir", "--places", ","]),
        ("report-tolerance", ["report", "IN/emptydir", "--frequency-tolerance", "-1"]),
        ("report-workers", ["report", "IN/emptydir", "--workers", "0"]),
        (
            "report-html-onto-input",
            ["report", "IN/results", "--html", "IN/results/ingest/runs.csv"],
        ),
        ("demo-sample-missing", ["demo", "--sample", "IN/missing", "--out", "OUT/d"]),
        ("unknown-command", ["frobnicate"]),
    ]
    return cases


CASES = _cases()
assert len(CASES) >= 200, len(CASES)


@pytest.fixture(scope="module")
def inputs(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("corpus_inputs")
    (root / "emptydir").mkdir()
    for name, body in MANIFESTS.items():
        (root / f"m_{name}.toml").write_text(body)
    for suffix, (junk, data) in itertools.product(LOG_SUFFIXES, JUNK.items()):
        (root / f"{junk}{suffix}").write_bytes(data)
    for name, body in PARAM_FILES.items():
        (root / f"params_{name}.toml").write_text(body)
    (root / "garbage.csv").write_bytes(b"\x00\x01garbage,,\n\xff\n")
    (root / "empty.csv").write_text("")
    (root / "x.xyz").write_text("x")
    write_can_log(root / "x.asc")
    text = (root / "x.asc").read_text()
    (root / "cut.asc").write_text(text[: len(text) // 2 + 7])
    write_can_log(root / "measured.mcap")
    run = speed_csv(root / "run.csv", rows=2048)
    lines = run.read_text().splitlines()
    (root / "nounit.csv").write_text("\n".join(["time,flywheel,gearbox_input", *lines[1:]]) + "\n")
    (root / "dup.csv").write_text(
        "\n".join(["time [s],flywheel [rpm],flywheel [rpm]", *lines[1:]]) + "\n"
    )
    (root / "inf.csv").write_text("\n".join([*lines[:9], "0.0087,inf,700", *lines[10:]]) + "\n")
    (root / "t.toml").write_text('[[targets]]\ncase = "x"\nquantity = "frequency"\n')
    (root / "results" / "ingest").mkdir(parents=True)
    (root / "results" / "ingest" / "runs.csv").write_text("run,gear\nr1,10\n")
    return root


@pytest.mark.parametrize(("name", "argv"), CASES, ids=[c[0] for c in CASES])
def test_bad_input(name, argv, inputs, tmp_path, monkeypatch):
    out = tmp_path / "out"
    monkeypatch.chdir(tmp_path)
    argv = [a.replace("IN", str(inputs), 1) if a.startswith("IN") else a for a in argv]
    argv = [a.replace("OUT", str(out), 1) if a.startswith("OUT") else a for a in argv]
    before_inputs = tree_snapshot(inputs)
    code, stdout, stderr = run_cli(argv)
    text = stdout + stderr
    assert "Traceback" not in text, text
    assert code != 0, text
    messages = [
        line
        for line in text.splitlines()
        if " error" in line or line.strip().startswith("failed:") or "error:" in line
    ]
    assert messages, text
    assert all(len(line) < 1500 for line in messages)
    assert "internal error" not in text, text  # every one of these is the user's error
    # nothing written outside the output folder (the inputs untouched, cwd clean)
    after = tree_snapshot(inputs)
    assert after == before_inputs, sorted(set(after) ^ set(before_inputs))
    stray = [p for p in tmp_path.iterdir() if p.name != "out"]
    assert not stray, stray
