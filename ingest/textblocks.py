"""Vector ASC, PEAK TRC and python-can CSV logs parsed in vectorised blocks (issue 29): the
driver. It reads a file's blocks, finds their lines, hands each block to the fast way and every
other line to the reference, keeps the counts, the audit and the warnings, and cuts the chunks.

A file of :data:`COMPILED_MIN_BYTES` or more goes the fast way by the compiled scanners of
:mod:`ingest.textscan` (the same rules, one pass over each block's bytes, 1 MB blocks read into
one reused buffer, the scanner's arrays reused); a smaller one by the numpy parsers of
:mod:`ingest.textfields`, so that reading it never loads numba. The formats' rules, both ways and
python-can's handling of the other lines, are :mod:`ingest.textforms`; their names are importable
from here too.

As :mod:`ingest.canblocks` does for candump: the file is read in blocks of whole lines, each an
``uint8`` array, split into tokens (space-separated; commas for CSV) and every field of a frame
converted with numpy over the whole block. A line goes this fast way only when its shape is the
plain data frame of its format, checked byte by byte (printable ASCII, token counts and lengths,
digits, a timestamp of at most 18 significant digits); every other line -- the header, comments,
status and statistics lines, error and remote frames, CAN FD, malformed lines, tabs -- is handed
one by one to the reference: the line audit of :mod:`ingest.canlogs` and python-can's own parsing
of the line (its reader's methods, its header parser on the header lines), so both ways give the
same frame, the same error and the same warning, in file order.

The fast way holds for a line whatever came before it, as python-can's readers keep no state
between data lines but the header's (ASC: the number base; TRC: the version, columns and start
time): files whose header is not in the first block, an ASC file in decimal, a TRC header that
python-can does not read, or a column layout not planned here are read the reference way whole
(:data:`ingest.canlogs.VECTORISED_TEXT` False).
"""

from __future__ import annotations

import io
import os
from collections.abc import Callable, Iterator
from typing import NamedTuple

import numpy as np
import pandas as pd

from .canblocks import (
    PAD,
    Parsed,
    _block_part,
    _blocks,
    _line_bounds,
    block_bytes,
    bytes_objects,
)
from .errors import MalformedLineError
from .frames import truncated_message

# the numpy parsers and the formats, importable from here as before the split (issue 29)
from .textfields import (
    _CR,
    _NL,
    MAX_STAMP,
    Fast,
    GroupTokens,
    Tokens,
    base64_bytes,
    channel_objects,
    char_at,
    decimals,
    fast_lines,
    hex_int,
    hex_pairs,
    literal,
    printable,
    small_int,
)
from .textforms import TRC_ROLES, AscForm, CsvForm, TrcForm, _scanner

HEADER_LINES = 512  # lines of the first block searched for the end of the header
# files of at least this many bytes are parsed by the compiled scanner (:mod:`ingest.textscan`,
# numba); smaller ones by the numpy parsers (:mod:`ingest.textfields`), which do not load numba
# (its 0.5 s start)
COMPILED_MIN_BYTES = 4 << 20
# bytes per block of the compiled scanner: with its arrays (about twice the text) a block stays
# in the processor's cache (2 MB blocks measured 5-15 % slower)
COMPILED_BLOCK_BYTES = 1 << 20


class Fallback(Exception):
    """The file is read the reference way whole (raised before any frame is handed out)."""


def text_blocks(stream, form_class, reader_class, kind: Callable[[str], str | None], front):
    """The frames tables of an ASC, TRC or CSV log in chunks (see the module docstring); the
    warnings go to ``stream._read_warnings`` as :func:`ingest.canlogs._text_chunks` put them.
    Raises :class:`Fallback` before the first chunk when the file is not for the fast way."""
    reader = reader_class(io.StringIO(""))
    form = form_class(reader)
    run = _Run(stream, form, kind)
    run.whole_file = True
    size = block_bytes(stream.chunk_frames)
    if run.compiled:
        blocks = _reused_blocks(stream.path, min(size, COMPILED_BLOCK_BYTES))
    else:
        blocks = _blocks(stream.path, True, size)
    first = next(blocks, None)
    if first is None:
        raise Fallback
    parts = run.first_block(*first)  # may raise Fallback
    return _chunks(run, parts, blocks, front)


