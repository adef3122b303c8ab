"""Every command checks its output paths before any work (exit 2, one line naming the option
and the path as given, and why), and the atomic writer's own errors name the file asked for,
never its hidden temporary.

The unwritable places are real ones a test running as root can produce too: a path under a
regular file, and /proc (no file can be created in it). As a non-root user a read-only folder
is checked as well (``setpriv`` to nobody, when the tests run as root)."""

from __future__ import annotations

import argparse
import errno
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from torsion import fileio, output_checks
from torsion.cli import main as cli_main

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "sample_data"
PROC = Path("/proc")


class _Worked(AssertionError):
    """The command's function ran: the output was not checked before the work."""


def _no_work(args):
    raise _Worked(f"{args.command} started its work")


def _subparsers(parser: argparse.ArgumentParser):
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for sub in action.choices.values():
                yield sub
                yield from _subparsers(sub)


@pytest.fixture
def no_work(monkeypatch):
    """Every command's function replaced by one that fails the test if it is reached."""
    real = cli_main.build_parser

    def build(command=None):
        parser = real(command)
        for sub in _subparsers(parser):
            if sub.get_default("func") is not None:
                sub.set_defaults(func=_no_work)
        return parser

    monkeypatch.setattr(cli_main, "build_parser", build)


def _refused(argv, capsys) -> str:
    code = cli_main.main([str(a) for a in argv])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2, err
    assert len(err) == 1, err
    assert ".tmp" not in err[0]
    return err[0]


def _commands(tmp_path: Path, bad: Path, results: Path) -> list[tuple[list, str]]:
    """(argv, the option's text in the message) of every command that writes, its output at
    ``bad``."""
    csv = tmp_path / "speed.csv"
    csv.write_text("time,engine_speed\n0,1000\n0.1,1000\n")
    manifest = SAMPLE / "manifest.toml"
    return [
        (["params", "--json", bad / "p.json"], "--json"),
        (["modes", "--json", bad / "m.json"], "--json"),
        (["campbell", "--plot", bad / "c.png"], "--plot"),
        (["response", "--json", bad / "r.json"], "--json"),
        (["simulate", "--end-time", "0.1", "--out", bad / "x.csv"], "--out"),
        (
            ["simulate", "--end-time", "0.1", "--out", tmp_path / "ok.csv", "--rrd", bad / "s.rrd"],
            "--rrd",
        ),
        (["ingest", manifest, "--out", bad / "ing"], "--out"),
        (["track", csv, "--json", bad / "t.json"], "--json"),
        (["track", csv, "--plot", bad / "plots"], "--plot"),
        (["calibrate", results, "--out", bad / "cal"], "--out"),
        (["optimize", "clutch", "--out", bad / "opt"], "--out"),
        (["report", results, "--html", bad / "r.html"], "--html"),
        (["run", manifest, "--out", bad / "res"], "--out"),
        (["demo", "--out", bad / "d"], "--out"),
        (["live", "--replay", csv, "--summary", bad / "s.json"], "--summary"),
        (["live", "--replay", csv, "--save", bad / "s.mcap"], "--save"),
    ]


def test_every_writing_command_refuses_an_output_under_a_file(tmp_path, capsys, no_work):
    blocker = tmp_path / "notafolder"
    blocker.write_text("a regular file\n")
    results = tmp_path / "results"
    results.mkdir()
    for argv, option in _commands(tmp_path, blocker, results):
        line = _refused(argv, capsys)
        given = str(argv[argv.index(option) + 1])
        assert f"{option} {given}" in line, (argv, line)
        assert "is not a folder" in line and str(blocker) in line, line


@pytest.mark.skipif(not (PROC / "self").is_dir(), reason="no procfs")
def test_an_output_in_proc_is_refused_before_the_work(tmp_path, capsys, no_work):
    # /proc takes no new file, even from root: a real unwritable folder
    results = tmp_path / "results"
    results.mkdir()
    for argv, option in _commands(tmp_path, PROC, results)[:8]:
        line = _refused(argv, capsys)
        given = str(argv[argv.index(option) + 1])
        assert f"{option} {given}: cannot write in the folder /proc (" in line, line


