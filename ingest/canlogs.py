"""CAN bus logs → :class:`ingest.types.TestLog` with a frames table.

python-can's readers are the reference for ASC, BLF, TRC and python-can CSV files; they are lenient
(environment notes), so the workbench is strict around them:

- text formats are read through a line audit that passes only well-formed lines to python-can and
  counts the others with their line numbers (an error under ``strict``), so a bad hex ID no longer
  stops reading with a bare ``ValueError``. ASC, TRC and CSV are parsed in blocks
  (:mod:`ingest.textblocks`): their plain data frame lines by a compiled scanner (files of 4 MB or
  more, :mod:`ingest.textscan`; 10-25x python-can's ``LogReader``, ``benchmarks/canlogs.py``) or
  numpy, every other line through the
  audit and python-can's own handling of the line, in file order; :func:`_text_chunks` (python-can
  iterating the audit) is the reference they are tested against, and reads the files the blocks
  decline (an ASC file in decimal, a header beyond the first block);
- a BLF file's object structure is walked first: a truncated file (header ``file_size`` larger than
  the file, or a last object cut short) is read up to the cut and reported with the byte offset and
  the last good timestamp; a corrupted compressed block is an error naming the block and its offset.

candump logs (``-L`` ``(t) can0 ID#DATA`` and the plain ``(t) can0 18FEF100 [8] 00 11 …`` seen
in real truck logs) are parsed here, in vectorised blocks over byte buffers
(:mod:`ingest.canblocks`; 12-19x python-can's ``LogReader`` on generated 23-70 MB ``-L`` logs,
``benchmarks/canlogs.py``), the line loop :func:`_candump_frames` the reference for the lines
the blocks leave to it.
Every reader reports non-monotonic timestamps, duplicate frames and a DLC that disagrees with the
data (:func:`check_frames`).
"""

from __future__ import annotations

import os
import re
import struct
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any, NamedTuple

import pandas as pd

from .errors import CorruptFileError, MalformedLineError
from .frames import (
    FrameBatch,
    FrameChecker,
    check_frames,
    first_values,
    frames_bytes,
    frames_table,
    truncated_message,
)
from .types import TestLog

__all__ = [
    "CanFrameStream",
    "check_frames",
    "frames_table",
    "read_asc",
    "read_blf",
    "read_can_csv",
    "read_candump",
    "read_trc",
    "truncated_message",
]

# ----------------------------------------------------------------------------------------------
# Line audit for python-can's text readers


class LineAudit:
    """An iterable of a text file's lines that holds back malformed ones.

    ``kind(line)`` returns ``None`` for a well-formed line, or a short reason. Malformed lines are
    counted with their line numbers; under ``strict`` the first raises :class:`MalformedLineError`.
    python-can's readers iterate this object in place of the open file.
    """

    def __init__(self, path: Path, kind: Callable[[str], str | None], strict: bool = False):
        self.path = path
        self.kind = kind
        self.strict = strict
        self.malformed: list[tuple[int, str]] = []
        self.line_number = 0
        self.offset = 0  # byte offset of the current line
        self.cut: tuple[int, int] | None = None  # (line, byte) of a last line cut short
        self._file = open(path, encoding="utf-8", errors="surrogateescape", newline="")

    def _lines(self) -> Iterator[str]:
        """Lines; a last line without its line end is a record cut short: held back."""
        position = 0
        for line in self._file:
            self.offset = position
            position += len(line.encode("utf-8", "surrogateescape"))
            if not line.endswith(("\n", "\r")):  # blank or not: cut short
                self.cut = (self.line_number + 1, self.offset)
                return
            yield line

    def __iter__(self) -> Iterator[str]:
        for line in self._lines():
            self.line_number += 1
            reason = self.kind(line)
            if reason is None:
                yield line
                continue
            if self.strict:
                raise MalformedLineError(
                    f"{self.path}, line {self.line_number}: {reason}: {line.strip()[:80]!r}"
                )
            self.malformed.append((self.line_number, reason))

    def __next__(self) -> str:  # python-can's CSV reader calls next() for the header line
        line = self._file.readline()
        self.line_number += 1
        if not line:
            raise StopIteration
        return line

    def truncation(self, last_time: float | None) -> list[str]:
        if self.cut is None:
            return []
        line, byte = self.cut
        return [truncated_message(self.path, f"line {line}, byte {byte}", last_time)]

    def close(self) -> None:
        self._file.close()

    def report(self) -> list[str]:
        if not self.malformed:
            return []
        numbers = [n for n, _ in self.malformed]
        return [
            f"{self.path}: {len(numbers)} malformed lines skipped, first at line "
            f"{first_values(numbers)} ({self.malformed[0][1]})"
        ]


