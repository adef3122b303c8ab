"""The model commands end to end, through the real ``torsion`` entry point."""

from __future__ import annotations

import json
import math
import subprocess
import sys

import pytest

from torsion.cli.main import main


def run(*argv: str) -> int:
    return main(list(argv))


def test_modes_json_layout(tmp_path, capsys):
    out = tmp_path / "modes.json"
    assert run("modes", "--gear", "10", "--load", "full", "--json", str(out)) == 0
    printed = capsys.readouterr().out
    assert "clutch" in printed and "shuffle" in printed and "Hz" in printed
    data = json.loads(out.read_text())
    assert data["gear"] == 10 and data["load_kg"] == 48400
    modes = data["modes"]
    assert len(modes) == 15 and [m["index"] for m in modes] == list(range(1, 16))
    assert modes[0]["kind"] == "rigid"
    clutch = next(m for m in modes if m["kind"] == "clutch")
    assert clutch["energy"]["s"] > 0.85
    assert sum(clutch["energy"].values()) == pytest.approx(1.0, abs=1e-9)
    assert set(clutch["shape"]) == {f"J{i}" for i in range(1, 17)}
    assert max(abs(v) for v in clutch["shape"].values()) == pytest.approx(1.0)


def test_set_override_moves_the_clutch_mode(tmp_path):
    out = tmp_path / "m.json"
    assert run("modes", "--set", "damper.main_stiffness=331.5 Nm/deg", "--json", str(out)) == 0
    clutch = next(m for m in json.loads(out.read_text())["modes"] if m["kind"] == "clutch")
    assert clutch["frequency_hz"] == pytest.approx(42.10, abs=0.03)


def test_all_gears_both_loads(capsys, tmp_path):
    out = tmp_path / "g.json"
    assert run("modes", "--gear", "all", "--load", "all", "--json", str(out)) == 0
    cases = json.loads(out.read_text())["cases"]
    assert len(cases) == 32
    assert {c["load"] for c in cases} == {"full", "empty"}


def test_params_listing(tmp_path, capsys):
    out = tmp_path / "p.json"
    assert run("params", "--json", str(out)) == 0
    rows = {r["key"]: r for r in json.loads(out.read_text())["parameters"]}
    assert rows["damper.main_stiffness"]["value"] == pytest.approx(379.0)
    assert rows["damper.main_stiffness"]["unit"] == "Nm/deg"
    assert rows["damper.main_stiffness"]["si_value"] == pytest.approx(379 * 180 / math.pi)
    assert rows["vehicle.rolling_resistance"]["assumption"]
    assert "damper.main_stiffness" in capsys.readouterr().out


def test_campbell_json_and_plot(tmp_path):
    out, png = tmp_path / "c.json", tmp_path / "c.png"
    assert run("campbell", "--json", str(out), "--plot", str(png)) == 0
    data = json.loads(out.read_text())
    third = [c for c in data["crossings"] if c["order"] == 3 and c["kind"] == "clutch"]
    assert len(third) == 1 and 780 <= third[0]["rpm"] <= 920
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize(
    ("argv", "fragment"),
    [
        (["modes", "--set", "damper.main_stifness=330 Nm/deg"], "did you mean"),
        (["modes", "--gear", "17"], "gear 17"),
        (["modes", "--load", "heavy"], "--load"),
        (["modes", "--params", "/nonexistent.toml"], "does not exist"),
        (["campbell", "--orders", "x"], "--orders"),
        (["modes", "--load", "fulll"], "did you mean 'full'?"),
        (["modes", "--load", "30 s"], "unit 's' has dimension"),
    ],
)
def test_errors_are_messages_not_tracebacks(argv, fragment, capsys):
    assert run(*argv) == 2
    err = capsys.readouterr().err
    assert fragment in err and "Traceback" not in err


def test_console_script_starts():
    proc = subprocess.run(
        [sys.executable, "-m", "torsion.cli.main", "--help"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0
    for command in ("params", "modes", "campbell", "response"):
        assert command in proc.stdout


def test_response_calls_a_maximum_at_the_range_end_an_edge_maximum(capsys):
    """The clutch mode's 3rd order crosses at 44.7 Hz x 60 / 3 = 894 rpm in 10th gear (the
    preset's linear clutch mode, docs/model.md): inside 600-2200 rpm a critical speed there; in
    600-800 rpm the amplitude only rises to the range's end, which is no critical speed."""
    from torsion.model.params import load_parameters
    from torsion.model.powertrain import Powertrain

    clutch_hz = (
        Powertrain(load_parameters().with_load("full")).modes(10, None).frequency_of("clutch")
    )
    argv = ["response", "--gear", "10", "--load", "full", "--orders", "3"]
    assert main([*argv, "--rpm-range", "600:800"]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if "gearbox_input" in x)
    assert line.split()[2] == "800" and "edge maximum" in line
    assert main([*argv, "--rpm-range", "600:2200"]) == 0
    line = next(x for x in capsys.readouterr().out.splitlines() if "gearbox_input" in x)
    assert "edge maximum" not in line
    assert float(line.split()[2]) == pytest.approx(clutch_hz * 60 / 3, rel=0.03)


def test_params_prints_the_si_value_beside_the_written_one(capsys):
    """379 Nm/deg = 379 x 180 / pi = 21715 N m/rad; 650 rpm = 650 x 2 pi / 60 = 68.07 rad/s."""
    assert main(["params"]) == 0
    lines = {line.split()[0]: line for line in capsys.readouterr().out.splitlines()[1:]}
    stiffness = lines["damper.main_stiffness"]
    assert "379 Nm/deg" in stiffness
    si = float(stiffness.split("(SI ")[1].split()[0])
    assert si == pytest.approx(379 * 180 / math.pi, rel=5e-4)  # 4 significant digits
    creep = lines["engine.creep_speed"]
    assert float(creep.split("(SI ")[1].split()[0]) == pytest.approx(650 * math.pi / 30, rel=5e-4)
    assert "(SI " not in lines["flywheel.inertia"]  # kg m^2 is SI already


def test_modes_json_gives_the_engine_speed_as_given(tmp_path):
    """1000 rpm goes to rad/s and back: the JSON says 1000, not 999.9999999999999."""
    out = tmp_path / "m.json"
    assert run("modes", "--rpm", "1000", "--json", str(out)) == 0
    assert json.loads(out.read_text())["engine_speed_rpm"] == 1000.0
    assert run("modes", "--rpm", "104.71975511965977 rad/s", "--json", str(out)) == 0
    assert json.loads(out.read_text())["engine_speed_rpm"] == 1000.0  # 1000 x 2 pi / 60