def _chunks(run, parts, blocks, front) -> Iterator[pd.DataFrame]:
    yield from run.chunker(parts)
    for raw, at_end in blocks:
        if run.stopped:
            break
        yield from run.chunker(run.block(raw, at_end))
    yield from run.chunker(None)
    run.finish(front)


class _Lines(NamedTuple):
    """A block's bytes (``buf``, the first ``size`` of them the block's) and its lines: where
    each starts, ends (before its line end) and where the next starts."""

    buf: np.ndarray
    size: int
    starts: np.ndarray
    ends: np.ndarray
    nexts: np.ndarray


class _Run:
    """The state of one file's reading: line and byte counts, the audit, the messages."""

    def __init__(self, stream, form, kind) -> None:
        self.stream = stream
        self.form = form
        self.kind = kind
        self.line_number = 0  # lines before the current block
        self.position = 0  # byte offset of the current block
        self.malformed: list[tuple[int, str]] = []
        self.damage: list[str] = []
        self.cut: tuple[int, int] | None = None
        self.stopped = False
        self.names: dict[bytes, str] = {}
        self.slow_names: dict[str, str] = {}
        self.pending: list[Parsed] = []
        self.gaps: list[tuple[int, float]] = []  # (frames before, time) of non-frame messages
        self.held = 0
        self.frames_out = 0  # frames handed out in chunks
        self.compiled = _file_size(stream.path) >= COMPILED_MIN_BYTES
        self.whole: _Whole | None = None  # the frames of a file read whole
        # the text logs' runs (``position``: the bytes read): a file read whole goes into _Whole
        self.whole_file = False
        form.scratch = {}

    # --- lines
    def _split(self, raw: bytes, at_end: bool, parse: bool) -> tuple[_Lines, Fast | None]:
        """The block's lines (and, ``parse`` and compiled, their fast values: the scanner finds
        the lines as it parses them)."""
        size = len(raw)
        compiled = parse and self.compiled
        # the numpy parsers read fixed-width windows: zero bytes after the block
        buf = np.frombuffer(raw if compiled else bytes(raw) + bytes(PAD), np.uint8)
        # a lone carriage return ends a line too (text mode); without one, lines end at \n
        fast = None
        if compiled:
            # lines end at line feeds, unless a lone carriage return ends some (then, read
            # again, at those too): as many lines as line feeds, and one
            lone_cr = False
            fast = self.form.compiled_rows(buf, False, int(np.count_nonzero(buf == _NL)) + 1)
            if fast.lone:
                lone_cr = True
                capacity = int(np.count_nonzero(buf == _NL) + np.count_nonzero(buf == _CR)) + 1
                fast = self.form.compiled_rows(buf, True, capacity)
            starts, ends, nexts = fast.starts, fast.ends, fast.nexts
        elif self.compiled:  # the lines only (the first block: its header is read first)
            starts, ends, nexts, lone_cr = _compiled_lines(buf[:size])
        else:
            text = bytes(raw)
            lone_cr = text.count(b"\r") != text.count(b"\r\n")
            starts, ends, nexts = _line_bounds(buf[:size], lone_cr)
        self.lone_cr = lone_cr
        if at_end and len(starts):
            tail = str(raw[starts[-1] :], "utf-8", "surrogateescape")
            if tail and not tail.endswith(("\n", "\r")):  # blank or not: cut short
                self.cut = (self.line_number + len(starts), self.position + int(starts[-1]))
                starts, ends, nexts = starts[:-1], ends[:-1], nexts[:-1]
                if fast is not None:
                    fast = fast.head(len(starts))
        return _Lines(buf, size, starts, ends, nexts), fast

    def first_block(self, raw: bytes, at_end: bool) -> list:
        lines, _ = self._split(raw, at_end, False)
        buf, size, starts, nexts = lines.buf, lines.size, lines.starts, lines.nexts
        head = zip(starts[:HEADER_LINES].tolist(), nexts[:HEADER_LINES].tolist(), strict=True)
        texts = [str(raw[a:b], "utf-8", "surrogateescape") for a, b in head]
        # the header: python-can's header parser reads the audited lines up to its end
        probe = self.form.probe(self.kind)
        passed = [i for i, text in enumerate(texts) if probe(text) is None]
        end = self.form.header_end([texts[i] for i in passed])
        if end is None:
            raise Fallback
        last = passed[end]
        audited = self.form.audit_head(self, texts[: last + 1])
        try:
            head = self.form.header(audited)
        except Exception as exc:  # the reference reports it
            raise Fallback from exc
        if not self.form.fast_ok():
            raise Fallback
        self.compiled = self.compiled and self.form.compiled_ok()
        head = [(last, m) for _, m in head]
        fast = None
        if self.compiled and len(starts):
            fast = self.form.compiled_rows(buf[:size], self.lone_cr, len(starts) + 1)
            fast = fast.head(len(starts))
        return self._parse(raw, lines, last + 1, head, fast)

    def block(self, raw: bytes, at_end: bool) -> list:
        lines, fast = self._split(raw, at_end, True)
        return self._parse(raw, lines, 0, [], fast)

    def _audit(self, text: str, i: int) -> str | None:
        """The line audit of one line: None (passes) or the reason (counted; strict: error)."""
        reason = self.kind(text)
        if reason is None:
            return None
        number = self.line_number + i + 1
        if self.stream.strict:
            raise MalformedLineError(
                f"{self.stream.path}, line {number}: {reason}: {text.strip()[:80]!r}"
            )
        self.malformed.append((number, reason))
        return reason

    def _parse(self, raw, lines: _Lines, skip: int, head: list, fast: Fast | None) -> list:
        """The block's lines on the fast way (``fast``: by the compiled scanner, or None: the
        numpy parsers), every other line from ``skip`` on by the audit and the reference
        (``head``: the header's messages)."""
        starts, nexts = lines.starts, lines.nexts
        n = len(starts)
        if fast is None and n:
            self.form.lone_cr = self.lone_cr
            fast = fast_lines(self.form, lines.buf, lines.size, starts, lines.ends)
        elif fast is None:
            fast = Fast(0)
        fast.ok[:skip] = False
        messages = list(head)
        stop = n
        for i in np.flatnonzero(~fast.ok[skip:]).tolist():
            i += skip
            text = str(raw[starts[i] : nexts[i]], "utf-8", "surrogateescape")
            if self._audit(text, i) is not None:
                continue
            try:
                message = self.form.line(text)
            except MalformedLineError:
                raise
            except (ValueError, IndexError, KeyError) as exc:
                self._stop(exc, i, starts, fast, messages)
                stop = i
                break
            if message is not None:
                messages.append((i, message))
        fast.ok[stop:] = False
        self.line_number += n
        self.position += lines.size
        return [(fast, messages)]

    def _stop(self, exc, i, starts, fast, messages) -> None:
        """python-can stops at a line it cannot parse: the records before it are kept."""
        last = _last_time(fast, messages, i, self.stream.last_time)
        where = f"line {self.line_number + i + 1}, byte {self.position + int(starts[i])} ({exc})"
        text = truncated_message(self.stream.path, where, last).replace(
            "truncated or damaged", "stopped reading: unreadable line"
        )
        if self.stream.strict:
            raise MalformedLineError(text) from exc
        self.damage.append(text)
        self.stopped = True

    # --- frames
    def _part(self, fast: Fast, messages: list) -> Parsed | None:
        stream = self.stream
        extra = {}
        gap_rows = []
        messages = [(i, m) for i, m in messages if m is not None]
        for i, msg in messages:
            t = float(msg.timestamp)
            if msg.is_error_frame:
                stream.error_times.append(t)
                gap_rows.append((i, t))
                continue
            if msg.is_remote_frame:
                stream.remote += 1
                gap_rows.append((i, t))
                continue
            channel = "" if msg.channel is None else str(msg.channel)
            values = (t, msg.arbitration_id, msg.is_extended_id, msg.dlc, bytes(msg.data))
            extra[i] = (*values, channel)
        ok = fast.ok
        if gap_rows:
            rows = ok.copy()
            rows[list(extra)] = True
            before = np.cumsum(rows) - rows  # frames of the part before each line
            for i, t in gap_rows:
                self.gaps.append((self.held + int(before[i]), t))
        last = _last_time(fast, messages, len(ok), None)
        if last is not None:
            stream.last_time = last
        if not ok.any() and not extra:
            return None
        if self.whole is not None and not extra and ok.all():
            self.whole.add_fast(fast, self.form.names, self.position)
            return None  # in place already
        reused = getattr(fast, "scratch", False)
        return _block_part(fast.values(), extra, self.form.names, self.slow_names, reused)

    def chunker(self, parts) -> Iterator[pd.DataFrame]:
        """Chunks as :class:`ingest.frames.FrameBatch` cut them: full, and at the first message
        (a frame, or an error or remote frame) whose time differs from the last frame's."""
        limit = self.stream.chunk_frames or 0
        if not limit and self.whole_file:
            yield from self._whole_file(parts)
            return
        if parts is not None:
            for fast, messages in parts:
                part = self._part(fast, messages)
                if part is not None:
                    self.pending.append(part)
                    self.held += len(part)
            if not limit or self.held <= limit:
                return
        if not self.pending:
            return
        joined = Parsed.join(self.pending)
        self.pending = [joined]
        while limit:
            stop = self._chunk_end(joined.t, limit)
            if stop is None:
                break
            yield joined.take(stop).table()
            self.held -= stop
            self.gaps = [(j - stop, t) for j, t in self.gaps if j >= stop]
        if parts is None and len(joined):
            self.pending = []
            yield joined.table()

    def _whole_file(self, parts) -> Iterator[pd.DataFrame]:
        """The file read whole (no chunks): the blocks' frames written into arrays for the whole
        file (:class:`_Whole`), no join; the table at the end."""
        if self.whole is None:
            self.whole = _Whole(_file_size(self.stream.path))
        if parts is not None:
            for fast, messages in parts:
                part = self._part(fast, messages)
                if part is not None:
                    self.whole.add(part, self.position)
            return
        if self.whole.n:
            yield self.whole.parsed().table()

    def _chunk_end(self, t: np.ndarray, limit: int) -> int | None:
        if len(t) < limit:
            return None
        at = t[limit - 1]
        change = np.flatnonzero(t[limit:] != at)
        stop = limit + int(change[0]) if len(change) else None
        for j, gap_t in self.gaps:  # a non-frame message before frame j
            if j >= limit and gap_t != at and (stop is None or j < stop):
                stop = j
                break
        return stop

    def finish(self, front) -> None:
        stream = self.stream
        warnings = (front() if front else []) + self._report() + self.damage
        if self.cut is not None and not self.stopped:
            line, byte = self.cut
            warnings.append(
                truncated_message(stream.path, f"line {line}, byte {byte}", stream.last_time)
            )
        stream._read_warnings += warnings + stream.error_remote_warnings(warnings)

    def _report(self) -> list[str]:
        from .frames import first_values

        if not self.malformed:
            return []
        numbers = [n for n, _ in self.malformed]
        return [
            f"{self.stream.path}: {len(numbers)} malformed lines skipped, first at line "
            f"{first_values(numbers)} ({self.malformed[0][1]})"
        ]