def test_the_default_report_html_is_checked_too(tmp_path, capsys, no_work):
    # report writes RESULTS_DIR/report.html when --html is not given: RESULTS_DIR must take it
    if not (PROC / "self").is_dir():
        pytest.skip("no procfs")
    line = _refused(["report", PROC / "self"], capsys)
    assert "--html (default)" in line and "report.html" in line and "/proc/self" in line


def test_writable_outputs_pass_and_leave_nothing(tmp_path):
    out = tmp_path / "new" / "deeper"
    output_checks.check_writable(out / "x.csv", "--out")
    output_checks.check_writable(out, "--out", folder=True)
    assert sorted(os.listdir(tmp_path)) == []  # no folder made, no probe left
    output_checks.check_writable(tmp_path / "x.csv", "--out")
    assert os.listdir(tmp_path) == []
    output_checks.check_writable("-", "--json")  # the standard output


def test_the_writers_error_names_the_target_not_its_temporary():
    if not (PROC / "self").is_dir():
        pytest.skip("no procfs")
    target = PROC / "torsion-output.json"
    with pytest.raises(OSError) as caught:
        fileio.write_atomic(target, b"{}")
    assert caught.value.filename == str(target)
    assert ".tmp" not in str(caught.value) and str(target) in str(caught.value)
    assert caught.value.errno is not None  # the reason kept, and the type: callers catch OSError


def test_an_error_while_writing_the_temporary_names_the_target(tmp_path):
    # what a full disk gives numpy or the CSV writer: an OSError about the file it writes
    target = tmp_path / "big.npz"
    with pytest.raises(OSError) as caught, fileio.atomic_path(target) as tmp:
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(tmp))
    assert caught.value.errno == errno.ENOSPC
    assert caught.value.filename == str(target)
    assert os.listdir(tmp_path) == []  # the temporary removed, no target made
    # the same from a file object's write, which names no file
    with pytest.raises(OSError) as caught, fileio.atomic_path(target):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
    assert caught.value.filename == str(target)
    # an error about another file is left as it was
    other = tmp_path / "input.csv"
    with pytest.raises(FileNotFoundError) as caught, fileio.atomic_path(target):
        open(other)
    assert caught.value.filename == str(other)


SETPRIV = shutil.which("setpriv")


@pytest.mark.skipif(
    os.geteuid() != 0 or SETPRIV is None, reason="needs root to switch to nobody (setpriv)"
)
def test_a_read_only_folder_as_a_plain_user():
    import tempfile

    with tempfile.TemporaryDirectory(dir="/tmp") as folder:
        _read_only_as_nobody(Path(folder))


def _read_only_as_nobody(tmp_path: Path) -> None:
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    tmp_path.chmod(0o755)
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    env["HOME"] = str(tmp_path)
    nobody = [SETPRIV, "--reuid=65534", "--regid=65534", "--clear-groups", sys.executable]
    can_run = subprocess.run(
        [*nobody, "-c", "import torsion.cli.main"],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        check=False,
        timeout=120,
    )
    if can_run.returncode != 0:
        pytest.skip("nobody cannot run this interpreter here")
    done = subprocess.run(
        [
            SETPRIV,
            "--reuid=65534",
            "--regid=65534",
            "--clear-groups",
            sys.executable,
            "-c",
            "from torsion.cli.main import console; console()",
            "params",
            "--json",
            "ro/p.json",
        ],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        env=env,
        check=False,
        timeout=120,
    )
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert lines[-1] == (
        "torsion params: error: --json ro/p.json: cannot write in the folder ro (Permission denied)"
    ), done.stderr
    assert os.listdir(ro) == []
