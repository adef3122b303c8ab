"""The clock of a live session: wall time for real use, an injected one for deterministic tests.

Every time the session reads (when an item arrived, when its value reached the sink) and every
wait of a paced replay goes through a clock, so a test with :class:`ManualClock` gives the same
stream, the same latencies and the same results on every run, whatever the machine's load.
"""

from __future__ import annotations

import threading
import time


class SystemClock:
    """Monotonic wall time [s]; :meth:`sleep_until` waits (interruptible by ``stop``)."""

    def now(self) -> float:
        return time.monotonic()

    def sleep_until(self, when_s: float, stop: threading.Event | None = None) -> None:
        delay = when_s - time.monotonic()
        if delay <= 0:
            return
        if stop is not None:
            stop.wait(delay)
        else:
            time.sleep(delay)


class ManualClock:
    """A clock that only moves when told: ``sleep_until`` jumps to the time asked for (a paced
    replay runs at once, in order), ``advance`` moves it on. Thread-safe."""

    def __init__(self, start_s: float = 0.0):
        self._now = float(start_s)
        self._lock = threading.Lock()

    def now(self) -> float:
        with self._lock:
            return self._now

    def advance(self, seconds: float) -> None:
        with self._lock:
            self._now += float(seconds)

    def sleep_until(self, when_s: float, stop: threading.Event | None = None) -> None:
        with self._lock:
            self._now = max(self._now, float(when_s))