_HEX = re.compile(r"^[0-9A-Fa-f]+$")
_ASC_HEADER = re.compile(
    r"^(date\s|base\s|(no\s+)?internal\s+events\s+logged|//|begin\s+triggerblock"
    r"|end\s+triggerblock)",
    re.IGNORECASE,
)
_ASC_TIMED = re.compile(r"^(\d+\.\d+)\s+(.*)$")
_ASC_CLASSIC = re.compile(r"^(\d+)\s+(\S+)\s+(Rx|Tx)\s+(.*)$", re.IGNORECASE)
_ASC_FD = re.compile(r"^CANFD\s+(\d+)\s+(Rx|Tx)\s+(\S+)\s+(.*)$", re.IGNORECASE)


class AscAudit:
    """Classifies the lines of a Vector ASC file and counts what the workbench does not use."""

    def __init__(self) -> None:
        self.error_frames: list[float] = []
        self.status_lines: list[tuple[float, str]] = []
        self.statistics = 0
        self.j1939tp = 0
        self.other_events = 0

    def __call__(self, line: str) -> str | None:
        text = line.strip()
        if not text or _ASC_HEADER.match(text):
            return None
        timed = _ASC_TIMED.match(text)
        if not timed:
            return "neither a header line nor a timestamped event"
        t, rest = float(timed.group(1)), timed.group(2)
        if rest.startswith("Start of measurement"):
            return None
        if rest.startswith("CAN ") and "Status:" in rest:
            self.status_lines.append((t, rest.split("Status:", 1)[1].strip()))
            return None
        fields = rest.split()
        if len(fields) >= 2 and fields[1].startswith("Statistic:"):
            self.statistics += 1
            return None
        if len(fields) >= 2 and fields[0].isdigit() and fields[1].lower() == "errorframe":
            self.error_frames.append(t)
            return None
        if len(fields) >= 2 and fields[1] == "J1939TP":
            self.j1939tp += 1  # Vector's own reassembly; the workbench reassembles from TP.DT
            return None
        fd = _ASC_FD.match(rest)
        if fd:
            if fd.group(3).lower() == "errorframe":
                self.error_frames.append(t)
                return None
            if not _HEX.match(fd.group(3).rstrip("xX")):
                return f"CAN FD identifier {fd.group(3)!r} is not hexadecimal"
            return None
        classic = _ASC_CLASSIC.match(rest)
        if classic:
            ident, body = classic.group(2), classic.group(4).split()
            if not _HEX.match(ident.rstrip("xX")):
                return f"identifier {ident!r} is not hexadecimal"
            if not body:
                return "frame without type (d or r)"
            if body[0].lower() == "r":
                return None
            if body[0].lower() != "d" or len(body) < 2 or not body[1].isdigit():
                return "expected 'd <DLC> <bytes>' after the direction"
            dlc = int(body[1])
            data = body[2 : 2 + min(dlc, 8)]
            if not all(len(b) == 2 and _HEX.match(b) for b in data):
                return "data bytes are not two-digit hexadecimal"
            return None
        if fields and fields[0].isdigit():
            self.other_events += 1  # other bus events (markers, triggers …)
            return None
        return "unrecognised event"

    def report(self, source: str) -> list[str]:
        warnings = []
        if self.error_frames:
            warnings.append(
                f"{source}: {len(self.error_frames)} error frames, at "
                f"{first_values(self.error_frames, '{:.6f} s')}"
            )
        if self.status_lines:
            t, text = self.status_lines[0]
            warnings.append(
                f"{source}: {len(self.status_lines)} controller status lines, first at "
                f"{t:.6f} s: {text}"
            )
        if self.j1939tp:
            warnings.append(
                f"{source}: {self.j1939tp} J1939TP lines (the logger's own reassembly) ignored; "
                "transport-protocol messages are reassembled from TP.CM/TP.DT frames"
            )
        return warnings


