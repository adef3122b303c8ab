"""Progress of long stages: a bar in a terminal, one plain line per step elsewhere.

Every long stage (ingest files, tracking runs, calibration evaluations, simulations, report
figures) reports through :class:`Progress`. On a terminal (stderr a TTY) it draws a tqdm bar
that redraws in place; in a log file or CI (not a TTY) it prints one line per step, so nothing is
ever written twice on one line. ``quiet`` prints nothing.
"""

from __future__ import annotations

import sys
import time
from typing import IO


class Progress:
    """``with Progress("track", total=14) as p: … p.step("g10_full_wot_r01")``."""

    def __init__(
        self, label: str, total: int | None = None, quiet: bool = False, stream: IO | None = None
    ):
        self.label = label
        self.total = total
        self.quiet = quiet
        self.stream = stream or sys.stderr
        self.done = 0
        self.started = time.perf_counter()
        self._bar = None
        if not quiet and _is_tty(self.stream):
            from tqdm import tqdm

            self._bar = tqdm(
                total=total, desc=label, file=self.stream, leave=True, dynamic_ncols=True
            )

    def step(self, text: str = "", n: int = 1) -> None:
        self.done += n
        if self.quiet:
            return
        if self._bar is not None:
            if text:
                self._bar.set_postfix_str(text, refresh=False)
            self._bar.update(n)
            return
        count = f"{self.done}/{self.total}" if self.total else f"{self.done}"
        elapsed = time.perf_counter() - self.started
        tail = f": {text}" if text else ""
        print(f"{self.label} [{count}, {elapsed:.1f} s]{tail}", file=self.stream, flush=True)

    def at(self, value: float, text: str = "") -> None:
        """Progress of a continuous quantity (simulated seconds out of ``total``): the bar follows
        it in a terminal; elsewhere one line per tenth of ``total`` (never on one line twice)."""
        if self.quiet:
            return
        total = float(self.total or 0.0)
        value = min(float(value), total) if total else float(value)
        if self._bar is not None:
            if text:
                self._bar.set_postfix_str(text, refresh=False)
            self._bar.update(value - self._bar.n)
            return
        tenth = int(10.0 * value / total + 1e-9) if total else 0
        if tenth <= getattr(self, "_tenth", 0):
            return
        self._tenth = tenth
        elapsed = time.perf_counter() - self.started
        tail = f": {text}" if text else ""
        print(
            f"{self.label} [{100.0 * value / total:.0f} %, {elapsed:.1f} s]{tail}",
            file=self.stream,
            flush=True,
        )

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class Heartbeat:
    """A line every ``every_s`` seconds while a long step with no progress of its own runs
    (``with Heartbeat("calibrate"): …``): the elapsed time, so a log is never silent for long.
    A daemon thread; ``quiet`` starts none."""

    def __init__(
        self, label: str, every_s: float = 10.0, quiet: bool = False, stream: IO | None = None
    ):
        self.label = label
        self.every_s = every_s
        self.quiet = quiet
        self.stream = stream or sys.stderr
        self.beats = 0
        self._stop = None
        self._thread = None

    def __enter__(self) -> Heartbeat:
        if self.quiet:
            return self
        import threading

        self._stop = threading.Event()
        self.started = time.perf_counter()

        def beat() -> None:
            while not self._stop.wait(self.every_s):
                self.beats += 1
                elapsed = time.perf_counter() - self.started
                print(f"{self.label}: working, {elapsed:.0f} s", file=self.stream, flush=True)

        self._thread = threading.Thread(target=beat, name=f"heartbeat {self.label}", daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        if self._thread is not None:
            self._stop.set()
            self._thread.join()
            self._thread = None


def _is_tty(stream) -> bool:
    try:
        return bool(stream.isatty())
    except (AttributeError, ValueError):
        return False
