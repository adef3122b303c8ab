"""Progress: one plain line per step when stderr is not a terminal, a bar that redraws in place
(carriage returns, no newline per step) when it is."""

from __future__ import annotations

import io

from torsion.progress import Progress


class _Terminal(io.StringIO):
    def isatty(self) -> bool:
        return True


def test_plain_lines_in_a_log():
    log = io.StringIO()
    with Progress("simulate", 3, stream=log) as bar:
        for name in ("a", "b", "c"):
            bar.step(name)
    lines = log.getvalue().splitlines()
    assert len(lines) == 3  # one line per step, never two steps on one line
    assert lines[0].startswith("simulate [1/3,") and lines[0].endswith(": a")
    assert lines[2].startswith("simulate [3/3,")
    assert "\r" not in log.getvalue()


def test_a_bar_on_a_terminal():
    tty = _Terminal()
    with Progress("track", 4, stream=tty) as bar:
        for _ in range(4):
            bar.step()
    text = tty.getvalue()
    assert "\r" in text and "4/4" in text
    assert text.count("\n") <= 1  # redrawn in place, closed with one newline


def test_quiet_prints_nothing():
    log = io.StringIO()
    with Progress("x", 2, quiet=True, stream=log) as bar:
        bar.step("a")
    assert log.getvalue() == ""


def test_simulated_time_in_a_log_is_one_line_per_tenth():
    """Issue 14: simulate's progress was printed twice on one line ('\\r' in a log). 1000 calls
    over a 4 s run give one full line per tenth of it: 10 lines, 10 % … 100 %."""
    log = io.StringIO()
    with Progress("simulate gear 10, full", total=4.0, stream=log) as bar:
        for i in range(1, 1001):
            bar.at(4.0 * i / 1000, "simulated")
    lines = log.getvalue().splitlines()
    assert [line.split("[")[1].split(" %")[0] for line in lines] == [
        str(p) for p in range(10, 101, 10)
    ]
    assert "\r" not in log.getvalue()
    tty = _Terminal()
    with Progress("simulate", total=4.0, stream=tty) as bar:
        for i in range(1, 101):
            bar.at(0.04 * i)
    assert "\r" in tty.getvalue() and tty.getvalue().count("\n") <= 1


def test_a_heartbeat_speaks_while_a_silent_step_runs():
    import time

    from torsion.progress import Heartbeat

    log = io.StringIO()
    with Heartbeat("calibrate", every_s=0.05, stream=log) as beat:
        deadline = time.monotonic() + 30.0  # a loaded machine may delay the thread
        while beat.beats < 2 and time.monotonic() < deadline:
            time.sleep(0.01)
    lines = log.getvalue().splitlines()
    assert beat.beats == len(lines) >= 2 and lines[0].startswith("calibrate: working, ")
    time.sleep(0.15)
    assert len(log.getvalue().splitlines()) == len(lines)  # stopped with the step
    quiet = io.StringIO()
    with Heartbeat("x", every_s=0.01, quiet=True, stream=quiet):
        time.sleep(0.05)
    assert quiet.getvalue() == ""