_CANDUMP_L = re.compile(
    r"^\s*\(\d+(\.\d+)?\)\s+\S+\s+[0-9A-Fa-f]{1,8}#(#[0-9A-Fa-f])?([0-9A-Fa-f]{2})*(R\d?)?"
    r"(\s+[RTrt])?\s*$"
)
_CANDUMP_PLAIN = re.compile(
    r"^\s*\((\d+(?:\.\d+)?)\)\s+(\S+)\s+([0-9A-Fa-f]{1,8})\s+\[(\d{1,2})\]\s*((?:[0-9A-Fa-f]{2}\s*)*)$"
)
_CSV_ROW = re.compile(
    r"^-?\d+(\.\d*)?(e-?\d+)?,(0x)?[0-9A-Fa-f]+,[01],[01],[01],\d+,[A-Za-z0-9+/=]*$"
)


def _candump_l_kind(line: str) -> str | None:
    if not line.strip() or _CANDUMP_L.match(line):
        return None
    return "expected '(time) interface ID#data'"


def _csv_kind_factory() -> Callable[[str], str | None]:
    state = {"header": True}

    def kind(line: str) -> str | None:
        if state["header"]:
            state["header"] = False
            return None
        if _CSV_ROW.match(line.strip()):
            return None
        return "expected 'timestamp,arbitration_id,extended,remote,error,dlc,data'"

    return kind


def _trc_kind_factory() -> Callable[[str], str | None]:
    return _trc_kind


def _trc_kind(line: str) -> str | None:
    text = line.strip()
    if not text or text.startswith(";"):
        return None
    fields = text.split()
    # every TRC version starts a record with the message number (1.x: "1)")
    if fields[0].rstrip(")").isdigit() and len(fields) >= 4:
        return None
    return "expected a message number and its fields"


# ----------------------------------------------------------------------------------------------
# Readers: every CAN log format yields its frames in chunks (a stream); the whole-file readers
# join the chunks, so both give the same frames and the same warnings.

DEFAULT_CHUNK_FRAMES = 250_000  # frames per chunk when streaming (about 40 MB of frames table)


class CanFrameStream:
    """A CAN log's frames in chunks of about ``chunk_frames`` frames (None: one chunk).

    Iterate it once for the checked, time-sorted frame tables; afterwards ``warnings`` holds
    everything met while reading (as for the whole-file reader), ``frames`` the number of frames,
    ``metadata`` what the format carries, ``largest_chunk_bytes`` the in-memory size of the
    largest chunk's frames table.
    """

    def __init__(
        self, path: str | os.PathLike, strict: bool = False, chunk_frames: int | None = None
    ) -> None:
        self.path = Path(path)
        self.source = str(path)
        self.strict = strict
        self.chunk_frames = chunk_frames
        self.warnings: list[str] = []
        self.metadata: dict[str, Any] = {}
        self.frames = 0
        self.chunks = 0
        self.largest_chunk_bytes = 0
        self.last_time: float | None = None  # of the last record read, for damage messages
        self.error_times: list[float] = []
        self.remote = 0
        self._checker = FrameChecker(self.source)

    def _chunks(self) -> Iterator[pd.DataFrame]:
        return _format_chunks(self)

    def __iter__(self) -> Iterator[pd.DataFrame]:
        read_warnings: list[str] = []
        self._read_warnings = read_warnings
        for raw in self._chunks():
            if len(raw) == 0:
                continue
            frames = self._checker.check(raw)
            del raw
            self.frames += len(frames)
            self.chunks += 1
            size = frames_bytes(frames, self._checker.lengths, self._checker.names)
            self.largest_chunk_bytes = max(self.largest_chunk_bytes, size)
            handed = [frames]
            del frames
            yield handed.pop()  # no reference kept here: the consumer may free the chunk
        self.warnings = read_warnings + self._checker.warnings()

    # --- used by the format generators
    def add_message(self, msg: Any, batch: FrameBatch) -> None:
        """One python-can message into ``batch`` (take a due batch's table before)."""
        t = float(msg.timestamp)
        self.last_time = t
        if msg.is_error_frame:
            self.error_times.append(t)
            return
        if msg.is_remote_frame:
            self.remote += 1
            return
        batch.times.append(t)
        batch.ids.append(msg.arbitration_id)
        batch.extended.append(msg.is_extended_id)
        batch.dlcs.append(msg.dlc)
        batch.datas.append(bytes(msg.data))
        batch.channels.append("" if msg.channel is None else msg.channel)

    def error_remote_warnings(self, warnings: list[str]) -> list[str]:
        out = []
        if self.error_times and not any("error frames" in w for w in warnings):
            out.append(
                f"{self.source}: {len(self.error_times)} error frames, at "
                f"{first_values(self.error_times, '{:.6f} s')}"
            )
        if self.remote:
            out.append(f"{self.source}: {self.remote} remote frames (no data) left out")
        return out


