"""Generated CAN text logs (ASC, TRC 1.0 / 2.1, python-can CSV) written by python-can's own writers,
with the messages written kept as the independent truth of what a reader must return."""

from __future__ import annotations

import contextlib
from pathlib import Path

import numpy as np


def messages(count: int, seed: int = 0, remote: bool = True, errors: bool = True, fd: bool = False):
    """``count`` python-can messages of a mixed bus: standard and extended identifiers, DLC 0-8,
    two channels, time steps of 0-3 ms (repeated timestamps included), a few remote and error
    frames and (``fd``) CAN FD frames."""
    import can

    rng = np.random.default_rng(seed)
    t = 1_700_000_000.0 + np.cumsum(rng.choice([0.0, 0.0005, 0.001, 0.0031], count))
    out = []
    for i in range(count):
        kind = rng.random()
        extended = bool(rng.random() < 0.7)
        ident = int(rng.integers(0, 0x1FFFFFFF if extended else 0x7FF))
        channel = int(rng.integers(0, 2))
        stamp = round(float(t[i]), 6)
        if errors and kind < 0.003:
            out.append(can.Message(timestamp=stamp, is_error_frame=True, channel=channel))
            continue
        if remote and kind < 0.006:
            dlc = int(rng.integers(0, 9))
            out.append(
                can.Message(
                    timestamp=stamp,
                    arbitration_id=ident,
                    is_extended_id=extended,
                    is_remote_frame=True,
                    dlc=dlc,
                    channel=channel,
                )
            )
            continue
        if fd and kind < 0.01:
            data = bytes(rng.integers(0, 256, 12, dtype=np.uint8))
            out.append(
                can.Message(
                    timestamp=stamp,
                    arbitration_id=ident,
                    is_extended_id=extended,
                    is_fd=True,
                    data=data,
                    channel=channel,
                )
            )
            continue
        data = bytes(rng.integers(0, 256, int(rng.integers(0, 9)), dtype=np.uint8))
        out.append(
            can.Message(
                timestamp=stamp,
                arbitration_id=ident,
                is_extended_id=extended,
                data=data,
                channel=channel,
            )
        )
    return out


def write(path: Path, msgs, trc_version: str = "2.1") -> Path:
    """``msgs`` into ``path`` by python-can's writer for its suffix (TRC: version 1.0 or 2.1)."""
    import can
    from can.io.trc import TRCFileVersion

    suffix = path.suffix.lower()
    if suffix == ".asc":
        writer = can.ASCWriter(str(path))
    elif suffix == ".csv":
        writer = can.CSVWriter(str(path))
    elif suffix == ".trc":
        writer = can.TRCWriter(str(path))
        writer.file_version = TRCFileVersion.V1_0 if trc_version == "1.0" else TRCFileVersion.V2_1
        # the writer writes neither remote nor error frames (it says so for each)
        msgs = [m for m in msgs if not (m.is_remote_frame or m.is_error_frame)]
    else:
        raise ValueError(path)
    with writer:
        for msg in msgs:
            writer.on_message_received(msg)
    return path


def expected(msgs, suffix: str, trc_version: str = "2.1"):
    """The frames a reader must return for ``msgs`` written as ``suffix``: (time, id, extended,
    dlc, data, channel) of the data frames, times as written (ASC and TRC 1.0: relative to the
    first message; TRC 1.0 in whole milliseconds), and the numbers of error and remote frames."""
    first = msgs[0].timestamp
    frames, errors, remote = [], 0, 0
    for m in msgs:
        if m.is_error_frame:
            if suffix == ".trc":
                continue  # the TRC writer writes no error frames
            errors += 1
            continue
        if m.is_remote_frame:
            if suffix != ".trc":
                remote += 1
            continue
        relative = suffix == ".asc" or (suffix == ".trc" and trc_version == "1.0")
        t = m.timestamp - first if relative else m.timestamp
        if suffix == ".csv":
            channel = ""
        elif suffix == ".asc":
            channel = str(m.channel)
        else:
            channel = "1" if trc_version == "1.0" else str(m.channel + 1)
        frames.append((t, m.arbitration_id, m.is_extended_id, len(m.data), bytes(m.data), channel))
    return frames, errors, remote


@contextlib.contextmanager
def switched(*settings):
    """Module attributes set for a block and restored after it: ``(module, name, value)``."""
    saved = [(module, name, getattr(module, name)) for module, name, _ in settings]
    try:
        for module, name, value in settings:
            setattr(module, name, value)
        yield
    finally:
        for module, name, value in saved:
            setattr(module, name, value)


def read_one_way(path, errors: tuple, *settings, catch_all: bool = True, **kwargs):
    """(tables, warnings, metadata, error text) of a CAN log read by ``CanFrameStream`` with
    the reader switches ``settings`` (see :func:`switched`); an error of ``errors`` gives its
    text, any other (python-can's own, the same every way) ``Type: text`` when ``catch_all``."""
    from torsion.ingest import canlogs

    with switched(*settings):
        stream = canlogs.CanFrameStream(path, **kwargs)
        try:
            tables = list(stream)
        except errors as exc:
            return None, None, None, str(exc)
        except Exception as exc:
            if not catch_all:
                raise
            return None, None, None, f"{type(exc).__name__}: {exc}"
        return tables, stream.warnings, stream.metadata, None
