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
import time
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
        # one flush at a time (the notifier's, the timer's, the replay's): batches reach the
        # stream in the order received
        self._flush_lock = threading.Lock()
        self.delivered = 0  # frames put on the stream
        self.stop_event: threading.Event | None = None
        self.pacing: Pacing | None = None  # a replay at max rate: told where the frames stand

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

        with self._flush_lock:
            with self._lock:
                rows, self._rows = self._rows, []
            if not rows:
                return
            table = frames_table(*zip(*rows, strict=True))
            self.out.put(
                FramesItem(self.source, table, self.clock.now()), self.block, self.stop_event
            )
            self.delivered += len(rows)
            if self.pacing is not None and self._original is not None:
                # once on the stream: the frames stand at the first one not yet there
                done = self.delivered >= len(self._time)
                self.pacing.reach("frames", np.inf if done else float(self._time[self.delivered]))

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


class Pacing:
    """A replay's two sides at max rate, its CAN frames and its chunks (pickup pulses, speeds,
    edges), kept within ``lead_s`` of data of each other on the stream, by construction.

    Each side says where it stands, :meth:`reach`: the time of its first datum not yet on the
    stream (the frames: the next frame not yet put; the chunks: the next chunk's start), and
    :meth:`end` once it has no more. Before it puts data up to ``time_s`` a side waits
    (:meth:`wait`) until ``time_s`` is at most ``lead_s`` past where the other side stands.

    - The bound: what a side puts is at most ``lead_s`` past the other side's position then, and
      everything of the other side before that position was on the stream already (a FIFO
      queue: taken off it first). Frames run ahead of the chunks by at most ``lead_s`` (plus one
      sample); the chunks ahead of the frames by at most ``lead_s`` plus the gap between two
      frames of the log (where the bus had none, nothing can be put).
    - No deadlock: both sides wait when a chunk ``[lo, lo + chunk_s)`` waits for frames standing
      at ``f`` (``lo + chunk_s > f + lead_s``) while the frame at ``f`` waits for the chunks
      standing at ``lo`` (``f > lo + lead_s``): then ``chunk_s > 2 lead_s``, which ``lead_s >=
      chunk_s`` rules out. The frames' position is where they stand only when every frame sent
      is on the stream: before it waits, the frames' side has the listener put its partial
      batch. An ended side (or a stop) releases the other.

    (Before, each side waited only while the other was not waiting: under load the chunks went
    on past frames that were waiting but not yet scheduled, 4.4 s of data apart on this machine
    with two busy processes beside it and 8.2 s once on a loaded CI machine.)
    """

    SIDES = ("frames", "chunks")

    def __init__(self, lead_s: float, frames_s: float, chunks_s: float):
        self.lead_s = float(lead_s)
        self._at = {"frames": float(frames_s), "chunks": float(chunks_s)}
        self._changed = threading.Condition()

    def reach(self, side: str, time_s: float) -> None:
        with self._changed:
            self._at[side] = float(time_s)
            self._changed.notify_all()

    def end(self, side: str) -> None:
        self.reach(side, np.inf)

    def allows(self, side: str, time_s: float) -> bool:
        """Whether ``side`` may put data up to ``time_s`` now."""
        other = "chunks" if side == "frames" else "frames"
        with self._changed:
            return time_s <= self._at[other] + self.lead_s

    def wait(self, side: str, time_s: float, stop: threading.Event) -> None:
        """Until ``side`` may put data up to ``time_s`` (or ``stop``)."""
        other = "chunks" if side == "frames" else "frames"
        with self._changed:
            while time_s > self._at[other] + self.lead_s and not stop.is_set():
                self._changed.wait(0.05)  # notified on every move; the timeout sees a stop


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
        # at max rate (made in start): the frames and the chunks keep pace with each other, also
        # before either thread has started running
        self.pacing: Pacing | None = None
        self.errors: list[str] = []
        # what the reader found (truncation, damage, error frames…): ingest's own warnings
        self.read_warnings: list[str] = list(self.log.warnings)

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
        has_frames = frames is not None and len(frames) > 0
        first_frame_s = float(frames["time_s"].min()) if has_frames else np.inf
        lead_s = max(LEAD_S, self.chunk_s)  # no deadlock: see Pacing
        self.pacing = Pacing(lead_s, first_frame_s, self.start_s) if self.rate is None else None
        if has_frames:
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
            if self.pacing is not None:
                self.pacing.end("chunks")  # the frames need not wait for chunks any more

    def _put_samples(self, out: LiveQueue, clock, stop: threading.Event, started: float) -> None:
        block = self.rate is None
        pacing = self.pacing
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
            if pacing is not None:
                # every chunk before this one is on the stream
                pacing.reach("chunks", lo + offset)
                pacing.wait("chunks", hi + offset, stop)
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

    def _frames(self, out: LiveQueue, clock, stop: threading.Event, started: float) -> None:
        try:
            self._send_frames(out, clock, stop, started)
        finally:
            if self.pacing is not None:
                self.pacing.end("frames")  # the chunks need not wait for frames any more

    def _send_frames(self, out: LiveQueue, clock, stop: threading.Event, started: float) -> None:
        import can

        frames = self._frames_table()
        channel = f"torsion-live-{id(self)}"
        tx = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
        rx = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True)
        listener = FrameListener(self.name, out, clock, block=self.rate is None, original=frames)
        listener.stop_event = stop
        listener.pacing = self.pacing
        self.listener = listener
        notifier = can.Notifier(rx, [listener], timeout=0.05)
        sent = 0
        try:
            messages = self._messages(frames)
            if self.rate is not None:
                # the first message's timestamp is when the replay started: MessageSync paces
                # the others by their timestamps' differences (wall time, as a bus would)
                clock.sleep_until(started, stop)
                messages = can.MessageSync(messages, timestamps=True, skip=3600.0)
            for message in messages:
                if stop.is_set():
                    break
                if self.pacing is not None:
                    self._hold_frames(listener, sent, message.timestamp + self.start_s, stop)
                tx.send(message)
                sent += 1
            self._await_received(listener, sent, stop)
        finally:
            notifier.stop()
            listener.stop()
            tx.shutdown()
            rx.shutdown()
        self._say_unreceived(out, len(frames), sent, listener.received, stop.is_set())
        if listener.mismatched:
            self.errors.append(
                f"{self.name}: {listener.mismatched} frames came back with another identifier"
            )

    def _say_unreceived(self, out, total: int, sent: int, received: int, stopped: bool) -> None:
        """What of the log's ``total`` frames did not reach the session: those not replayed
        before a stop (Ctrl-C, SIGTERM) are not losses; frames sent but not received are,
        counted in ``dropped_records``, unless the stop came while they were on the bus."""
        in_flight = sent - received
        if stopped:
            parts = [f"{total - sent} of its {total} frames not replayed"] if sent < total else []
            if in_flight > 0:
                parts.append(f"{in_flight} sent were still on the bus, not received")
            if parts:
                self.errors.append(
                    f"{self.name}: stopped before the end of the log: " + "; ".join(parts)
                )
            return
        if in_flight > 0:
            out.count_dropped(self.name, 0, in_flight)
            self.errors.append(
                f"{self.name}: {in_flight} frames sent were not received before the end"
            )

    def _frames_table(self):
        """The frames sent, in time order, the log's ``repeat`` times back to back."""
        frames = self.log.can_frames.sort_values("time_s", kind="stable")
        if self.repeat == 1:
            return frames
        import pandas as pd

        copies = []
        for r in range(self.repeat):
            copy = frames.copy()
            copy["time_s"] = copy["time_s"] + r * self.duration_s
            copies.append(copy)
        return pd.concat(copies, ignore_index=True)

    def _messages(self, frames) -> Iterator:
        """The frames as python-can messages, timestamps from the replay's start (scaled by
        the rate)."""
        import can

        scale = 1.0 if self.rate is None else 1.0 / self.rate
        for t, i, x, d, b in zip(
            frames["time_s"].to_numpy(float),
            frames["arbitration_id"].to_numpy(np.int64),
            frames["is_extended"].to_numpy(bool),
            frames["dlc"].to_numpy(np.int64),
            frames["data"],
            strict=True,
        ):
            yield can.Message(
                timestamp=(t - self.start_s) * scale,
                arbitration_id=int(i),
                is_extended_id=bool(x),
                dlc=int(d),
                data=bytes(b),
            )

    def _hold_frames(self, listener, sent: int, time_s: float, stop: threading.Event) -> None:
        """At max rate, before the frame of data time ``time_s`` (``sent`` before it) goes on
        the virtual bus: at most IN_FLIGHT frames in the bus's queue, which is unbounded (the
        memory stays flat however long the replay), and the frames within the lead of the
        chunks (:class:`Pacing`)."""
        if sent % 256 == 0:
            while sent - listener.received > IN_FLIGHT and not stop.is_set():
                time.sleep(0.005)
        if self.pacing.allows("frames", time_s):
            return
        # every frame sent on the stream first (the listener's partial batch too): then the
        # frames stand at this one, and the chunks may go on up to it (no deadlock)
        while listener.received < sent and not stop.is_set():
            time.sleep(0.0005)
        listener.flush()
        self.pacing.wait("frames", time_s, stop)

    @staticmethod
    def _await_received(listener, total: int, stop: threading.Event) -> None:
        """Until the receiving side has every frame sent (at max rate it waits for room on the
        stream as the session catches up); a receiver stalled for STALL_S, or a stop, leaves
        frames unreceived: counted as dropped."""
        seen, since = -1, time.monotonic()
        while listener.received < total and not stop.is_set():
            if listener.received != seen:
                seen, since = listener.received, time.monotonic()
            elif time.monotonic() - since > STALL_S:
                break
            time.sleep(0.002)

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