def _format_chunks(stream: CanFrameStream) -> Iterator[pd.DataFrame]:
    suffix = stream.path.suffix.lower()
    if suffix == ".log":
        return _candump_chunks(stream)
    if suffix == ".blf":
        return _blf_chunks(stream)
    if suffix == ".asc":
        return _asc_chunks(stream)
    if suffix == ".trc":
        import can

        return _vectorised(stream, "trc", can.TRCReader, _trc_kind_factory)
    if suffix == ".csv":
        import can

        return _vectorised(stream, "csv", can.CSVReader, _csv_kind_factory)
    raise ValueError(f"{stream.path}: not a CAN frame log (.log, .blf, .asc, .trc, .csv)")


def _log_of(stream: CanFrameStream) -> TestLog:
    """The whole-file :class:`TestLog` of a stream (its chunks joined)."""
    tables = list(stream)
    if len(tables) == 1:
        frames = tables[0]
    elif tables:
        frames = pd.concat(tables, ignore_index=True)
    else:
        frames = frames_table([], [], [], [], [], [])
    return TestLog(
        source=stream.source,
        can_frames=frames,
        metadata=dict(stream.metadata),
        warnings=list(stream.warnings),
    )


def _text_chunks(
    stream: CanFrameStream, reader_class, kind, front: Callable[[], list[str]] | None = None
) -> Iterator[pd.DataFrame]:
    path, strict = stream.path, stream.strict
    audit = LineAudit(path, kind, strict)
    batch = FrameBatch(stream.chunk_frames)
    damage: list[str] = []
    try:
        reader = reader_class(audit)
        try:
            for message in reader:
                if batch.due(float(message.timestamp)):
                    yield batch.table()
                stream.add_message(message, batch)
        except MalformedLineError:
            raise
        except (ValueError, IndexError, KeyError) as exc:
            # python-can stops at a line it cannot parse: keep the records before it
            text = truncated_message(
                path, f"line {audit.line_number}, byte {audit.offset} ({exc})", stream.last_time
            ).replace("truncated or damaged", "stopped reading: unreadable line")
            if strict:
                raise MalformedLineError(text) from exc
            damage.append(text)
    finally:
        audit.close()
    if batch.times:
        yield batch.table()
    warnings = (front() if front else []) + audit.report() + damage
    warnings += audit.truncation(stream.last_time)
    stream._read_warnings += warnings + stream.error_remote_warnings(warnings)


def _asc_chunks(stream: CanFrameStream) -> Iterator[pd.DataFrame]:
    import can

    return _vectorised(stream, "asc", can.ASCReader, AscAudit)


# ASC, TRC and CSV logs parsed in vectorised blocks (:mod:`ingest.textblocks`); False: python-can's
# readers through the line audit (:func:`_text_chunks`), the reference the blocks are tested
# against (frame for frame) and the way for files the blocks do not take
VECTORISED_TEXT = True


