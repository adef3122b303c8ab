"""Sources of the live stream: a python-can interface, a replay of a log, an edge source.

- :class:`CanSource`: any python-can interface (``--can INTERFACE:CHANNEL``: socketcan, pcan,
  vector, virtual …); a :class:`can.Notifier` hands each frame to :class:`FrameListener`,
  which batches them onto the queue.
- :class:`ReplaySource`: any log the workbench reads (``--replay LOG --rate 1|10|max``). Its
  CAN frames go through :class:`can.MessageSync` (paced by their timestamps) onto a ``virtual``
  bus and are received there by the same :class:`FrameListener` as a real bus: the live code
  path. Its pickup pulses, speed channels and edge timestamps are put on the queue in timed
  chunks (``chunk_s`` of data each), paced by the session's clock.
- :class:`EdgeSource`: the interface of an edge-timestamp source (a counter DAQ card): its
  channels with their sensor metadata, and chunks of edge times. :class:`ReplayEdgeSource`, the
  edge channels of a log, is its tested implementation.

python-can is imported when a source starts (``import can`` costs about 0.5 s).
"""

from __future__ import annotations

import itertools
import threading
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from .stream import EdgesItem, EndItem, FramesItem, LiveQueue, PulsesItem

RATES = {"1": 1.0, "10": 10.0, "max": None}
BATCH_FRAMES = 32  # frames per queue item from a bus (16 ms at 2000 frames/s)
BATCH_S = 0.02  # or this long after the batch's first frame, whichever comes first
STALL_S = 30.0  # a replay's receiving side without progress this long has stopped
IN_FLIGHT = 4096  # at max rate, frames sent on the virtual bus and not yet received
LEAD_S = 2.0  # at max rate, a replay's chunks and its frames run at most this far apart


def parse_rate(text: str) -> float | None:
    """``--rate``: 1 (real time), 10 (ten times) or max (as fast as processed): the factor, or
    None for max."""
    key = str(text).strip().lower()
    if key not in RATES:
        raise ValueError(f"--rate {text!r}: expected 1, 10 or max")
    return RATES[key]


class FrameListener:
    """A python-can listener that batches received frames into :class:`FramesItem` s.

    ``original``: for a replay, the frames table sent, in sending order: the virtual bus keeps
    the order, so the k-th frame received is the k-th sent, and its recorded time and channel
    (which a bus sets to its own) are restored from the table; identifier, flags and data are the
    received ones, checked against the table (a mismatch is counted in ``mismatched``).
    """

    def __init__(self, source: str, out: LiveQueue, clock, block: bool, original=None):
        self.source, self.out, self.clock, self.block = source, out, clock, block
        self._rows: list[tuple] = []
        self._first_s = 0.0
        self._received = 0
        self.mismatched = 0
        self._original = original
        if original is not None:
            self._time = original["time_s"].to_numpy(dtype=float)
            self._ident = original["arbitration_id"].to_numpy(dtype=np.int64)
            self._channel = (
                original["channel"].astype(str).to_numpy()
                if "channel" in original
                else np.full(len(original), "", dtype=object)
            )
        self._lock = threading.Lock()
        self.stop_event: threading.Event | None = None
        self.delivered_s = -np.inf  # newest frame time put on the stream

    # python-can's Listener protocol (duck-typed: can.Listener needs `import can` at import)
    def on_message_received(self, msg) -> None:
        if msg.is_error_frame or msg.is_remote_frame:
            return
        now = self.clock.now()
        with self._lock:
            k = self._received
            self._received += 1
            if self._original is not None and k < len(self._time):
                t, channel = float(self._time[k]), str(self._channel[k])
                if int(self._ident[k]) != msg.arbitration_id:
                    self.mismatched += 1
            else:
                t, channel = float(msg.timestamp), str(msg.channel or "")
            if not self._rows:
                self._first_s = now
            self._rows.append(
                (t, msg.arbitration_id, msg.is_extended_id, msg.dlc, bytes(msg.data), channel)
            )
            full = len(self._rows) >= BATCH_FRAMES or now - self._first_s >= BATCH_S
        if full:
            self.flush()

    __call__ = on_message_received  # what can.Notifier calls

    def flush(self) -> None:
        from torsion.ingest.frames import frames_table

        with self._lock:
            rows, self._rows = self._rows, []
        if rows:
            table = frames_table(*zip(*rows, strict=True))
            self.out.put(
                FramesItem(self.source, table, self.clock.now()), self.block, self.stop_event
            )
            # once on the stream (a replay's chunks keep pace with what is there)
            self.delivered_s = max(self.delivered_s, max(r[0] for r in rows))

    @property
    def received(self) -> int:
        return self._received

    def start_timer(self, stop: threading.Event) -> None:
        """Flush a batch older than ``BATCH_S`` even when no further frame comes (a quiet bus
        must not hold its last frames back)."""

        def tick() -> None:
            while not stop.wait(BATCH_S):
                with self._lock:
                    old = bool(self._rows) and self.clock.now() - self._first_s >= BATCH_S
                if old:
                    self.flush()

        threading.Thread(target=tick, name="live-frame-flush", daemon=True).start()

    def on_error(self, exc: Exception) -> None:  # python-can Listener protocol
        raise exc

    def stop(self) -> None:
        self.flush()


