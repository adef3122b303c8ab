"""The ``torsion`` console entry (torsion.cli.main.console) ends the process right after the exit
handlers: what a command printed and wrote must all be there, with its exit code.

The subprocesses run with buffered standard streams (``PYTHONUNBUFFERED`` removed), so output
still in a buffer at the end would be lost if the entry did not flush it."""

import contextlib
import io
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from torsion.cli.main import main

CONSOLE = [sys.executable, "-c", "from torsion.cli.main import console; console()"]
ENV = {k: v for k, v in os.environ.items() if k != "PYTHONUNBUFFERED"}


def _console_after(prelude: str) -> list[str]:
    """``torsion params`` through the console entry, after the lines of ``prelude``."""
    code = prelude + "sys.argv = ['torsion', 'params']\nfrom torsion.cli.main import console\n"
    return [sys.executable, "-c", "import sys\n" + code + "console()\n"]


def _run(argv, **kwargs):
    return subprocess.run(argv, capture_output=True, text=True, check=False, env=ENV, **kwargs)


def test_piped_output_complete_and_exit_code(tmp_path):
    # the second method: the same command's output from main() in this process
    expected = io.StringIO()
    with contextlib.redirect_stdout(expected):
        assert main(["params", "--json", str(tmp_path / "inproc.json")]) == 0
    done = _run([*CONSOLE, "params", "--json", str(tmp_path / "p.json")])
    assert done.returncode == 0, done.stderr
    # the same text, but for the output file's name on its last line
    assert done.stdout.replace("p.json", "inproc.json") == expected.getvalue()
    assert len(done.stdout) > 5000  # more than a pipe buffer's worth would hide
    a = json.loads((tmp_path / "p.json").read_text())
    b = json.loads((tmp_path / "inproc.json").read_text())
    assert a == b


def test_error_exit_code_and_message(tmp_path):
    done = _run([*CONSOLE, "modes", "--params", str(tmp_path / "missing.toml")])
    assert done.returncode == 2
    assert "missing.toml" in done.stderr
    assert "Traceback" not in done.stderr


def test_quick_exit_runs_exit_handlers(tmp_path):
    # an atexit handler registered before the command runs before the process ends
    marker = tmp_path / "handler.txt"
    prelude = (
        "import atexit, pathlib\n"
        f"atexit.register(pathlib.Path({str(marker)!r}).write_text, 'ran')\n"
    )
    done = _run(_console_after(prelude))
    assert done.returncode == 0, done.stderr
    assert marker.read_text() == "ran"


@pytest.mark.skipif(not Path("/dev/full").exists(), reason="no /dev/full on this system")
def test_output_that_cannot_be_written_is_an_error():
    # a full disk: the buffered output fails on the final flush (Python's own exit gives 120)
    with open("/dev/full", "w") as full:
        done = subprocess.run(
            [*CONSOLE, "modes"], stdout=full, stderr=subprocess.PIPE, text=True, env=ENV
        )
    assert done.returncode == 120
    assert "could not write the output" in done.stderr


@pytest.mark.slow  # 10 s or more on 2 shared cores (issue 27's quick tier)
def test_profiler_still_writes_its_results(tmp_path):
    # under cProfile (which dumps at teardown) the entry exits the normal way
    stats = tmp_path / "p.out"
    code = (
        "import cProfile, sys\n"
        "sys.argv = ['torsion', 'params']\n"
        "from torsion.cli.main import console\n"
        f"cProfile.run('console()', {str(stats)!r})\n"
    )
    done = _run([sys.executable, "-c", code])
    assert done.returncode == 0, done.stderr
    assert stats.is_file() and stats.stat().st_size > 0


def test_a_running_thread_is_waited_for(tmp_path):
    # a worker thread still running at the end: the normal exit, which waits for it
    marker = tmp_path / "thread.txt"
    prelude = (
        "import pathlib, threading, time\n"
        "def late():\n"
        "    time.sleep(0.5)\n"
        f"    pathlib.Path({str(marker)!r}).write_text('done')\n"
        "threading.Thread(target=late).start()\n"
    )
    done = _run(_console_after(prelude))
    assert done.returncode == 0, done.stderr
    assert marker.read_text() == "done"