def _vectorised(stream: CanFrameStream, form: str, reader_class, make_kind):
    """The chunks of a text log: the vectorised blocks, or the reference way whole."""

    def setup():
        kind = make_kind()
        front = (lambda: kind.report(stream.source)) if isinstance(kind, AscAudit) else None
        return kind, front

    if VECTORISED_TEXT:
        from . import textblocks

        forms = {"asc": textblocks.AscForm, "trc": textblocks.TrcForm, "csv": textblocks.CsvForm}
        kind, front = setup()
        try:
            return textblocks.text_blocks(stream, forms[form], reader_class, kind, front)
        except textblocks.Fallback:
            stream.error_times.clear()
            stream.remote = 0
            stream.last_time = None
    kind, front = setup()
    return _text_chunks(stream, reader_class, kind, front=front)


def read_asc(path: str | os.PathLike, strict: bool = False) -> TestLog:
    """A Vector ASC log; timestamps relative to the start of the measurement."""
    return _log_of(CanFrameStream(path, strict))


def read_trc(path: str | os.PathLike, strict: bool = False) -> TestLog:
    """A PEAK TRC trace (versions 1.0 … 2.1, as python-can reads them)."""
    return _log_of(CanFrameStream(path, strict))


def read_can_csv(path: str | os.PathLike, strict: bool = False) -> TestLog:
    """python-can's CSV frame log (``timestamp,arbitration_id,extended,remote,error,dlc,data``)."""
    return _log_of(CanFrameStream(path, strict))


def read_candump(path: str | os.PathLike, strict: bool = False) -> TestLog:
    """A candump log: ``-L`` format (``(t) can0 ID#DATA``) or plain ``(t) can0 ID [n] bytes``."""
    return _log_of(CanFrameStream(path, strict))


def _candump_chunks(stream: CanFrameStream) -> Iterator[pd.DataFrame]:
    with open(stream.path, encoding="utf-8", errors="replace") as handle:
        for line in handle:
            if line.strip():
                break
        else:
            line = ""
    form = _CandumpL(stream) if "#" in line else _CandumpPlain(stream)
    if not VECTORISED_CANDUMP:
        return _candump_frames(stream, form)
    from .canblocks import candump_blocks

    return candump_blocks(stream, form, plain=not form.binary)


# candump logs parsed in vectorised blocks (:mod:`ingest.canblocks`); False: the line loop
# :func:`_candump_frames`, the reference the blocks are tested against (frame for frame)
VECTORISED_CANDUMP = True


_CANDUMP_L_FRAME = re.compile(
    rb"^\s*\((\d+(?:\.\d+)?)\)\s+(\S+)\s+([0-9A-Fa-f]{1,8})#(#[0-9A-Fa-f])?([0-9A-Fa-f]*)"
    rb"(R\d?)?(?:\s+[RTrt])?\s*$"
)
_CAN_ERR_FLAG = 0x20000000


class _Malformed(NamedTuple):
    """A line that is no frame: why, and whether a strict error quotes the line."""

    reason: str
    quote: bool


class _CandumpL:
    """candump ``-L`` (``(t) can0 ID#DATA``), one line parsed from bytes (no python-can objects;
    measured 0.75-1.1x python-can's reader: the speed comes from :mod:`ingest.canblocks`, which
    hands this parser only the lines off its fast way). Error frames (``CAN_ERR_FLAG`` in the
    ID) and remote frames (``ID#R``) are counted and left out."""

    binary = True

    def __init__(self, stream: CanFrameStream) -> None:
        self.error_times = stream.error_times
        self.remote = 0
        self.names: dict[bytes, str] = {}
        self.match = _CANDUMP_L_FRAME.match

    def parse(self, line: bytes):
        found = self.match(line)
        if found is None:
            return _Malformed("expected '(time) interface ID#data'", True)
        stamp, channel, ident, _fd, data, rtr = found.groups()
        can_id = int(ident, 16)
        t = float(stamp)
        if len(ident) == 8 and can_id & _CAN_ERR_FLAG:
            self.error_times.append(t)
            return None
        if rtr is not None:
            self.remote += 1
            return None
        if len(data) % 2:
            return _Malformed("odd number of data digits", False)
        payload = bytes.fromhex(data.decode("ascii"))
        name = self.names.get(channel)
        if name is None:
            name = self.names[channel] = channel.decode("utf-8", "replace")
        return t, can_id & 0x1FFFFFFF, len(ident) > 3, len(payload), payload, name

    def warnings(self, path: Path, malformed: list[tuple[int, str]]) -> list[str]:
        out: list[str] = []
        if malformed:
            numbers = [n for n, _ in malformed]
            out.append(
                f"{path}: {len(numbers)} malformed lines skipped, first at line "
                f"{first_values(numbers)} ({malformed[0][1]})"
            )
        if self.error_times:
            out.append(
                f"{path}: {len(self.error_times)} error frames, at "
                f"{first_values(self.error_times, '{:.6f} s')}"
            )
        if self.remote:
            out.append(f"{path}: {self.remote} remote frames (no data) left out")
        return out