class CanSource:
    """Frames from a python-can interface, ``INTERFACE:CHANNEL`` (e.g. ``socketcan:can0``,
    ``virtual:test``); extra bus options (bitrate …) as keywords."""

    kind = "can"

    def __init__(self, spec: str, **bus_options):
        if ":" not in spec:
            raise ValueError(f"--can {spec!r}: expected INTERFACE:CHANNEL, e.g. socketcan:can0")
        self.interface, self.channel = spec.split(":", 1)
        self.name = f"can:{spec}"
        self.bus_options = bus_options
        self._bus = self._notifier = self._listener = None

    def sensors(self) -> tuple[dict, dict]:
        return {}, {}

    def metadata(self) -> dict:
        return {"source": self.name}

    def start(self, out: LiveQueue, clock, stop: threading.Event) -> None:
        import can

        self._bus = can.Bus(interface=self.interface, channel=self.channel, **self.bus_options)
        self._listener = FrameListener(self.name, out, clock, block=False)
        self._listener.stop_event = stop
        self._listener.start_timer(stop)
        self._notifier = can.Notifier(self._bus, [self._listener], timeout=0.05)
        self._out, self._clock = out, clock

    def stop(self) -> None:
        if self._notifier is not None:
            self._notifier.stop()
            self._listener.stop()
            self._bus.shutdown()
            self._out.put(EndItem(self.name, self._clock.now()))
            self._notifier = None

    def join(self, timeout: float | None = None) -> None:
        """A bus has no end of its own: it runs until stopped."""


class EdgeSource:
    """An edge-timestamp source (a counter DAQ card): subclasses give :meth:`channels` (name →
    sensor metadata with ``teeth``) and :meth:`chunks`, the edge times [s] in time order as
    ``(name, times)`` pieces, each ending at :meth:`chunk_end_s` of its index."""

    def channels(self) -> dict[str, dict]:
        raise NotImplementedError

    def chunks(self) -> Iterator[tuple[int, str, np.ndarray]]:
        """``(chunk index, channel, edge times)``; chunk ``k`` holds the edges before
        ``start_s + (k + 1) chunk_s``."""
        raise NotImplementedError