def _compiled_lines(buf: np.ndarray):
    """(starts, ends, nexts, lone_cr) of a block's lines by the compiled scanner, as
    :func:`ingest.canblocks._line_bounds` finds them."""
    scan = _scanner()
    lone_cr = False
    capacity = int(np.count_nonzero(buf == _NL)) + 1
    bounds = np.empty((3, capacity), np.int64)
    n, lone = scan.lines(buf, False, bounds)
    if lone:
        lone_cr = True
        capacity += int(np.count_nonzero(buf == _CR))
        bounds = np.empty((3, capacity), np.int64)
        n, _ = scan.lines(buf, True, bounds)
    return bounds[0, :n], bounds[1, :n], bounds[2, :n], lone_cr


def warm_scanners() -> None:
    """Compile (or load from numba's cache) the scanners of :mod:`ingest.textscan` for the
    argument types the reading gives them (``torsion.workflow.warm``)."""
    scan = _scanner()
    raw = b"1.5,0x1,0,0,0,1,AA==\n"
    buf = np.frombuffer(raw, np.uint8)
    _compiled_lines(buf)
    roles = np.array([1, 2, 6, 7, 0, 0], np.int64)
    for kernel, extra in (
        (scan.asc_lines, ()),
        (scan.csv_lines, ()),
        (scan.trc_lines, (roles, 0.0)),
    ):
        Fast.scanned(kernel, buf, False, 2, extra)