class _CandumpPlain:
    """Plain candump (``(t) can0 ID [DLC] bytes``)."""

    binary = False

    def __init__(self, stream: CanFrameStream) -> None:
        self.match = _CANDUMP_PLAIN.match

    def parse(self, line: str):
        found = self.match(line)
        if found is None:
            return _Malformed("expected '(time) interface ID [DLC] bytes'", True)
        stamp, channel, ident, dlc, data = found.groups()
        return float(stamp), int(ident, 16), len(ident) > 3, int(dlc), bytes.fromhex(data), channel

    def warnings(self, path: Path, malformed: list[tuple[int, str]]) -> list[str]:
        if not malformed:
            return []
        numbers = [n for n, _ in malformed]
        first = first_values(numbers)
        return [f"{path}: {len(numbers)} malformed lines skipped, first at line {first}"]


def _candump_frames(stream: CanFrameStream, form) -> Iterator[pd.DataFrame]:
    """The one candump chunk loop, for either form (:class:`_CandumpL`, :class:`_CandumpPlain`):
    line by line, the last record cut short noted (file, line, byte), malformed lines counted
    (or, under ``strict``, the error), frames batched into chunks."""
    path, strict = stream.path, stream.strict
    batch = FrameBatch(stream.chunk_frames)
    malformed: list[tuple[int, str]] = []
    cut = None
    position = 0
    last = None
    binary = form.binary
    ends = (b"\n", b"\r") if binary else ("\n", "\r")
    parse = form.parse
    text_mode = {} if binary else {"encoding": "utf-8", "errors": "replace", "newline": ""}
    with open(path, "rb" if binary else "r", **text_mode) as handle:
        for number, line in enumerate(handle, start=1):
            size = len(line) if binary else len(line.encode("utf-8", "replace"))
            offset, position = position, position + size
            if not line.endswith(ends):  # blank or not
                cut = f"line {number}, byte {offset}"  # the last record, cut short
                break
            if not line.strip():
                continue
            frame = parse(line)
            if frame is None:
                continue
            if type(frame) is _Malformed:
                if strict:
                    text = line.decode("utf-8", "replace") if binary else line
                    quoted = f": {text.strip()[:80]!r}" if frame.quote else ""
                    raise MalformedLineError(f"{path}, line {number}: {frame.reason}{quoted}")
                malformed.append((number, frame.reason))
                continue
            t, can_id, extended, dlc, payload, channel = frame
            if batch.due(t):
                yield batch.table()
            last = t
            batch.times.append(t)
            batch.ids.append(can_id)
            batch.extended.append(extended)
            batch.dlcs.append(dlc)
            batch.datas.append(payload)
            batch.channels.append(channel)
    if batch.times:
        yield batch.table()
    warnings = form.warnings(path, malformed)
    if cut is not None:
        warnings.append(truncated_message(path, cut, last))
    stream._read_warnings += warnings


# ----------------------------------------------------------------------------------------------
# BLF

_BLF_HEADER = struct.Struct("<4sLBBBBBBBBQQLL8H8H")
_BLF_OBJECT = struct.Struct("<4sHHLL")
_BLF_CONTAINER = 10  # LOG_CONTAINER object type


