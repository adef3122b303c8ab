"""The ``torsion`` console entry (torsion.cli.main.console) ends the process right after the exit
handlers: what a command printed and wrote must all be there, with its exit code."""

import contextlib
import io
import json
import subprocess
import sys

from torsion.cli.main import main

CONSOLE = [sys.executable, "-c", "from torsion.cli.main import console; console()"]


def test_piped_output_complete_and_exit_code(tmp_path):
    # the second method: the same command's output from main() in this process
    expected = io.StringIO()
    with contextlib.redirect_stdout(expected):
        assert main(["params", "--json", str(tmp_path / "inproc.json")]) == 0
    done = subprocess.run(
        [*CONSOLE, "params", "--json", str(tmp_path / "p.json")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    # the same text, but for the output file's name on its last line
    assert done.stdout.replace("p.json", "inproc.json") == expected.getvalue()
    assert len(done.stdout) > 5000  # a large output through a pipe, not a line
    a = json.loads((tmp_path / "p.json").read_text())
    b = json.loads((tmp_path / "inproc.json").read_text())
    assert a == b


def test_error_exit_code_and_message(tmp_path):
    done = subprocess.run(
        [*CONSOLE, "modes", "--params", str(tmp_path / "missing.toml")],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 2
    assert "missing.toml" in done.stderr
    assert "Traceback" not in done.stderr


def test_quick_exit_runs_exit_handlers(tmp_path):
    # an atexit handler registered before the command runs before the process ends
    marker = tmp_path / "handler.txt"
    code = (
        "import atexit, pathlib, sys\n"
        f"atexit.register(pathlib.Path({str(marker)!r}).write_text, 'ran')\n"
        "sys.argv = ['torsion', 'params']\n"
        "from torsion.cli.main import console\n"
        "console()\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.returncode == 0, done.stderr
    assert marker.read_text() == "ran"