class ReplayEdgeSource(EdgeSource):
    """The edge channels of a :class:`~torsion.ingest.types.TestLog`, in chunks of ``chunk_s``
    of data (a counter card's readout period), ``repeat`` times back to back."""

    def __init__(self, log, chunk_s: float, start_s: float, duration_s: float, repeat: int = 1):
        self.log, self.chunk_s, self.start_s = log, chunk_s, start_s
        self.duration_s, self.repeat = duration_s, repeat

    def channels(self) -> dict[str, dict]:
        return {name: dict(e.meta) for name, e in self.log.edges.items()}

    def chunks(self):
        per = int(np.ceil(self.duration_s / self.chunk_s))
        for r in range(self.repeat):
            offset = r * self.duration_s
            for k in range(per):
                lo = self.start_s + k * self.chunk_s
                hi = lo + self.chunk_s
                for name, edge in self.log.edges.items():
                    t = edge.edge_times_s
                    piece = t[np.searchsorted(t, lo) : np.searchsorted(t, hi)]
                    yield r * per + k, name, piece + offset


class ReplaySource:
    """A log replayed at ``rate`` (1, 10, or None = max) — see the module doc.

    ``repeat`` replays it that many times back to back (times shifted by its duration each time;
    the benchmark's long replay). ``clock`` paces the chunks; at max rate nothing waits and a
    full queue makes the replay wait (``block``), so no item is lost.
    """

    kind = "replay"

    def __init__(
        self, path, rate: float | None = None, chunk_s: float = 0.1, repeat: int = 1, log=None
    ):
        from torsion.ingest.readers import read

        self.path = Path(path)
        self.name = f"replay:{self.path.name}"
        self.rate, self.chunk_s, self.repeat = rate, float(chunk_s), int(repeat)
        self.log = log if log is not None else read(self.path)
        spans = [(c.start_s, c.start_s + c.duration_s) for c in self.log.channels.values()]
        spans += [
            (e.edge_times_s[0], e.edge_times_s[-1])
            for e in self.log.edges.values()
            if len(e.edge_times_s)
        ]
        frames = self.log.can_frames
        if frames is not None and len(frames):
            spans.append((float(frames["time_s"].min()), float(frames["time_s"].max())))
        if not spans:
            raise ValueError(f"{self.path}: no CAN frames, channels or edges to replay")
        self.start_s = min(a for a, _ in spans)
        self.duration_s = max(b for _, b in spans) - self.start_s
        self.edge_source = ReplayEdgeSource(
            self.log, self.chunk_s, self.start_s, self.duration_s, self.repeat
        )
        self._threads: list[threading.Thread] = []
        self._bus_pair = None
        self._samples_next_s = self.start_s  # data time of the next chunk the replay puts
        self._frames_waiting = False  # the frames wait for the chunks (max rate)
        self._frames_sent = 0  # frames sent on the virtual bus so far
        self._pace = threading.Condition()  # notified when the chunks move on
        # set when the frames' thread has sent its last frame (or has none): until then the
        # chunks keep pace with it, also before it has started running
        self._frames_done = threading.Event()
        self.errors: list[str] = []

    def sensors(self) -> tuple[dict, dict]:
        """(sampled channels: name → (unit, rate, start, meta), edge channels: name → meta),
        what the saved test log declares."""
        channels = {
            n: (c.unit, c.rate_hz, c.start_s, dict(c.meta)) for n, c in self.log.channels.items()
        }
        return channels, self.edge_source.channels()

    def metadata(self) -> dict:
        return {**self.log.metadata, "source": self.name, "replayed_from": str(self.path)}

    def _due(self, clock, started: float, t: float) -> float:
        """The clock time at which data time ``t`` is due (max rate: now)."""
        if self.rate is None:
            return clock.now()
        return started + (t - self.start_s) / self.rate

    def start(self, out: LiveQueue, clock, stop: threading.Event) -> None:
        started = clock.now()
        self._expected = 1  # end items: one per thread
        self._threads = [
            threading.Thread(
                target=self._guard,
                args=(self._samples, out, clock, stop, started),
                name="live-replay-samples",
                daemon=True,
            )
        ]
        frames = self.log.can_frames
        self._frames_done.clear()
        if frames is None or not len(frames):
            self._frames_done.set()
        else:
            self._threads.append(
                threading.Thread(
                    target=self._guard,
                    args=(self._frames, out, clock, stop, started),
                    name="live-replay-can",
                    daemon=True,
                )
            )
        for thread in self._threads:
            thread.start()

    def _guard(self, work, out, clock, stop, started) -> None:
        try:
            work(out, clock, stop, started)
        except Exception as exc:  # said in the summary; the session ends the source
            self.errors.append(f"{self.name}: {type(exc).__name__}: {exc}")
        finally:
            out.put(EndItem(f"{self.name}:{work.__name__.strip('_')}", clock.now()))

    def _samples(self, out: LiveQueue, clock, stop: threading.Event, started: float) -> None:
        try:
            self._put_samples(out, clock, stop, started)
        finally:
            self._chunks_reach(np.inf)  # the frames need not wait for chunks any more

    def _chunks_reach(self, time_s: float) -> None:
        with self._pace:
            self._samples_next_s = time_s
            self._pace.notify_all()

    def _put_samples(self, out: LiveQueue, clock, stop: threading.Event, started: float) -> None:
        block = self.rate is None
        per = int(np.ceil(self.duration_s / self.chunk_s))
        edge_chunks = self.edge_source.chunks()
        pending = next(edge_chunks, None)
        for r, k in itertools.product(range(self.repeat), range(per)):
            if stop.is_set():
                return
            index = r * per + k
            lo = self.start_s + k * self.chunk_s
            hi = lo + self.chunk_s
            offset = r * self.duration_s
            due = self._due(clock, started, hi + offset)
            clock.sleep_until(due, stop)
            if block:
                self._keep_pace(hi + offset, stop)
            for name, c in self.log.channels.items():
                i0 = max(0, int(np.ceil((lo - c.start_s) * c.rate_hz - 1e-9)))
                i1 = min(len(c.data), int(np.ceil((hi - c.start_s) * c.rate_hz - 1e-9)))
                if i1 <= i0:
                    continue
                item = PulsesItem(
                    self.name,
                    name,
                    c.unit,
                    c.start_s + offset + i0 / c.rate_hz,
                    c.rate_hz,
                    c.data[i0:i1],
                    due,
                )
                out.put(item, block, stop)
            while pending is not None and pending[0] == index:
                _, name, times = pending
                if len(times):
                    out.put(EdgesItem(self.name, name, times, due), block, stop)
                pending = next(edge_chunks, None)

    def _keep_pace(self, until_s: float, stop: threading.Event) -> None:
        """At max rate, the chunks wait for the frames (a virtual bus is slower than slicing
        arrays) to stay within LEAD_S of data: the run detector needs both over one span.
        The frames wait for the chunks in turn (:meth:`_frames_keep_pace`); while they do, the
        chunks go on, so neither waits for the other at once."""
        import time

        self._chunks_reach(until_s)
        while not self._frames_done.is_set() and not stop.is_set():
            listener = getattr(self, "listener", None)
            if listener is not None and listener.delivered_s >= until_s - LEAD_S:
                return
            # the frames wait for the chunks, and every frame sent has been received (only a
            # partial batch is held back): the chunks go on, or each would wait for the other
            waiting = self._frames_waiting and listener is not None
            if waiting and listener.received >= self._frames_sent:
                return
            time.sleep(0.001)

    def _frames_keep_pace(self, time_s: float, stop: threading.Event) -> None:
        """At max rate, the frames wait for the chunks to stay within LEAD_S of data. Without
        it, the frames ran ahead as far as the stream's queue let them (512 items of 32
        frames: 108 s of the sample log's 151 frames/s), and the run detector held, decoded
        and searched their signals every second: the resident size grew with that lead, to
        about 1.6 times its 2-minute value over the first 5 minutes of a long replay."""
        if time_s <= self._samples_next_s + LEAD_S:
            return
        with self._pace:
            self._frames_waiting = True
            try:
                while time_s > self._samples_next_s + LEAD_S and not stop.is_set():
                    self._pace.wait(0.05)
            finally:
                self._frames_waiting = False

    def _frames(self, out: LiveQueue, clock, stop: threading.Event, started: float) -> None:
        try:
            self._send_frames(out, clock, stop, started)
        finally:
            self._frames_done.set()

    def _send_frames(self, out: LiveQueue, clock, stop: threading.Event, started: float) -> None:
        import can

        frames = self.log.can_frames.sort_values("time_s", kind="stable")
        if self.repeat > 1:
            import pandas as pd

            copies = []
            for r in range(self.repeat):
                copy = frames.copy()
                copy["time_s"] = copy["time_s"] + r * self.duration_s
                copies.append(copy)
            frames = pd.concat(copies, ignore_index=True)
        channel = f"torsion-live-{id(self)}"
        tx = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
        rx = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
        listener = FrameListener(self.name, out, clock, block=self.rate is None, original=frames)
        listener.stop_event = stop
        self.listener = listener
        notifier = can.Notifier(rx, [listener], timeout=0.05)
        try:
            scale = 1.0 if self.rate is None else 1.0 / self.rate
            messages = (
                can.Message(
                    timestamp=(t - self.start_s) * scale,
                    arbitration_id=int(i),
                    is_extended_id=bool(x),
                    dlc=int(d),
                    data=bytes(b),
                )
                for t, i, x, d, b in zip(
                    frames["time_s"].to_numpy(float),
                    frames["arbitration_id"].to_numpy(np.int64),
                    frames["is_extended"].to_numpy(bool),
                    frames["dlc"].to_numpy(np.int64),
                    frames["data"],
                    strict=True,
                )
            )
            if self.rate is not None:
                # the first message's timestamp is when the replay started: MessageSync paces
                # the others by their timestamps' differences (wall time, as a bus would)
                clock.sleep_until(started, stop)
                messages = can.MessageSync(messages, timestamps=True, skip=3600.0)
            import time

            for sent, message in enumerate(messages):
                if stop.is_set():
                    break
                # at max rate the bus's queue is unbounded: keep at most IN_FLIGHT frames in it
                # (memory stays flat however long the replay)
                while (
                    self.rate is None
                    and sent % 256 == 0
                    and sent - listener.received > IN_FLIGHT
                    and not stop.is_set()
                ):
                    time.sleep(0.005)
                if self.rate is None:
                    self._frames_keep_pace(message.timestamp + self.start_s, stop)
                tx.send(message)
                self._frames_sent = sent + 1
            # wait until the receiving side has every frame sent (at max rate it waits for room
            # on the stream as the session catches up), then flush its last batch; a receiver
            # stalled for STALL_S, or a stop, leaves frames unreceived: counted as dropped
            import time

            seen, since = -1, time.monotonic()
            while listener.received < len(frames) and not stop.is_set():
                if listener.received != seen:
                    seen, since = listener.received, time.monotonic()
                elif time.monotonic() - since > STALL_S:
                    break
                time.sleep(0.002)
        finally:
            notifier.stop()
            listener.stop()
            tx.shutdown()
            rx.shutdown()
        lost = len(frames) - listener.received
        if lost > 0:
            out.count_dropped(self.name, 0, lost)
            self.errors.append(f"{self.name}: {lost} frames sent were not received before the end")
        if listener.mismatched:
            self.errors.append(
                f"{self.name}: {listener.mismatched} frames came back with another identifier"
            )

    def join(self, timeout: float | None = None) -> None:
        for thread in self._threads:
            thread.join(timeout)

    def stop(self) -> None:
        """Threads end at their next chunk once the session's stop event is set."""

    def end_names(self) -> list[str]:
        names = [f"{self.name}:samples"]
        if self.log.can_frames is not None and len(self.log.can_frames):
            names.append(f"{self.name}:frames")
        return names
