"""Run detection as the data arrives, with ingest's own rules.

:class:`LiveRunDetector` keeps the decoded CAN signals (``torsion.ingest.j1939.StreamDecoder``,
chunk by chunk) and the live speeds over a sliding window, and every ``check_s`` of data asks
ingest's :func:`~torsion.ingest.runs.find_runs` (run start and end from the reference speed and
the pedal, the gear from ETC2 SPN 523 or the engine-to-output speed ratio, the throttle from
SPN 91, the load from CVW) for the runs in the window. A run whose end lies ``end_margin_s``
before the newest data of every source (the watermark; ``dip_max_s`` more without pickups,
whose CAN engine speed's dips are bridged) is complete: it is handed on, once, and
the window moves past it; a run reaching the watermark is in progress (its gear, load and
throttle are the live status). The window never holds more than ``window_s`` seconds, so memory
is bounded; a run longer than that is cut at the window (said in its warnings).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd


@dataclass
class _Speeds:
    time_s: np.ndarray
    speed_rpm: np.ndarray
    rate_hz: float


class SpeedRing:
    """The last ``capacity`` samples of one uniform speed channel on the grid ``i / rate``."""

    def __init__(self, rate_hz: float, seconds: float):
        self.rate_hz = float(rate_hz)
        self.capacity = int(seconds * rate_hz)
        self._values = np.full(self.capacity, np.nan)
        self.first_index: int | None = None
        self.end_index = 0  # one past the newest sample's grid index

    def add(self, time_s: np.ndarray, speed_rpm: np.ndarray) -> None:
        if not len(time_s):
            return
        index = np.round(np.asarray(time_s) * self.rate_hz).astype(np.int64)
        if self.first_index is None:
            self.first_index = int(index[0])
            self.end_index = int(index[0])
        keep = index >= self.end_index
        index, values = index[keep], np.asarray(speed_rpm)[keep]
        if not len(index):
            return
        self._values[index % self.capacity] = values
        self.end_index = int(index[-1]) + 1

    def span(self, first_s: float, last_s: float) -> tuple[np.ndarray, np.ndarray]:
        if self.first_index is None:
            return np.empty(0), np.empty(0)
        lo = max(
            int(np.ceil(first_s * self.rate_hz - 1e-9)),
            self.first_index,
            self.end_index - self.capacity,
        )
        hi = min(int(np.floor(last_s * self.rate_hz + 1e-9)) + 1, self.end_index)
        if hi <= lo:
            return np.empty(0), np.empty(0)
        index = np.arange(lo, hi)
        return index / self.rate_hz, self._values[index % self.capacity]

    @property
    def last_s(self) -> float:
        return (self.end_index - 1) / self.rate_hz if self.first_index is not None else -np.inf


class LiveRunDetector:
    """Runs found as the data arrives (module doc)."""

    def __init__(
        self,
        facts,
        rate_hz: float,
        dbc=None,
        *,
        check_s: float = 1.0,
        end_margin_s: float = 1.0,
        window_s: float = 120.0,
    ):
        from torsion.ingest.j1939 import StreamDecoder

        self.facts, self.rate_hz = facts, float(rate_hz)
        self.check_s, self.end_margin_s, self.window_s = check_s, end_margin_s, window_s
        self.decoder = StreamDecoder(dbc, source=facts.file)
        self._signals: list[pd.DataFrame] = []
        self._frames: list[pd.DataFrame] = []
        self.speeds: dict[str, SpeedRing] = {}
        self.window_start_s = -np.inf
        self._last_check = -np.inf
        self.completed = 0
        self.in_progress = None  # the run reaching the watermark, if any

    def add_frames(self, frames: pd.DataFrame) -> None:
        """Frames wait here until the next check decodes them together (one decode per check
        instead of per batch: the decoder's cost is mostly per call)."""
        self._frames.append(frames)

    def _decode(self) -> None:
        if not self._frames:
            return
        frames = (
            pd.concat(self._frames, ignore_index=True)
            if len(self._frames) > 1
            else (self._frames[0])
        )
        self._frames = []
        signals = self.decoder.decode(frames.sort_values("time_s", kind="stable"))
        if len(signals):
            self._signals.append(signals)

    def add_speed(self, name: str, time_s: np.ndarray, speed_rpm: np.ndarray) -> None:
        ring = self.speeds.get(name)
        if ring is None:
            ring = self.speeds[name] = SpeedRing(self.rate_hz, self.window_s + 10.0)
        ring.add(time_s, speed_rpm)

    def signals(self) -> pd.DataFrame | None:
        if not self._signals:
            return None
        table = (
            pd.concat(self._signals, ignore_index=True)
            if len(self._signals) > 1
            else (self._signals[0])
        )
        self._signals = [table]
        return table

    def _trim(self, start_s: float) -> None:
        table = self.signals()
        if table is not None:
            self._signals = [table[table["time_s"] >= start_s].reset_index(drop=True)]

    def check(self, watermark_s: float, final: bool = False) -> list:
        """The runs completed by ``watermark_s`` (every run left when ``final``)."""
        from torsion.ingest.runs import RunCriteria, find_runs

        if not final and watermark_s - self._last_check < self.check_s:
            return []
        self._last_check = watermark_s
        self._decode()
        first = max(self.window_start_s, watermark_s - self.window_s)
        self._trim(first)
        speeds = {}
        for name, ring in self.speeds.items():
            t, v = ring.span(first, watermark_s)
            if len(t) > 16:
                speeds[name] = _Speeds(t, v, self.rate_hz)
        if speeds:
            n = min(len(s.time_s) for s in speeds.values())  # one span for every channel
            speeds = {
                k: _Speeds(s.time_s[:n], s.speed_rpm[:n], s.rate_hz) for k, s in speeds.items()
            }
        elif self.signals() is None:
            return []  # nothing yet; without pickups the CAN engine speed (SPN 190) is used
        runs = find_runs(self.signals(), speeds, self.facts)
        # without pickups the reference is the CAN engine speed, whose dips up to dip_max_s
        # are bridged (RunCriteria): a run's end is only sure that much later
        margin = self.end_margin_s if speeds else self.end_margin_s + RunCriteria().dip_max_s
        runs = [r for r in runs if r.metadata.get("kind") != "tip_in"]
        done, self.in_progress = [], None
        for run in runs:
            end = float(run.time_s[-1])
            if final or end < watermark_s - margin:
                self.completed += 1
                run.name = f"{self.facts.name_prefix}_r{self.completed:02d}"
                done.append(run)
                self.window_start_s = end + 1.0 / self.rate_hz
            else:
                self.in_progress = run
        return done
