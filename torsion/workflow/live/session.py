"""A live session: sources → one stream → speed, runs, order columns → viewer, log, summary.

:class:`LiveSession` starts the sources, then takes the stream's items in the calling thread
(:meth:`LiveSession.run`) until every source has ended or :meth:`LiveSession.stop` is called
(the command line calls it on Ctrl-C and SIGTERM). Per item, in order:

1. the raw item is written to the MCAP test log (``--save``) as it came;
2. CAN frames are decoded for run detection; pulses and edges feed each channel's
   :class:`~.speed.LiveSpeed`, whose new speed samples go to the run detector's window, to the
   viewer (in columns per reference revolution), and to the order columns (one per completed
   rpm increment: the order map and the short-window cut);
3. every ``check_s`` of data the run detector runs; a run found in progress starts the model's
   prediction for its gear and load (worker process); a run completed is tracked offline
   (:func:`~torsion.ingest.tracking.track.track_run` with the session's
   :class:`~torsion.ingest.tracking.settings.TrackingSettings`, on speeds computed from the
   run's buffered edges with the frozen tooth spacing), its resonances kept for the summary and
   its cut compared with the prediction's band.

The latency of an item is the clock time its value reached the sink minus its ``due_s``.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .clock import SystemClock
from .stream import EdgesItem, EndItem, FramesItem, LatencyHistogram, LiveQueue, PulsesItem

SPEED_RATE_HZ = 2048.0
PREDICTION_WAIT_S = 600.0  # at a run's end, the longest wait for the model's prediction


def release_memory() -> None:
    """Give the heap's free pages back to the system after a run's tracking: its arrays,
    freed, stay in glibc's per-thread arenas and in pyarrow's pool otherwise, and the resident
    size of a session that runs for hours creeps up by fragmentation. (The larger growth once
    measured over a 30-minute replay, 1.6 times, was a replay's frames running ahead of its
    pickup chunks: ``Pacing`` in ``sources.py``.)"""
    import ctypes
    import sys

    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL("libc.so.6").malloc_trim(0)
        except (OSError, AttributeError):  # not glibc
            pass
    pyarrow = sys.modules.get("pyarrow")
    if pyarrow is not None:
        pyarrow.default_memory_pool().release_unused()


def conditions_text(key: tuple) -> str:
    """A prediction's (gear, load, throttle) in words: a load that is a mass in kg."""
    gear, load, throttle = key
    load = f"{load} kg" if str(load).replace(".", "", 1).isdigit() else load
    return f"gear {gear}, load {load}, throttle {'wot' if throttle >= 1 else f'{throttle:g}'}"


@dataclass
class LiveSettings:
    """How a live session processes its stream (every field has a default).

    sensors: channel → sensor metadata (``teeth``, ``keep_orders``…); a log's own metadata and
        a manifest's ``[[sensors]]`` are merged over it by the caller.
    tracking: the :class:`TrackingSettings` of the offline tracking at each run's end (default
        its defaults, what ``torsion track`` uses).
    speed_rate_hz: the speed channels' rate [Hz] (the campaign's ``speed_rate_hz``).
    map_step_rpm, map_revolutions, max_order: the live order map's increment, window and range.
    band: the prediction's band, a fraction of its amplitude (0.25: ±25 %).
    check_s: how often (data time) runs are looked for.
    queue_size: items the stream holds before a real-time source drops (counted).
    learn_revolutions: revolutions the tooth spacing is learned over before it is frozen.
    update_s: a channel's speed is computed once this much data [s] waits: fewer, longer
        pulse-to-speed windows run faster (``--rate max``: 0.5 s), shorter ones add less
        latency (real time: 0.1 s, one chunk).
    """

    sensors: dict = field(default_factory=dict)
    tracking: object = None
    speed_rate_hz: float = SPEED_RATE_HZ
    map_step_rpm: float = 25.0
    map_revolutions: int = 8
    max_order: float = 12.0
    band: float = 0.25
    check_s: float = 1.0
    queue_size: int = 512
    learn_revolutions: int = 40
    update_s: float = 0.1  # speed computed when this much new data waits (per channel)
    dbc: object = None
    params: str | None = None
    name_prefix: str = "live"