_WHOLE_DTYPES = {
    "time_s": np.float64,
    "arbitration_id": np.int64,
    "is_extended": bool,
    "dlc": np.int64,
    "data": object,
    "channel": object,
    "lengths": np.int64,
}


class _Whole:
    """The frames of a file read whole, block after block, in arrays sized for the file (by the
    frames per byte so far; grown when short): the columns of :class:`ingest.canblocks.Parsed`
    with no part of each block to join (fresh memory costs its page faults)."""

    def __init__(self, file_size: int) -> None:
        self.file_size = file_size
        self.n = 0
        self.columns: dict[str, np.ndarray] | None = None
        self.names: dict[int, str] = {}

    def _room(self, k: int, position: int) -> slice:
        """The rows for ``k`` more frames (``position``: bytes read so far)."""
        need = self.n + k
        size = 0 if self.columns is None else len(self.columns["time_s"])
        if need > size:
            rate = need / max(position, 1)  # frames per byte so far
            guess = min(int(1.03 * rate * self.file_size), 16 * need, self.file_size // 8)
            size = max(need, guess + 1024, int(1.5 * size))
            old = self.columns
            self.columns = {f: np.empty(size, d) for f, d in _WHOLE_DTYPES.items()}
            if old is not None:
                for f, column in old.items():
                    self.columns[f][: self.n] = column[: self.n]
        rows = slice(self.n, need)
        self.n = need
        return rows

    def add_fast(self, fast: Fast, names: dict, position: int) -> None:
        """A block whose every line is a frame of the fast way."""
        rows = self._room(len(fast.ok), position)
        c = self.columns
        c["time_s"][rows], c["arbitration_id"][rows] = fast.t, fast.ident
        c["is_extended"][rows], c["dlc"][rows], c["lengths"][rows] = (
            fast.extended,
            fast.dlc,
            fast.count,
        )
        c["data"][rows] = bytes_objects(fast.data, fast.count)
        c["channel"][rows] = fast.channel
        self.names.update({id(name): name for name in names.values()})

    def add(self, part: Parsed, position: int) -> None:
        rows = self._room(len(part), position)
        for f in _WHOLE_DTYPES:
            self.columns[f][rows] = part.columns[f]
        self.names.update(part.names)

    def parsed(self) -> Parsed:
        return Parsed({f: column[: self.n] for f, column in self.columns.items()}, self.names)


def _reused_blocks(path, size: int) -> Iterator[tuple[memoryview, bool]]:
    """:func:`ingest.canblocks._blocks` (plain: a lone carriage return ends a line too) read
    into one buffer, reused: each block a view of it, valid until the next is asked for (fresh
    memory for every block costs its page faults, a third of the compiled scan)."""
    buf = bytearray(size)
    have = 0  # the bytes after the last block's end, moved to the front
    with open(path, "rb") as handle:
        while True:
            if len(buf) - have < size:  # a line longer than a block: room for one more read
                buf = buf[:have] + bytearray(size + len(buf))
            got = handle.readinto(memoryview(buf)[have : have + size])
            if not got:
                if have:
                    yield memoryview(bytes(buf[:have])), True
                return
            total = have + got
            end = buf.rfind(b"\n", 0, total)
            # a lone \r ends a line too, but not one that may be the \r of a \r\n to come
            end_cr = buf.rfind(b"\r", 0, total - 1)
            if end_cr > end and buf[end_cr + 1] != _NL:
                end = end_cr
            if end < 0:
                have = total
                continue
            yield memoryview(buf)[: end + 1], False
            have = total - (end + 1)
            buf[:have] = buf[end + 1 : total]


def _file_size(path) -> int:
    try:
        return os.path.getsize(path)
    except OSError:
        return 0


def _last_time(fast: Fast, messages: list, before: int, default):
    """Time of the last message (a fast frame or a reference message) on a line before
    ``before``."""
    rows = np.flatnonzero(fast.ok[:before])
    best_line, best = (-1, default) if len(rows) == 0 else (int(rows[-1]), float(fast.t[rows[-1]]))
    for i, msg in messages:
        if i < before and i > best_line:
            best_line, best = i, float(msg.timestamp)
    return best


__all__ = [
    "MAX_STAMP",
    "TRC_ROLES",
    "AscForm",
    "CsvForm",
    "Fallback",
    "Fast",
    "GroupTokens",
    "Tokens",
    "TrcForm",
    "base64_bytes",
    "channel_objects",
    "char_at",
    "decimals",
    "fast_lines",
    "hex_int",
    "hex_pairs",
    "literal",
    "printable",
    "small_int",
    "text_blocks",
    "warm_scanners",
]