def _blf_structure(path: Path) -> dict[str, Any]:
    """Walk a BLF file's top-level objects without decompressing them."""
    size = path.stat().st_size
    info: dict[str, Any] = {"containers": [], "truncated_at": None, "file_size": size}
    with open(path, "rb") as handle:
        head = handle.read(_BLF_HEADER.size)
        if len(head) < _BLF_HEADER.size or head[:4] != b"LOGG":
            raise CorruptFileError(
                f"{path}: not a BLF file (expected the signature 'LOGG' at byte 0, found "
                f"{head[:4]!r})"
            )
        header = _BLF_HEADER.unpack(head)
        info["header_size"], info["header_file_size"] = header[1], header[10]
        info["object_count"] = header[12]
        offset = header[1]
        while offset < size:
            handle.seek(offset)
            raw = handle.read(_BLF_OBJECT.size)
            if len(raw) < _BLF_OBJECT.size:
                info["truncated_at"] = offset
                break
            signature, _, _, obj_size, obj_type = _BLF_OBJECT.unpack(raw)
            if signature != b"LOBJ":
                raise CorruptFileError(
                    f"{path}, byte {offset}: expected an object signature 'LOBJ', found "
                    f"{signature!r} (object {len(info['containers']) + 1})"
                )
            if offset + obj_size > size:
                info["truncated_at"] = offset
                info["containers"].append((offset, obj_size, obj_type))
                break
            info["containers"].append((offset, obj_size, obj_type))
            offset += obj_size + obj_size % 4
    return info


def read_blf(path: str | os.PathLike, strict: bool = False) -> TestLog:
    """A Vector BLF log, with truncation and corruption reported (python-can is silent)."""
    return _log_of(CanFrameStream(path, strict))


def _blf_chunks(stream: CanFrameStream) -> Iterator[pd.DataFrame]:
    path = stream.path
    info = _blf_structure(path)
    if VECTORISED_BLF:
        from .blfbulk import Declined, blf_bulk_chunks

        try:
            return blf_bulk_chunks(stream, info)
        except Declined:
            pass
    return _blf_python_can(stream, info)


# BLF CAN messages read in bulk (:mod:`ingest.blfbulk`); False: python-can's BLFReader
# (:func:`_blf_python_can`), the reference the bulk way is tested against
VECTORISED_BLF = True


def _blf_python_can(stream: CanFrameStream, info: dict[str, Any]) -> Iterator[pd.DataFrame]:
    import zlib

    import can

    path = stream.path
    batch = FrameBatch(stream.chunk_frames)
    messages = 0
    reader = can.BLFReader(str(path))
    try:
        for msg in reader:
            messages += 1
            if batch.due(float(msg.timestamp)):
                yield batch.table()
            stream.add_message(msg, batch)
    except (zlib.error, can.io.blf.BLFParseError, struct.error) as exc:
        position = reader.file.tell() if not reader.file.closed else info["file_size"]
        index, offset = _container_at(info["containers"], position)
        cut = info["truncated_at"]
        if cut is None or offset < cut:  # a cut-off last container is a truncation, not damage
            last = f"; last good timestamp {stream.last_time:.6f} s" if messages else ""
            raise CorruptFileError(
                f"{path}: compressed block {index} (log container at byte {offset}) is "
                f"corrupted: {exc}{last}"
            ) from exc
    finally:
        reader.stop()
    if batch.times:
        yield batch.table()
    warnings: list[str] = []
    declared = info["header_file_size"]
    if info["truncated_at"] is not None or (declared and declared > info["file_size"]):
        cut = info["truncated_at"] if info["truncated_at"] is not None else info["file_size"]
        last = f"{stream.last_time:.6f} s" if messages else "none"
        text = (
            f"{path}: truncated at byte {cut} of {info['file_size']} (header says "
            f"{declared} bytes, {info['object_count']} objects); read {messages} frames up "
            f"to the cut, last good timestamp {last}"
        )
        if stream.strict:
            raise CorruptFileError(text)
        warnings.append(text)
    stream._read_warnings += warnings + stream.error_remote_warnings(warnings)
    if messages - len(stream.error_times) - stream.remote > 0:
        stream.metadata["start_time_unix_s"] = float(reader.start_timestamp)


def _container_at(containers: list[tuple[int, int, int]], position: int) -> tuple[int, int]:
    """1-based number and byte offset of the container that ends at or before ``position``."""
    best = (0, 0)
    for number, (offset, _, _) in enumerate(containers, start=1):
        if offset < position:
            best = (number, offset)
    return best
