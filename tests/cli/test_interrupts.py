"""Ctrl-C never hangs a command: pool workers ignore SIGINT (the command decides), and an
interrupted command cancels its pending tasks, gives the running ones a short grace, ends its
workers, and exits 130 with "torsion: interrupted", leaving no process behind and no output
half-written.

A terminal's Ctrl-C reaches every process of the foreground group; the end-to-end test sends
SIGINT to the command's process group the same way, once its workers run."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from torsion.deploy import close_pool, pool_worker_start

CONSOLE = [sys.executable, "-c", "from torsion.cli.main import console; console()"]


def _sigint_disposition(_=None):
    return signal.getsignal(signal.SIGINT) is signal.SIG_IGN


def _sleep_then_mark(marker: str, seconds: float = 20.0) -> str:
    time.sleep(seconds)
    Path(marker).write_text("finished")
    return marker


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _group(pgid: int) -> list[int]:
    """The living processes of process group ``pgid`` (Linux /proc)."""
    found = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            fields = Path(f"/proc/{entry}/stat").read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[2]) == pgid and fields[0] != "Z":
            found.append(int(entry))
    return found


def test_report_pool_workers_ignore_sigint(monkeypatch):
    from torsion.reports.report import figures

    # the figures' own pool, each "case" answering whether its worker ignores SIGINT
    monkeypatch.setattr(figures, "render_case", _sigint_disposition)
    pending = figures.render_cases(["a", "b", "c", "d"], workers=2)
    assert pending.workers == 2
    assert pending.results() == [True] * 4


def test_calibration_pool_workers_ignore_sigint():
    from torsion.calib.executor import ProcessExecutor

    executor = ProcessExecutor(2)
    try:
        assert all(executor.map(_sigint_disposition, range(4)))
    finally:
        executor.close()


def test_a_worker_survives_sigint_and_finishes_its_task(tmp_path):
    # the terminal's SIGINT reaches the worker too: it must not die inside the pool's queue
    from torsion.calib.executor import ProcessExecutor

    executor = ProcessExecutor(1)
    try:
        (handle,) = executor.submit(_sleep_then_mark, [(str(tmp_path / "m"), 1.0)])
        pids = list(executor._get()._processes)
        time.sleep(0.3)
        for pid in pids:
            os.kill(pid, signal.SIGINT)
        try:
            value = handle.result()
        except KeyboardInterrupt:  # the worker took the SIGINT and sent it back
            pytest.fail("the worker was interrupted by SIGINT")
        assert value == str(tmp_path / "m")
    finally:
        executor.close()


def test_an_interrupted_close_ends_a_stuck_worker(tmp_path):
    # the task would run 20 s; the interrupted executor ends it after the grace instead
    from torsion.calib.executor import ProcessExecutor

    marker = tmp_path / "finished"
    executor = ProcessExecutor(1)
    handles = executor.submit(_sleep_then_mark, [(str(marker),)] * 4)
    pids = list(executor._get()._processes)
    time.sleep(0.3)
    with pytest.raises(KeyboardInterrupt):
        try:
            raise KeyboardInterrupt
        finally:
            executor.close()  # in a finally while Ctrl-C propagates, as the commands do
    assert not marker.exists()  # not waited for
    assert not any(_alive(pid) for pid in pids)
    assert handles[-1]._future.cancelled()  # a task not yet queued to a worker cancelled


def test_close_pool_not_interrupted_waits_for_the_running_task(tmp_path):
    from concurrent.futures import ProcessPoolExecutor

    marker = tmp_path / "finished"
    pool = ProcessPoolExecutor(1, initializer=pool_worker_start, initargs=(os.getpid(),))
    future = pool.submit(_sleep_then_mark, str(marker), 0.5)
    time.sleep(0.2)
    close_pool(pool, interrupted=False)
    assert future.result() == str(marker) and marker.read_text() == "finished"


@pytest.fixture(scope="module")
def results(tmp_path_factory) -> Path:
    from tests.reports.campaign import make_campaign

    return make_campaign(tmp_path_factory.mktemp("campaign") / "results", gears=(6, 8, 10, 12))


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
def test_ctrl_c_during_the_report_pool_ends_cleanly(results, tmp_path):
    html = tmp_path / "report.html"
    before = "<html>the report of an earlier run</html>\n"
    for attempt, wait_s in enumerate((0.5, 1.5)):
        html.write_text(before)
        command = subprocess.Popen(
            [*CONSOLE, "report", str(results), "--html", str(html), "--workers", "2"],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,  # its own process group, as a terminal's job
        )
        try:
            deadline = time.monotonic() + 120
            while len(_group(command.pid)) < 3 and command.poll() is None:
                assert time.monotonic() < deadline, "the workers never started"
                time.sleep(0.05)
            assert command.poll() is None, command.communicate()[1]
            time.sleep(wait_s)  # the workers drawing
            os.killpg(command.pid, signal.SIGINT)
            try:
                err = command.communicate(timeout=30)[1]
            except subprocess.TimeoutExpired:
                pytest.fail(f"attempt {attempt}: still running 30 s after Ctrl-C (a hang)")
        finally:
            if command.poll() is None:
                os.killpg(command.pid, signal.SIGKILL)
                command.wait()
        assert command.returncode == 130, err
        assert err.strip().splitlines()[-1] == "torsion: interrupted", err
        assert "Traceback" not in err
        assert _group(command.pid) == []  # no worker left behind
        assert html.read_text() == before  # the earlier output intact
        assert [p.name for p in tmp_path.iterdir()] == ["report.html"]  # no temporary left