@dataclass
class RunResult:
    name: str
    start_s: float
    end_s: float
    gear: object
    load: object
    throttle: object
    tracking: object  # TrackingResult
    warnings: list = field(default_factory=list)
    complete: bool = True  # False: the session was stopped before the run's end was seen
    prediction: str | None = None  # with --params: whether the model's prediction ran

    def to_dict(self) -> dict:
        out = {
            "name": self.name,
            "start_s": self.start_s,
            "end_s": self.end_s,
            "gear": self.gear,
            "load": self.load,
            "throttle": self.throttle,
            "complete": self.complete,
            "channels": {},
            "warnings": list(self.warnings),
        }
        if self.prediction is not None:
            out["prediction"] = self.prediction
        for name, channel in self.tracking.channels.items():
            for order, track in channel.orders.items():
                # the resonance keys of `torsion track --json` (no resonance: its maximum)
                values = track.resonance.to_json_dict()
                out["channels"].setdefault(name, {})[f"{order:g}"] = {
                    k: v if isinstance(v, bool) else float(v) for k, v in values.items()
                }
        return out


class LiveSession:
    def __init__(
        self,
        sources: list,
        settings: LiveSettings | None = None,
        *,
        clock=None,
        save: str | Path | None = None,
        viewer=None,
    ):
        from torsion.ingest.tracking.settings import TrackingSettings

        self.sources = list(sources)
        self.settings = s = settings or LiveSettings()
        self.tracking = s.tracking if s.tracking is not None else TrackingSettings()
        self.clock = clock or SystemClock()
        self.queue = LiveQueue(s.queue_size)
        self.stop_event = threading.Event()
        self.viewer = viewer
        self.save_path = Path(save) if save else None
        self.writer = None
        self.speeds: dict = {}
        self.latencies = LatencyHistogram()  # bounded, whatever the session's length
        self.runs: list[dict] = []  # RunResult.to_dict() of each run tracked
        self.last_tracking = None  # the TrackingResult of the last run
        # the readers' warnings of replayed logs first, as ingest gives them
        self.warnings: list[str] = [
            w for x in self.sources for w in getattr(x, "read_warnings", [])
        ]
        self.received: dict[str, int] = {}
        self.last_time: dict[str, float] = {}
        self.frames_saved = 0
        self.columns = 0
        self.sent_columns = 0
        self._ended: set[str] = set()
        self._status_key = None
        self._stopped_early = False
        self._drawn: set = set()  # predictions drawn in the viewer
        self._waiting: dict[str, list] = {}
        self._waiting_from: dict[str, float] = {}
        from torsion.ingest.runs import LogFacts

        from .detect import LiveRunDetector
        from .orders import OrderColumns
        from .prediction import PredictionWorker

        source = self.sources[0].name if self.sources else "live"
        self.detector = LiveRunDetector(
            LogFacts(file=source, name_prefix=s.name_prefix),
            s.speed_rate_hz,
            s.dbc,
            check_s=s.check_s,
        )
        reference = self.tracking.reference or "flywheel"
        # a column is taken once every channel's speed has reached it: a speed lags its data by
        # up to update_s (computed once that much waits) and 3 tooth intervals (measured
        # 0.511 s at update_s 0.5, 0.111 s at 0.1); 0.25 s more covers 3 teeth of a 36-tooth
        # wheel down to 20 rpm
        self.order_columns = OrderColumns(
            reference,
            self.tracking.orders,
            s.map_step_rpm,
            s.map_revolutions,
            s.max_order,
            hold_s=s.update_s + 0.25,
        )
        self.predictions = PredictionWorker(s.params, self.tracking)
        self.prediction_by_run: dict = {}

    # ---- setup
    def _open_writer(self) -> None:
        if self.save_path is None:
            return
        from torsion.ingest.testlog import TestLogWriter

        channels, edges, metadata = {}, {}, {}
        for source in self.sources:
            c, e = source.sensors()
            channels.update(
                {
                    n: (u, r, st, {**m, **self.settings.sensors.get(n, {})})
                    for n, (u, r, st, m) in c.items()
                }
            )
            edges.update({n: {**m, **self.settings.sensors.get(n, {})} for n, m in e.items()})
            metadata.update(source.metadata())
        self.writer = TestLogWriter(self.save_path, metadata, channels, edges)

    def _sensor(self, name: str, meta: dict) -> dict:
        return {**meta, **self.settings.sensors.get(name, {})}

    def _live_speed(self, name: str):
        from .speed import LiveSpeed, LiveWheel

        if name in self.speeds:
            return self.speeds[name]
        meta = {}
        for source in self.sources:
            c, e = source.sensors()
            if name in c:
                meta = c[name][3]
            elif name in e:
                meta = e[name]
        meta = self._sensor(name, meta)
        if meta.get("teeth") is None:
            self.speeds[name] = None
            self.warnings.append(f"channel {name!r}: no teeth per revolution; no speed")
            return None
        engine = self.engine_channel()
        ratio = 1.0 if name == engine else None
        speed = LiveSpeed(
            name,
            LiveWheel.from_meta(meta, shaft_ratio=ratio),
            self.settings.speed_rate_hz,
            learn_revolutions=self.settings.learn_revolutions,
        )
        if name == engine and meta.get("shaft_ratio") is None:
            speed.ratio_from = "engine"
        elif engine is not None:
            speed.engine_speed = self._engine_speed
        self.speeds[name] = speed
        return speed

    def engine_channel(self) -> str | None:
        """The channel turning at engine speed, by ingest's rule (its name or ``location``:
        flywheel, engine, engine_speed), else the tracking's reference when one is given."""
        if not hasattr(self, "_engine"):
            from types import SimpleNamespace

            from torsion.ingest.pipeline import _engine_channel

            channels = {}
            for source in self.sources:
                c, e = source.sensors()
                channels.update({n: SimpleNamespace(meta=m[3]) for n, m in c.items()})
                channels.update({n: SimpleNamespace(meta=m) for n, m in e.items()})
            found = _engine_channel(channels, SimpleNamespace(sensors=self.settings.sensors))
            self._engine = found or self.tracking.reference
        return self._engine

    def _engine_speed(self, first_s: float, last_s: float):
        """The engine's speed between ``first_s`` and ``last_s`` as (time_s, rpm), from its
        pulses' edges (or its speed channel); None while it has none there."""
        engine = self.engine_channel()
        live = self.speeds.get(engine)
        if live is not None:
            result = live.speed_over(first_s - 1.0, last_s + 1.0)
            return None if result is None else (result.time_s, result.speed_rpm)
        ring = self.detector.speeds.get(engine)
        if ring is None:
            return None
        t, v = ring.span(first_s, last_s)
        return (t, v) if len(t) > 1 else None

    # ---- the loop
    def stop(self) -> None:
        self.stop_event.set()

    def run(self) -> dict:
        """Process the stream until every source ends or :meth:`stop`; returns the summary."""
        self._open_writer()
        expected = set()
        try:
            for source in self.sources:
                source.start(self.queue, self.clock, self.stop_event)
                expected |= (
                    set(source.end_names()) if hasattr(source, "end_names") else {source.name}
                )
            while not expected <= self._ended:
                if self.stop_event.is_set():
                    self._stopped_early = True
                    break
                item = self.queue.get(timeout=0.1)
                if item is not None:
                    self._handle(item)
                self._poll_predictions()
        finally:
            self.stop_event.set()
            for source in self.sources:
                source.stop()
            for source in self.sources:
                source.join(timeout=5.0)
            while (item := self.queue.get_nowait()) is not None:  # what had arrived
                self._handle(item, final=True)
            self._finish()
        return self.summary()

    def _handle(self, item, final: bool = False) -> None:
        if isinstance(item, EndItem):
            self._ended.add(item.source)
            return
        self.received[item.source] = self.received.get(item.source, 0) + item.records
        if isinstance(item, FramesItem):
            if self.writer is not None:
                self.writer.append_frames(item.frames)
                self.frames_saved += len(item.frames)
            self.detector.add_frames(item.frames)
            key = "can"
        elif isinstance(item, PulsesItem):
            if self.writer is not None:
                self.writer.append(item.name, item.data)
            key = item.name
            if item.unit.strip().lower() in ("rpm", "1/min"):
                t = item.start_s + np.arange(len(item.data)) / item.rate_hz
                self._speed_samples(item.name, t, np.asarray(item.data, float))
            else:
                speed = self._live_speed(item.name)
                if speed is not None:
                    speed.feed_pulses(item.start_s, item.rate_hz, item.data)
                    self._speed_update(item.name, speed, item)
        elif isinstance(item, EdgesItem):
            if self.writer is not None:
                self.writer.append_edges(item.name, item.times_s)
            key = item.name
            speed = self._live_speed(item.name)
            if speed is not None:
                speed.feed_edges(item.times_s)
                self._speed_update(item.name, speed, item)
        else:
            return
        self.last_time[key] = max(self.last_time.get(key, -np.inf), item.last_time_s)
        self._after(item)

    def _speed_update(self, name: str, speed, item) -> None:
        """Speed once ``update_s`` of data waits; the waiting items' latencies then count."""
        waiting = self._waiting.setdefault(name, [])
        waiting.append(item.due_s)
        first = self._waiting_from.setdefault(name, item.last_time_s)
        if item.last_time_s - first < self.settings.update_s - 1e-9:
            return
        update = speed.update()
        if update is not None:
            self._speed_samples(name, update.time_s, update.speed_rpm)
        now = self.clock.now()
        self.latencies.add([now - due for due in waiting])
        self._waiting[name] = []
        del self._waiting_from[name]

    def _speed_samples(self, name: str, t: np.ndarray, v: np.ndarray) -> None:
        self.detector.add_speed(name, t, v)
        if self.viewer is not None:
            ref = self.detector.speeds.get(self.order_columns.reference)
            rpm = np.nanmean(v) if len(v) and np.isfinite(v).any() else 600.0
            if ref is not None and ref.first_index is not None:
                _, recent = ref.span(ref.last_s - 0.05, ref.last_s)
                if len(recent) and np.isfinite(recent).any():
                    rpm = float(np.nanmean(recent))
            self.sent_columns += self.viewer.speed(name, t, v, 60.0 / max(rpm, 60.0))

    def watermark(self) -> float:
        """The data time every live channel has reached."""
        return min(self.last_time.values()) if self.last_time else -np.inf

    def _after(self, item) -> None:
        watermark = self.watermark()
        self._columns(watermark)
        for run in self.detector.check(watermark):
            self._complete(run)
        self._status(watermark)
        if self.viewer is not None and isinstance(item, PulsesItem | EdgesItem):
            health = {"queue_dropped": sum(self.queue.dropped.values())}
            for name, speed in self.speeds.items():
                if speed is not None:
                    health[f"{name}/dropouts"] = speed.dropouts
            self.viewer.health(item.last_time_s, health)
        if isinstance(item, FramesItem):  # decoded into the run detector: reached the sink
            self.latencies.add(self.clock.now() - item.due_s)

    def _columns(self, watermark: float, final: bool = False) -> None:
        for col in self.order_columns.update(self.detector.speeds, watermark, final):
            self.columns += 1
            if self.viewer is not None:
                self.viewer.column(col, None)

    def _status(self, watermark: float) -> None:
        run = self.detector.in_progress
        if run is None:
            key = None
        else:
            key = (run.gear, run.load, run.throttle)
        if key == self._status_key:
            return
        self._status_key = key
        if run is None:
            text = "no run in progress"
        else:
            text = (
                f"run in progress from {run.start_s:.2f} s: gear {run.gear}, load "
                f"{run.load}, throttle {run.throttle}"
            )
            self._predict(run)
            if self.viewer is not None:
                self.viewer.reset_map()
        if self.viewer is not None:
            self.viewer.status(watermark, text)

    def _bus_value(self, spn: int):
        """The newest finite value of ``spn`` on the bus (None without one)."""
        from torsion.ingest.samples import series

        signals = self.detector.signals()
        if signals is None:
            return None
        samples = series(signals, spn).finite()
        return float(samples.v[-1]) if len(samples) else None

    def _conditions(self, run):
        """The prediction's conditions of ``run``: its gear, load and throttle; while it is in
        progress and not yet named by the run detection, the bus's current gear (ETC2 SPN 523)
        and gross combination weight (CVW SPN 1760). None without a gear."""
        from .prediction import Conditions

        gear = run.gear if run.gear is not None else self._bus_value(523)
        if gear is None or not 1 <= gear <= 30:
            return None
        kg = run.load_kg if run.load_kg is not None else self._bus_value(1760)
        word = str(run.load or "").strip().lower()
        if word in ("empty", "full"):
            load = word  # the preset's own load case
        elif kg is not None:
            load = f"{kg:.0f}"  # a mass: the model is loaded with it (calib.predict)
        else:
            load = "full"
        throttle = 1.0 if str(run.throttle or "wot").lower() == "wot" else 0.5
        start = float(run.speeds_rpm[run.reference][0]) if run.speeds_rpm else 650.0
        teeth = tuple(sorted((n, s.teeth) for n, s in self.speeds.items() if s is not None))
        return Conditions(int(gear), load, float(kg or 0.0), throttle, start, teeth)

    def _predict(self, run) -> None:
        conditions = self._conditions(run)
        if conditions is not None:
            self.predictions.request(conditions)

    def _poll_predictions(self) -> None:
        self.predictions.ready()
        for key, cut in self.predictions.results.items():
            if key in self._drawn:
                continue
            self._drawn.add(key)
            if cut is None or self.viewer is None:
                continue
            reference = self.tracking.reference or "flywheel"
            order = float(self.tracking.orders[0])
            if reference in cut and order in cut[reference]:
                rpm, amp = cut[reference][order]
                self.viewer.prediction(rpm, amp, self.settings.band)

    # ---- a run's end
    def run_speeds(self, run):
        """The run's speeds from its buffered edges (frozen spacing), on its own grid."""
        from torsion.ingest.types import Run

        t0, t1 = float(run.time_s[0]), float(run.time_s[-1])
        speeds = {}
        for name in run.speeds_rpm:
            live = self.speeds.get(name)
            if live is None:
                speeds[name] = run.speeds_rpm[name]  # a speed channel: as it came
                continue
            result = live.speed_over(t0 - 1.0, t1 + 1.0, t0, t1 + 0.5 / run.rate_hz)
            if result is None or len(result.speed_rpm) != len(run.time_s):
                speeds[name] = run.speeds_rpm[name]
            else:
                speeds[name] = result.speed_rpm
        return Run(
            name=run.name,
            start_s=t0,
            rate_hz=run.rate_hz,
            speeds_rpm=speeds,
            reference=run.reference,
            gear=run.gear,
            load=run.load,
            load_kg=run.load_kg,
            throttle=run.throttle,
            source=run.source,
            metadata=dict(run.metadata),
            warnings=list(run.warnings),
        )

    def _complete(self, run, complete: bool = True) -> None:
        from torsion.ingest.tracking.track import track_run

        tracked_run = self.run_speeds(run)
        try:
            result = track_run(tracked_run, self.tracking)
        except Exception as exc:  # said, and the run is still listed; the stream goes on
            text = f"{run.name}: not tracked: {exc}"
            self.warnings.append(text)
            self.runs.append(
                {
                    "name": run.name,
                    "start_s": float(run.time_s[0]),
                    "end_s": float(run.time_s[-1]),
                    "gear": run.gear,
                    "load": run.load,
                    "throttle": run.throttle,
                    "complete": complete,
                    "channels": {},
                    "warnings": [text],
                }
            )
            return
        record = RunResult(
            run.name,
            float(run.time_s[0]),
            float(run.time_s[-1]),
            run.gear,
            run.load,
            run.throttle,
            result,
            list(result.warnings),
            complete,
        )
        if not complete:
            record.warnings.append(
                f"{run.name}: the session was stopped at {record.end_s:.2f} s, before the run's "
                "end was seen: tracked up to there"
            )
        self._compare(record, run)
        self.runs.append(record.to_dict())  # the tracking result itself is not kept
        release_memory()
        self.last_tracking = result
        if self.viewer is not None:
            self.viewer.status(
                record.end_s,
                f"{run.name} complete: "
                + ", ".join(
                    f"{n} order 3 {v['3']['critical_rpm']:.0f} rpm "
                    f"{v['3']['peak_amplitude_rpm']:.1f} rpm"
                    for n, v in self.runs[-1]["channels"].items()
                    if "3" in v
                ),
            )

    def _compare(self, record: RunResult, run) -> None:
        """A warning when the measured cut leaves the prediction's band."""
        if self.settings.params is None:
            return
        conditions = self._conditions(run)
        if conditions is None:
            record.prediction = "not run: the run's gear is not known"
            return
        key = (conditions.gear, conditions.load, conditions.throttle)
        what = conditions_text(key)
        self.predictions.request(conditions)  # when the run in progress did not name them
        self.predictions.wait(PREDICTION_WAIT_S)
        self.predictions.ready()
        if key not in self.predictions.results:
            record.prediction = f"not run: {what} not ready after {PREDICTION_WAIT_S:.0f} s"
            return
        cut = self.predictions.results[key]
        if cut is None:
            record.prediction = f"failed for {what} (see the warnings)"
            return
        compared = [
            (name, order)
            for name, channel in record.tracking.channels.items()
            for order in channel.orders
            if name in cut and float(order) in cut[name]
        ]
        if not compared:
            record.prediction = f"ran for {what}; no tracked order to compare with"
            return
        before = len(record.warnings)
        for name, channel in record.tracking.channels.items():
            for order, track in channel.orders.items():
                if name not in cut or float(order) not in cut[name]:
                    continue
                p_rpm, p_amp = cut[name][float(order)]
                lo, hi = max(p_rpm.min(), track.rpm.min()), min(p_rpm.max(), track.rpm.max())
                inside = (track.rpm >= lo) & (track.rpm <= hi)
                if not inside.any():
                    continue
                predicted = np.interp(track.rpm[inside], p_rpm, p_amp)
                measured = track.amplitude_rpm[inside]
                band = self.settings.band
                out = (measured > predicted * (1 + band)) | (measured < predicted * (1 - band))
                if out.mean() > 0.1:
                    text = (
                        f"{record.name}: {name} order {order:g}: the measured cut leaves the "
                        f"prediction's ±{band:.0%} band over {out.mean():.0%} of "
                        f"{lo:.0f}-{hi:.0f} rpm (largest ratio "
                        f"{np.nanmax(measured / predicted):.2f})"
                    )
                    record.warnings.append(text)
                    self.warnings.append(text)
                    if self.viewer is not None:
                        self.viewer.status(record.end_s, text, warn=True)
        left = len(record.warnings) - before
        band = f"±{self.settings.band:.0%} band"
        record.prediction = f"ran for {what}: " + (
            f"{left} of {len(compared)} cuts leave its {band}"
            if left
            else f"{len(compared)} cuts within its {band}"
        )

    def _finish(self) -> None:
        try:
            for speed in self.speeds.values():
                if speed is not None:
                    speed.flush_head()
                    update = speed.update(final=True)
                    if update is not None:
                        self._speed_samples(speed.name, update.time_s, update.speed_rpm)
            if self.last_time:
                self._columns(self.watermark(), final=True)  # those held, and the last speeds'
                stopped = self._stopped_early
                for run in self.detector.check(self.watermark(), final=True):
                    # a run reaching the watermark when stopped was cut by the stop
                    end = float(run.time_s[-1])
                    cut = stopped and end >= self.watermark() - self.detector.end_margin_s
                    self._complete(run, complete=not cut)
            self._poll_predictions()
        finally:
            for speed in self.speeds.values():
                if speed is not None:
                    self.warnings += speed.warnings
            for source in self.sources:
                self.warnings += list(getattr(source, "errors", []))
            self.warnings += self.predictions.errors
            self.predictions.close()
            if self.writer is not None:
                self.writer.close()
            if self.viewer is not None:
                try:
                    self.viewer.close()
                except RuntimeError as exc:  # a viewer gone away: said; the summary still made
                    self.warnings.append(f"viewer: the recording was not all sent: {exc}")

    def _prediction_summary(self) -> dict | None:
        """With ``--params``: the conditions simulated, and those that failed or never ran."""
        if self.settings.params is None:
            return None
        results, name = self.predictions.results, conditions_text
        requested = self.predictions.requested
        return {
            "params": str(self.settings.params),
            "ran": [name(k) for k in requested if results.get(k) is not None],
            "failed": [name(k) for k in requested if k in results and results[k] is None],
            "not_finished": [name(k) for k in requested if k not in results],
        }

    def summary(self) -> dict:
        p50, p99 = self.latencies.percentile(50), self.latencies.percentile(99)
        names = {s.name for s in self.sources}
        dropped = {n: int(self.queue.dropped.get(n, 0)) for n in sorted(names)}
        return {
            "runs": list(self.runs),
            "dropped": dropped,
            "dropped_records": {n: int(self.queue.dropped_records.get(n, 0)) for n in names},
            "received": dict(self.received),
            "latency_p50_ms": None if p50 is None else 1e3 * p50,
            "latency_p99_ms": None if p99 is None else 1e3 * p99,
            "order_cut_window_revolutions": self.settings.map_revolutions,
            "order_cut_window_latency_ms_at_1000_rpm": 1e3
            * self.order_columns.window_latency_s(1000.0, self.settings.map_revolutions),
            "order_columns": self.columns,
            "speed_send_columns": self.sent_columns,
            "tooth_spacing": {n: s.spacing_report for n, s in self.speeds.items() if s is not None},
            "frames_saved": self.frames_saved,
            "saved": str(self.save_path) if self.save_path else None,
            "tracking": self.tracking.to_table() if hasattr(self.tracking, "to_table") else None,
            "prediction": self._prediction_summary(),
            "warnings": self.warnings,
        }
