"""Issue 15 pts 5-9 and issue 13 pt 8: one error path, strict manifests and CSVs, physics checks,
resource guards, the numba cache of a read-only install."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest
from torsion.ingest.errors import IngestError, ManifestError
from torsion.ingest.manifest import load_manifest

from torsion.errors import TorsionError

from .helpers import SAMPLE, assert_clean_failure, run_cli, speed_csv

# --- one error path ---------------------------------------------------------------------------


def test_every_package_error_base_is_a_torsion_error():
    from torsion.calib.errors import CalibrationError
    from torsion.ingest.tracking.errors import TrackingError
    from torsion.model.errors import NetworkError, ParameterError
    from torsion.model.nonlinear import SimulationError

    for cls in (ParameterError, NetworkError, IngestError, TrackingError, CalibrationError):
        assert issubclass(cls, TorsionError) and issubclass(cls, ValueError)
    assert issubclass(SimulationError, TorsionError)
    import torsion.cli.main as main

    assert not hasattr(main, "UserError")  # issue 13: the never-raised UserError is gone


def test_an_unexpected_exception_asks_for_a_bug_report(monkeypatch):
    import torsion.cli.model as model

    def boom(args):
        raise ZeroDivisionError("float division by zero")

    monkeypatch.setattr(model, "cmd_params", boom)
    code, _, err = run_cli(["params"])
    assert code == 3 and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    assert "please report it" in err and "--debug" in err
    with pytest.raises(ZeroDivisionError):
        from torsion.cli.main import main

        main(["--debug", "params"])


def test_memory_error_is_a_clear_message(monkeypatch):
    import torsion.cli.model as model

    def oom(args):
        raise MemoryError

    monkeypatch.setattr(model, "cmd_params", oom)
    code, _, err = run_cli(["params"])
    line = assert_clean_failure(code, err)
    assert "out of memory" in line


def test_a_diverged_simulation_is_one_line_naming_time_and_element(tmp_path):
    # a step far beyond the stiffest element's RK4 limit diverges in the first milliseconds
    out = tmp_path / "x.csv"
    argv = ["simulate", "--step", "1e-3", "--rate", "1000", "--end-time", "0.5", "--out", out]
    code, _, err = run_cli(argv)
    line = assert_clean_failure(code, err)
    assert "diverged at t = " in line and "J" in line
    assert not out.exists()


def test_an_unstable_run_is_not_end_speed_reached(tmp_path):
    """Issue 15 pt 7: a crank stiffness of 1e9 N m/rad with a 40 us step puts the J1-J2 mode
    (omega = sqrt(k (1/J1 + 1/J2)) = 7.7e4 rad/s, h omega = 3.1 > RK4's 2.83) beyond the RK4
    stability limit; the oscillation carried the engine past the end speed within 1 ms, and
    the run was reported as "end speed reached". The energy balance (engine work = kinetic +
    potential + dissipated) fails, so it stops with the time and the element."""
    out = tmp_path / "x.csv"
    argv = [
        "simulate",
        "--set",
        "engine.crank_stiffness_front=1e9 N*m/rad",
        "--step",
        "4e-5",
        "--rate",
        "1000",
        "--end-time",
        "1",
        "--out",
        out,
    ]
    code, _, err = run_cli(argv)
    line = assert_clean_failure(code, err)
    assert "became unstable at t = " in line
    t = float(line.split("at t = ")[1].split(" s")[0])
    assert t < 0.01  # within the first milliseconds, not at the end of a run-up
    assert "J1" in line and "k2" in line  # the crank section and its spring
    assert not out.exists()


def test_a_stable_run_passes_the_energy_check():
    """The same stiffness with a 35 us step (h omega = 2.7, inside RK4's limit) is stable: its
    energy residual stays below 1e-6 of the engine work and the run ends normally."""
    from torsion.model.nonlinear import Scenario, Simulator
    from torsion.model.params import ParameterSet

    stiff = ParameterSet.preset().with_values(
        {"engine.crank_stiffness_front": "1e9 N*m/rad"}, "test"
    )
    result = Simulator(stiff, 10, step_s=3.5e-5).run(Scenario(end_time_s=0.3))
    assert result.status == "end time reached"
    assert abs(result.energy_balance["relative_residual"]) < 1e-6


@pytest.mark.parametrize(
    ("body", "expected"),
    [
        ("[[files]]\npath = 5\n", "path must be a text"),
        ('[[files]]\npath = "a.mcap"\ngear = [10]\n', "gear must be a whole number"),
        ('[files]\npath = "a.mcap"\n', "array of tables"),
        ('[[files]]\npath = "a.mcap"\ngear = 10.7\n', "gear must be a whole number"),
        ('[[files]]\npath = "a.mcap"\ngear = 99\n', "gear 99 does not exist"),
        ('[[files]]\npath = "a.mcap"\ngear = -3\n', "gear -3 does not exist"),
        ('[[files]]\npath = "a.mcap"\nload = "abc"\n', "not a known load"),
        ('[[files]]\npath = "a.mcap"\ngeer = 10\n', "did you mean 'gear'"),
        (
            '[campaign]\nspeed_rate = 2048\n[[files]]\npath = "a.mcap"\n',
            "did you mean 'speed_rate_hz'",
        ),
        ('[[sensors]]\nchanel = "x"\n[[files]]\npath = "a.mcap"\n', "did you mean 'channel'"),
        (
            '[[sensors]]\nchannel = "x"\nteeth = 60\nmissing = 60\n[[files]]\npath = "a"\n',
            "missing",
        ),
        ('[[files]]\npath = "a.mcap"\nthrottle = 1.5\n', "throttle must be one of"),
        ('[[files]]\npath = "a.mcap"\nthrottle = "fast"\n', "throttle must be one of"),
        ('[[files]]\npath = "a.mcap"\nthrottle = true\n', "throttle must be one of"),
        ('[campaign]\nload = -5\n[[files]]\npath = "a.mcap"\n', "positive"),
        ('[[runs]]\nrun = "r"\ngear = 17\n[[files]]\npath = "a.mcap"\n', "gear 17 does not exist"),
    ],
)
def test_manifest_is_strict(tmp_path, body, expected):
    path = tmp_path / "m.toml"
    path.write_text(body)
    with pytest.raises(ManifestError, match=expected):
        load_manifest(path)
    code, _, err = run_cli(["ingest", path, "--out", tmp_path / "out"])
    line = assert_clean_failure(code, err)
    assert "m.toml" in line


def test_manifest_accepts_the_documented_keys_and_another_vehicles_gears(tmp_path):
    path = tmp_path / "m.toml"
    path.write_text(
        '[campaign]\nname = "x"\ngears = [1, 20]\nload = "30 t"\n'
        '[[sensors]]\nchannel = "flywheel"\nteeth = 60\nmissing = 2\nindex = "once_per_rev"\n'
        '[[files]]\npath = "a.mcap"\ngear = 18\nload = 30000\n'
    )
    manifest = load_manifest(path)
    assert manifest.files[0].gear == 18
    # a part-throttle pedal as a fraction or a percentage (stored as the fraction)
    for written, stored in (("0.7", "0.7"), ('"70 %"', "0.7"), ('"POT"', "pot"), ("1", "1")):
        path.write_text(f'[[files]]\npath = "a.mcap"\nthrottle = {written}\n')
        assert load_manifest(path).files[0].throttle == stored
    assert manifest.sensors["flywheel"]["missing"] == 2
    # 14 run-ups and 6 tip-in tests (sample_data/generate.py)
    assert len(load_manifest(SAMPLE / "manifest.toml").files) == 20


@pytest.mark.parametrize(
    ("mutate", "expected"),
    [
        (
            lambda rows: [*rows[:5], "0.1,inf,700", *rows[5:]],
            r"line 6, column 2 .*inf is not a finite",
        ),
        (lambda rows: [*rows[:5], "0.1,1e308,700", *rows[5:]], r"line 6, column 2"),
        (
            lambda rows: ["time [s],flywheel [rpm],flywheel [rpm]", *rows[1:]],
            r"column 3: duplicate",
        ),
        (
            lambda rows: ["time [s],flywheel [furlongs],gearbox_input [rpm]", *rows[1:]],
            r"unknown unit",
        ),
    ],
)
def test_speed_csv_refuses_bad_values_with_line_and_column(tmp_path, mutate, expected):
    path = speed_csv(tmp_path / "s.csv", rows=64)
    rows = path.read_text().splitlines()
    path.write_text("\n".join(mutate(rows)) + "\n")
    from torsion.ingest.sampled import read_sampled_csv

    with pytest.raises(IngestError, match=expected):
        read_sampled_csv(path)


# --- physics at the edge ----------------------------------------------------------------------


@pytest.mark.parametrize(
    ("assignment", "key"),
    [
        ("damper.viscous_damping=-5 Nm s/rad", "damper.viscous_damping"),
        ("tyre.radius=-0.5 m", "tyre.radius"),
        ("vehicle.mass=-100 kg", "vehicle.mass"),
        ("flywheel.inertia=-1 kg m^2", "flywheel.inertia"),
        ("driveline.final_drive_ratio=0", "driveline.final_drive_ratio"),
        ("driveline.shaft_damping_ratio=-0.1", "driveline.shaft_damping_ratio"),
    ],
)
def test_negative_physics_is_an_error_naming_the_key(assignment, key):
    code, _, err = run_cli(["modes", "--set", assignment])
    line = assert_clean_failure(code, err)
    assert key in line


def test_torque_beyond_the_clutch_capacity_warns():
    code, _, err = run_cli(["modes", "--torque", "1e9"])
    assert code == 0
    assert "beyond the clutch's static capacity" in err
    code, _out, err = run_cli(["modes", "--torque", "1000"])
    assert "static capacity" not in err


@pytest.mark.parametrize(
    ("argv", "option"),
    [
        (["simulate", "--rate", "0"], "--rate"),
        (["simulate", "--rate", "-100"], "--rate"),
        (["simulate", "--rate", "1e7"], "--rate"),
        (["simulate", "--rate", "5000"], "--rate"),  # not a whole fraction: never replaced
        (["simulate", "--rate", "1e-3", "--end-time", "0.5"], "--rate"),
        (["simulate", "--step", "1e-12"], "--step"),
        (["simulate", "--step", "0"], "--step"),
        (["simulate", "--end-time", "1e6"], "--max-points"),
        (["track", "RUN", "--rpm-step", "1e-6"], "--max-points"),
        (["track", "RUN", "--frame", "0"], "--frame"),
        (["track", "RUN", "--rpm-step", "0"], "--rpm-step"),
        (["campbell", "--rpm-range", "1:9999", "--rpm-step", "1e-4"], "--max-points"),
        (["campbell", "--rpm-range", "1:1e9"], "--rpm-range"),
        (["response", "--rpm-step", "1e-9"], "--max-points"),
        (["campbell", "--rpm-step", "0.01", "--max-memory", "1MB"], "--max-memory"),
    ],
)
def test_out_of_range_and_oversized_work_is_refused_naming_the_option(tmp_path, argv, option):
    run = speed_csv(tmp_path / "run.csv", rows=256)
    argv = [str(run) if a == "RUN" else a for a in argv]
    if argv[0] == "simulate":
        argv += ["--out", str(tmp_path / "x.csv")]
    code, _, err = run_cli(argv)
    line = assert_clean_failure(code, err)
    assert option in line
    assert not (tmp_path / "x.csv").exists()


def test_an_explicit_rate_is_honoured(tmp_path):
    from torsion.ingest.folder import read_speed_csv

    from torsion.cli.guards import SAMPLE_RATE_HZ

    # 51200 / 10: the sample grid divides exactly, nothing is replaced; the written CSV's time
    # column steps by exactly 1/5120 s (a real run, not --help, which reads no rate)
    rate = SAMPLE_RATE_HZ / 10
    out = tmp_path / "sim.csv"
    argv = ["simulate", "--scenario", "steady", "--end-time", "0.02", "--quiet", "--out", out]
    code, _, err = run_cli([*argv, "--rate", str(rate)])
    assert code == 0, err
    run = read_speed_csv(out)
    assert run.rate_hz == pytest.approx(rate, rel=1e-9)
    assert len(run.speeds_rpm["flywheel"]) >= 0.02 * rate
    for bad in ("0", "-100"):
        code, _, err = run_cli([*argv[:-1], tmp_path / f"bad{bad}.csv", "--rate", bad])
        assert code == 2 and "--rate" in err


# --- deployment: the numba cache of a read-only install ----------------------------------------


def test_numba_cache_falls_back_to_a_writable_folder(tmp_path, monkeypatch):
    from torsion import deploy

    monkeypatch.delenv("NUMBA_CACHE_DIR", raising=False)
    monkeypatch.setattr(deploy, "_package_cache_writable", lambda: False)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    chosen = deploy.prepare_environment()
    assert chosen == str(tmp_path / "xdg" / "torsion" / "numba")
    assert os.environ["NUMBA_CACHE_DIR"] == chosen


@pytest.mark.slow  # 10 s or more on 2 shared cores (issue 27's quick tier)
def test_numba_runs_uncached_with_a_warning_when_nothing_is_writable(tmp_path):
    blocker = tmp_path / "file"
    blocker.write_text("")
    # a child process: the package folder 'read-only', no folder writable (all under a file)
    code = (
        "import os, warnings\n"
        "from torsion import deploy\n"
        "deploy._package_cache_writable = lambda: False\n"
        "from pathlib import Path\n"
        f"deploy.numba_cache_candidates = lambda: [Path({str(blocker)!r}) / 'x']\n"
        "os.environ.pop('NUMBA_CACHE_DIR', None)\n"
        "with warnings.catch_warnings(record=True) as caught:\n"
        "    warnings.simplefilter('always')\n"
        "    deploy.prepare_environment()\n"
        "assert any('compiled again' in str(w.message) for w in caught)\n"
        "from numba import njit\n"
        "@njit(cache=True)\n"
        "def f(x):\n"
        "    return 2 * x\n"
        "assert f(21) == 42\n"
        "print('ok')\n"
    )
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    done = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, cwd=tmp_path
    )
    assert done.stdout.strip() == "ok", done.stderr
    assert not list(tmp_path.rglob("*.nbi"))
