"""Vector ASC, PEAK TRC and python-can CSV logs parsed in vectorised blocks (issue 29).

A file of :data:`COMPILED_MIN_BYTES` or more goes the fast way by the compiled scanners of
:mod:`ingest.textscan` (the same rules, one pass over each block's bytes, 1 MB blocks read into
one reused buffer, the scanner's arrays reused); a smaller one by the numpy parsers below, so
that reading it never loads numba.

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
import re
from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pandas as pd

from .canblocks import (
    MAX_DATA,
    MAX_EXACT,
    PAD,
    Parsed,
    _block_part,
    _blocks,
    _line_bounds,
    _printable,
    _window,
    block_bytes,
    bytes_objects,
)
from .errors import MalformedLineError
from .frames import truncated_message

_SPACE, _COMMA, _NL, _CR = 32, 44, 10, 13
MAX_STAMP = 24  # characters of a timestamp token on the fast way
HEADER_LINES = 512  # lines of the first block searched for the end of the header
# files of at least this many bytes are parsed by the compiled scanner (:mod:`ingest.textscan`,
# numba); smaller ones by the numpy parsers here, which do not load numba (its 0.5 s start)
COMPILED_MIN_BYTES = 4 << 20
# bytes per block of the compiled scanner: with its arrays (about twice the text) a block stays
# in the processor's cache (2 MB blocks measured 5-15 % slower)
COMPILED_BLOCK_BYTES = 1 << 20


def _scanner():
    """The compiled line parsers (numba is imported here, on first use)."""
    from . import textscan

    return textscan


class Tokens:
    """The tokens of some lines of a block split at ``sep`` (space: runs of spaces, none empty;
    comma: every comma, empty fields kept): for line i, token k starts at ``start[first[i] + k]``.
    The lines the layouts (:class:`GroupTokens`) leave."""

    def __init__(self, buf: np.ndarray, starts: np.ndarray, ends: np.ndarray, sep: int):
        self.buf = buf
        text = buf[: int(ends.max())]
        if sep == _SPACE:
            word = (text != _SPACE) & (text != _NL) & (text != _CR)
            begin = word.copy()
            begin[1:] &= ~word[:-1]
            finish = word.copy()
            finish[:-1] &= ~word[1:]
            self.start = np.flatnonzero(begin)
            self.length = np.flatnonzero(finish) + 1 - self.start
            self.first = np.searchsorted(self.start, starts)
            self.count = np.searchsorted(self.start, ends) - self.first
        else:  # fields between commas, from each line start to its end
            found = np.flatnonzero(text == sep)
            first = np.searchsorted(found, starts)
            count = np.searchsorted(found, ends) - first  # commas in the line
            commas = np.append(found, 0)  # indexable where a line has none
            fields = count + 1
            line = np.repeat(np.arange(len(starts)), fields)
            index = np.arange(len(line)) - np.repeat(np.cumsum(fields) - fields, fields)
            comma_at = np.repeat(first, fields) + index  # the comma ending the field
            begin = np.where(index == 0, starts[line], commas[np.maximum(comma_at - 1, 0)] + 1)
            last = index == np.repeat(count, fields)
            finish = np.where(last, ends[line], commas[np.minimum(comma_at, len(commas) - 1)])
            self.start = begin
            self.length = finish - begin
            self.first = np.cumsum(fields) - fields
            self.count = fields
        if len(self.start) == 0:
            self.start = self.length = np.zeros(1, np.int64)
            self.count = np.zeros(len(starts), np.int64)
            self.first = np.zeros(len(starts), np.int64)

    def _at(self, k: int) -> np.ndarray:
        return np.minimum(np.where(k < self.count, self.first + k, 0), len(self.start) - 1)

    def length_of(self, k: int, use: np.ndarray) -> np.ndarray:
        """Bytes of token ``k`` of each line (0 where not ``use`` or the line has fewer)."""
        return np.where(use & (k < self.count), self.length[self._at(k)], 0)

    def chars(self, k: int, width: int) -> np.ndarray:
        """(lines, width) bytes from the start of token ``k`` (past it: what follows)."""
        return _window(self.buf, self.start[self._at(k)], width)


WIDEST = 24  # bytes of a token read at once (a timestamp: MAX_STAMP)


class GroupTokens:
    """Lines of one layout: token k of every line at column ``cols[k]``, ``widths[k]`` bytes
    long, read from the lines' byte matrix (the interface of :class:`Tokens`)."""

    def __init__(self, lines: np.ndarray, cols: np.ndarray, widths: np.ndarray):
        self.lines = lines  # (m, line length + WIDEST): the lines and the bytes after them
        self.cols = cols.tolist()
        self.widths = widths.tolist()
        self.count = np.full(len(lines), len(self.cols), np.int64)

    def length_of(self, k: int, use: np.ndarray) -> np.ndarray:
        width = self.widths[k] if k < len(self.cols) else 0
        return np.where(use, width, 0)

    def chars(self, k: int, width: int) -> np.ndarray:
        col = self.cols[k] if k < len(self.cols) else 0
        return self.lines[:, col : col + width]


MIN_LAYOUT_LINES = 16  # lines of a layout parsed by its columns (fewer: Tokens takes them)


_NOT_TEXT = np.ones(256, bool)
_NOT_TEXT[32:127] = False
_NOT_TEXT[[_NL, _CR]] = False


def printable(buf, starts, ends, lone_cr: bool) -> np.ndarray:
    """Lines of printable ASCII only (space to ~) between start and end. Without a lone carriage
    return every \r is a line's end: only the other control bytes need looking for."""
    if lone_cr:
        return _printable(buf, starts, ends)
    ok = np.ones(len(starts), bool)
    controls = int(np.count_nonzero(buf < 32))
    line_ends = int(np.count_nonzero(buf == _NL)) + int(np.count_nonzero(buf == _CR))
    if controls == line_ends and not np.any(buf > 126):
        return ok  # no control byte but the line ends
    bad = np.flatnonzero(_NOT_TEXT[buf])
    if len(bad):
        line = np.searchsorted(starts, bad, side="right") - 1
        ok[line[bad < ends[line]]] = False
    return ok


def fast_lines(form, buf, size, starts, ends) -> Fast:
    """``form.fast_rows`` over a block's lines: lines of one length with their separators in the
    same columns (most lines of a logger's file) share one layout (:class:`GroupTokens`); the
    others are split by :class:`Tokens`."""
    n = len(starts)
    out = Fast(n)
    good = printable(buf[:size], starts, ends, form.lone_cr) & (ends > starts)
    sep = form.sep
    lengths = ends - starts
    order = np.argsort(lengths, kind="stable")
    bounds = np.flatnonzero(np.diff(lengths[order])) + 1
    rest = []
    for group in np.split(order, bounds):
        size_l = int(lengths[group[0]]) if len(group) else 0
        if size_l == 0:
            continue
        lines = _window(buf, starts[group], size_l + WIDEST)
        is_sep = lines[:, :size_l] == sep
        for match in _layouts(is_sep):
            rows = group[match]
            template = is_sep[match[0]]
            if len(match) < MIN_LAYOUT_LINES:
                rest.append(rows)
                continue
            same = np.all(is_sep[match] == template, axis=1)  # a hash may collide
            if not same.all():
                rest.append(rows[~same])
                match, rows = match[same], rows[same]
            cols, widths = _fields(template, sep)
            tokens = GroupTokens(lines if len(match) == len(group) else lines[match], cols, widths)
            out.put(rows, form.fast_rows(tokens, good[rows]))
    rest = np.sort(np.concatenate(rest)) if rest else np.zeros(0, np.int64)
    if len(rest):
        tokens = Tokens(buf, starts[rest], ends[rest], sep)
        out.put(rest, form.fast_rows(tokens, good[rest]))
    return out


def _layouts(is_sep: np.ndarray) -> list[np.ndarray]:
    """The lines (indices) of each separator layout, by a hash of their separator columns."""
    packed = np.packbits(is_sep, axis=1)
    width = -(-packed.shape[1] // 8) * 8
    words = np.zeros((len(packed), width), np.uint8)
    words[:, : packed.shape[1]] = packed
    words = words.view(np.uint64)
    key = np.zeros(len(packed), np.uint64)
    with np.errstate(over="ignore"):
        for j in range(words.shape[1]):
            key = key * np.uint64(0x9E3779B97F4A7C15) + words[:, j]
    if np.all(key == key[0]):
        return [np.arange(len(key))]
    order = np.argsort(key, kind="stable")
    bounds = np.flatnonzero(np.diff(key[order])) + 1
    return np.split(order, bounds)


def _fields(template: np.ndarray, sep: int) -> tuple[np.ndarray, np.ndarray]:
    """(start columns, widths) of the tokens of a layout (``template``: the separator columns):
    runs of non-spaces, or the fields between commas."""
    if sep == _SPACE:
        word = ~template
        edges = np.flatnonzero(np.diff(np.concatenate(([0], word.view(np.int8), [0]))))
        return edges[0::2], edges[1::2] - edges[0::2]
    at = np.flatnonzero(template)
    begin = np.concatenate(([0], at + 1))
    end = np.concatenate((at, [len(template)]))
    return begin, end - begin


def _by_length(length: np.ndarray, ok: np.ndarray, low: int, high: int):
    """(size, rows) of the lines in ``ok`` whose token is ``size`` bytes, ``low`` to ``high``."""
    ok &= (length >= low) & (length <= high)
    if not ok.any():
        return
    first = int(length[np.argmax(ok)])
    if np.all(length[ok] == first):
        yield first, np.flatnonzero(ok)
        return
    for size in np.unique(length[ok]).tolist():
        yield size, np.flatnonzero(ok & (length == size))


def decimals(tok, k: int, ok: np.ndarray, dot_required: bool) -> np.ndarray:
    """The doubles of ``D.F`` (or ``D``) tokens, ``float(token)`` exactly: the integer ``DF``
    (at most 18 digits, below 2**53) divided by ``10**len(F)``, both exact doubles and the one
    division correctly rounded. ``ok`` cleared where a token is not of that shape."""
    t = np.zeros(len(ok))
    length = tok.length_of(k, ok)
    ok &= (length >= 1) & (length <= MAX_STAMP)
    rows = np.flatnonzero(ok)
    if len(rows) == 0:
        return t
    ok[rows] = False  # set again for the rows of a valid layout
    chars = tok.chars(k, min(MAX_STAMP, int(length.max())))
    if len(rows) != len(ok):
        chars = chars[rows]
    dot = chars == ord(".")
    if not isinstance(tok, GroupTokens):  # tokens of other lengths: the dot within each
        dot &= np.arange(chars.shape[1]) < length[rows][:, None]
    dot_at = np.where(dot.any(axis=1), dot.argmax(axis=1), -1)
    key = length[rows] * 32 + dot_at + 1
    for layout in np.unique(key).tolist():
        size, at = divmod(layout, 32)
        at -= 1  # -1: no dot
        if at < 0 and dot_required:
            continue
        if at == 0 or (at > 0 and at > size - 2) or at >= size:
            continue  # \d+(\.\d+)?: a digit on either side of the dot
        cols = [j for j in range(size) if j != at]
        if len(cols) > 18:
            continue  # beyond int64: the reference parses it
        sel = np.flatnonzero(key == layout)
        c = chars if len(sel) == len(key) else chars[sel]
        digits = (c[:, :at] if at > 0 else c[:, :size]) - np.uint8(48)
        if at > 0:
            digits = np.concatenate((digits, c[:, at + 1 : size] - np.uint8(48)), axis=1)
        good = np.all(digits < 10, axis=1)
        weights = np.int64(10) ** np.arange(len(cols) - 1, -1, -1, dtype=np.int64)
        value = digits.astype(np.int64) @ weights
        good &= value <= MAX_EXACT
        t[rows[sel]] = value / (10.0 ** (size - 1 - at) if at > 0 else 1.0)
        ok[rows[sel[good]]] = True
    return t


def small_int(tok, k: int, ok: np.ndarray, most: int = 3, trim=0) -> np.ndarray:
    """Value of decimal tokens of 1 to ``most`` digits before ``trim`` bytes of the token (ok
    cleared where one is not)."""
    value = np.zeros(len(ok), np.int64)
    length = tok.length_of(k, ok) - trim
    chars = tok.chars(k, most)
    for size, rows in list(_by_length(length, ok, 1, most)):
        c = chars[:, :size] if len(rows) == len(ok) else chars[rows, :size]
        digits = c - np.uint8(48)
        ok[rows[np.any(digits > 9, axis=1)]] = False
        weights = np.int64(10) ** np.arange(size - 1, -1, -1, dtype=np.int64)
        value[rows] = digits.astype(np.int64) @ weights
    return value


def hex_int(tok, k: int, ok: np.ndarray, skip=0, trim=0) -> np.ndarray:
    """Value of hexadecimal tokens of 1 to 8 digits after ``skip`` and before ``trim`` bytes of
    the token (per line or one for all; ok cleared where one is not)."""
    value = np.zeros(len(ok), np.int64)
    length = tok.length_of(k, ok) - skip - trim
    chars = tok.chars(k, 10)
    skip = np.broadcast_to(skip, len(ok))
    key = length * 4 + skip
    ok &= (length >= 1) & (length <= 8)
    for layout in np.unique(key[ok]).tolist():
        size, at = divmod(layout, 4)
        rows = np.flatnonzero(ok & (key == layout))
        c = chars[:, at : at + size] if len(rows) == len(ok) else chars[rows, at : at + size]
        digits = _HEX[c]
        ok[rows[np.any(digits == 255, axis=1)]] = False
        weights = np.int64(16) ** np.arange(size - 1, -1, -1, dtype=np.int64)
        value[rows] = digits.astype(np.int64) @ weights
    return value


def char_at(tok, k: int, position: np.ndarray) -> np.ndarray:
    """The byte at ``position`` (0 to WIDEST - 1, per line) of token ``k``."""
    chars = tok.chars(k, WIDEST)
    return chars[np.arange(len(chars)), np.clip(position, 0, WIDEST - 1)]


def literal(tok, k: int, ok: np.ndarray, words: tuple[bytes, ...], fold=False) -> np.ndarray:
    """Index into ``words`` of each token (ok cleared where it is none of them)."""
    width = max(map(len, words))
    length = tok.length_of(k, ok)
    chars = tok.chars(k, width)
    if fold:
        chars = chars | np.uint8(32)
    which = np.full(len(ok), -1)
    for i, word in enumerate(words):
        w = np.frombuffer(word.lower() if fold else word, np.uint8)
        hit = (length == len(w)) & np.all(chars[:, : len(w)] == w, axis=1)
        which = np.where(hit & (which < 0), i, which)
    ok &= which >= 0
    return which


def hex_pairs(tok, first_k: int, count: np.ndarray, ok: np.ndarray) -> np.ndarray:
    """(n, MAX_DATA) bytes of the tokens ``first_k`` … ``first_k + count - 1`` of each line,
    each two hexadecimal digits (ok cleared where one is not)."""
    ok &= (count >= 0) & (count <= MAX_DATA)
    data = np.zeros((len(ok), MAX_DATA), np.uint8)
    if isinstance(tok, GroupTokens):  # the columns of every pair at once
        widths = tok.widths[first_k : first_k + MAX_DATA]
        pairs = next((j for j, w in enumerate(widths) if w != 2), len(widths))
        ok &= count <= pairs
        if pairs == 0 or not ok.any():
            return data
        at = np.array(tok.cols[first_k : first_k + pairs])
        hi, lo = _HEX[tok.lines[:, at]], _HEX[tok.lines[:, at + 1]]
        inside = np.arange(pairs) < count[:, None]
        ok &= ~np.any(inside & ((hi == 255) | (lo == 255)), axis=1)
        data[:, :pairs] = np.where(inside, (hi << 4) | (lo & 15), 0)
        return data
    for j in range(MAX_DATA):
        use = ok & (j < count)
        if not use.any():
            break
        n = tok.length_of(first_k + j, use)
        pair = tok.chars(first_k + j, 2)
        hi, lo = _HEX[pair[:, 0]], _HEX[pair[:, 1]]
        ok &= ~(use & ((n != 2) | (hi == 255) | (lo == 255)))
        data[:, j] = np.where(use, (hi << 4) | (lo & 15), 0)
    return data


_HEX = np.full(256, 255, np.uint8)
for _i, _c in enumerate(b"0123456789abcdef"):
    _HEX[_c] = _i
for _i, _c in enumerate(b"ABCDEF"):
    _HEX[_c] = 10 + _i
_B64 = np.full(256, 255, np.uint8)
for _i, _c in enumerate(b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/"):
    _B64[_c] = _i


def base64_bytes(tok, k: int, ok: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(data (n, MAX_DATA), count) of base64 tokens as ``base64.b64decode`` gives them: length a
    multiple of 4, ``=`` only as the last one or two characters, at most MAX_DATA bytes (ok
    cleared elsewhere)."""
    n = len(ok)
    data = np.zeros((n, MAX_DATA), np.uint8)
    count = np.zeros(n, np.int64)
    length = tok.length_of(k, ok)
    ok &= (length % 4 == 0) & (length <= 12)
    chars = tok.chars(k, 12)
    for size, rows in list(_by_length(length, ok.copy(), 4, 12)):
        c = chars[:, :size] if len(rows) == n else chars[rows, :size]
        pad = (c[:, -1] == ord("=")).astype(np.int64)
        pad += pad * (c[:, -2] == ord("="))
        values = _B64[c]
        body = np.arange(size) < (size - pad)[:, None]
        good = ~np.any(body & (values == 255), axis=1)
        values = np.where(body, values, 0).astype(np.uint32).reshape(len(rows), -1, 4)
        word = (values[..., 0] << 18) | (values[..., 1] << 12) | (values[..., 2] << 6)
        word |= values[..., 3]
        raw = np.stack([(word >> 16) & 255, (word >> 8) & 255, word & 255], axis=-1)
        raw = raw.reshape(len(rows), -1).astype(np.uint8)
        got = 3 * size // 4 - pad
        good &= got <= MAX_DATA
        width = min(raw.shape[1], MAX_DATA)
        keep = np.arange(width) < got[:, None]
        data[rows, :width] = np.where(keep, raw[:, :width], 0)
        count[rows] = got
        ok[rows[~good]] = False
    return data, count


def channel_objects(values: np.ndarray, names: dict[Any, str]) -> np.ndarray:
    """One ``str`` object per distinct channel number (``str(value)``, as the frames table)."""
    if len(values) and np.all(values == values[0]):
        out = np.empty(len(values), object)
        out[:] = names.setdefault(int(values[0]), str(int(values[0])))
        return out
    unique, inverse = np.unique(values, return_inverse=True)
    table = np.empty(len(unique), object)
    for i, v in enumerate(unique.tolist()):
        table[i] = names.setdefault(v, str(v))
    return table[inverse.ravel()]


# ----------------------------------------------------------------------------------------------
# Formats: the fast shape of a line, and python-can's own handling of every other line


class Fast:
    """The fast way's values of a block's lines (``ok`` False: the reference parses the line)."""

    def __init__(self, n: int):
        self.ok = np.zeros(n, bool)
        self.t = np.zeros(n)
        self.ident = np.zeros(n, np.int64)
        self.extended = np.zeros(n, bool)
        self.dlc = np.zeros(n, np.int64)
        self.data = np.zeros((n, MAX_DATA), np.uint8)
        self.count = np.zeros(n, np.int64)
        self.channel = np.empty(n, object)

    FIELDS = ("ok", "t", "ident", "extended", "dlc", "data", "count", "channel")

    def head(self, n: int) -> Fast:
        """The values of the first ``n`` lines (with their bounds, from the scanner)."""
        out = Fast(0)
        for name in (*self.FIELDS, "starts", "ends", "nexts"):
            if hasattr(self, name):
                setattr(out, name, getattr(self, name)[:n])
        return out

    def put(self, rows: np.ndarray, other: Fast) -> None:
        """``other``'s values (of the lines ``rows``) into these."""
        for name in ("ok", "t", "ident", "extended", "dlc", "data", "count", "channel"):
            getattr(self, name)[rows] = getattr(other, name)

    @staticmethod
    def scanned(
        kernel, buf, lone_cr: bool, capacity: int, extra=(), scratch: dict | None = None
    ) -> tuple[Fast, np.ndarray]:
        """(values, channel numbers) of the lines of ``buf`` by a scanner of
        :mod:`ingest.textscan` (the lines' bounds as ``starts``, ``ends``, ``nexts``). With
        ``scratch`` (a run's), the scanner's arrays are reused block after block (fresh memory
        costs its page faults, about as much as the scan): the values are views of them, valid
        until the next block (``Fast.scratch``)."""
        if scratch is not None and scratch.get("capacity", 0) >= capacity:
            bounds, values, t, words = scratch["arrays"]
        else:
            if scratch is not None:
                capacity = max(capacity, int(1.25 * scratch.get("capacity", 0)))
            bounds = np.empty((3, capacity), np.int64)
            values = np.zeros((6, capacity), np.int64)
            t = np.zeros(capacity)
            words = np.zeros(capacity, np.uint64)  # the data bytes, little-endian
            if scratch is not None:
                scratch["capacity"], scratch["arrays"] = capacity, (bounds, values, t, words)
        n, lone = kernel(buf, lone_cr, bounds, values, t, words, *extra)
        out = Fast(0)
        out.scratch = scratch is not None
        out.lone = lone  # a lone carriage return met (read again with lone_cr)
        out.starts, out.ends, out.nexts = bounds[0, :n], bounds[1, :n], bounds[2, :n]
        out.ok = values[0, :n].astype(bool)
        out.t, out.ident, out.extended = t[:n], values[1, :n], values[2, :n].astype(bool)
        out.dlc, out.count = values[3, :n], values[4, :n]
        out.data = words[:n].astype("<u8", copy=False).view(np.uint8).reshape(n, MAX_DATA)
        return out, values[5, :n]

    def values(self):
        return (
            self.ok,
            self.t,
            self.ident,
            self.extended,
            self.dlc,
            self.data,
            self.count,
            self.channel,
        )


class _Form:
    """What the forms share: the header lines' audit, the compiled scanner's arrays."""

    scratch: dict | None = None  # set per run: the scanner's arrays, reused block after block

    def compiled_ok(self) -> bool:
        return True

    def probe(self, kind):
        """The audit's verdict on a line without its counting (for finding the header)."""
        return kind

    def audit_head(self, run, texts: list[str]) -> list[str]:
        """The header lines through the audit: those that pass."""
        return [text for i, text in enumerate(texts) if run._audit(text, i) is None]


class AscForm(_Form):
    """Vector ASC. Fast: ``t channel ID[x] Rx|Tx d DLC b0 … b(DLC-1) [anything]``, DLC 0-8."""

    sep = _SPACE

    def __init__(self, reader) -> None:
        import can.io.asc as asc

        self.reader = reader
        self.trigger = asc.ASC_TRIGGER_REGEX.match
        self.message = asc.ASC_MESSAGE_REGEX.match
        self.start = re.compile(r"^\d+\.\d+\s+Start of measurement").match
        self.names: dict[Any, str] = {}

    def header_end(self, lines: list[str]) -> int | None:
        """Index of the line that ends python-can's header (``_extract_header`` reads it and
        drops it), or None (not in these lines)."""
        for i, line in enumerate(lines):
            text = line.strip()
            if re.match(r"date\s+\w+\s+(?P<datetime_string>.+)", text, re.IGNORECASE):
                continue
            if re.match(r"base\s+(?P<base>hex|dec)", text, re.IGNORECASE):
                continue
            if re.match(r"//.*", text):
                continue
            return i
        return None

    def probe(self, kind):
        from .canlogs import AscAudit

        return AscAudit()  # a fresh one: the audit counts status lines, error frames …

    def header(self, lines: list[str]) -> list:
        self.reader.file = iter(lines)
        self.reader._extract_header()
        return []

    def fast_ok(self) -> bool:
        return self.reader._converted_base == 16 and self.reader.start_time == 0.0

    def line(self, line: str):
        """python-can ``ASCReader.__iter__``'s handling of one line (a message or None)."""
        r = self.reader
        line = line.strip()
        trigger = self.trigger(line)
        if trigger:
            stamp = trigger.group("datetime_string")
            r.start_time = 0.0 if r.relative_timestamp else r._datetime_to_timestamp(stamp)
            return None
        if self.start(line) or not self.message(line):
            return None
        kwargs: dict[str, Any] = {}
        try:
            stamp, channel, rest = line.split(None, 2)
            kwargs["timestamp"] = float(stamp) + r.start_time
            if channel == "CANFD":
                kwargs["is_fd"] = True
            elif channel.isdigit():
                kwargs["channel"] = int(channel) - 1
            else:
                return None
        except ValueError:
            return None
        if "is_fd" not in kwargs:
            return r._process_classic_can_frame(rest, kwargs)
        return r._process_fd_can_frame(rest, kwargs)

    def compiled_rows(self, buf, lone_cr: bool, capacity: int) -> Fast:
        """:meth:`fast_rows` by the compiled scanner (the same rules), the lines found by it."""
        fast, channel = Fast.scanned(
            _scanner().asc_lines, buf, lone_cr, capacity, scratch=self.scratch
        )
        fast.channel = channel_objects(np.where(fast.ok, channel, 0), self.names)
        return fast

    def fast_rows(self, tok, ok) -> Fast:
        out = Fast(len(ok))
        ok &= tok.count >= 6
        t = decimals(tok, 0, ok, dot_required=True)
        channel = small_int(tok, 1, ok)
        n = tok.length_of(2, ok)
        extended = ((char_at(tok, 2, n - 1) | np.uint8(32)) == ord("x")) & (n > 1)
        ident = hex_int(tok, 2, ok, trim=extended.astype(np.int64))
        literal(tok, 3, ok, (b"rx", b"tx"), fold=True)
        literal(tok, 4, ok, (b"d", b"D"))
        dlc = small_int(tok, 5, ok, most=1)
        ok &= (dlc <= MAX_DATA) & (tok.count >= 6 + dlc)
        data = hex_pairs(tok, 6, dlc, ok)
        out.ok, out.t, out.ident, out.extended, out.dlc = ok, t, ident, extended, dlc
        out.data, out.count = data, dlc
        out.channel = channel_objects(np.where(ok, channel - 1, 0), self.names)
        return out


class CsvForm(_Form):
    """python-can CSV. Fast: ``t,ID,0|1,0,0,DLC,base64`` (t ``D.F`` or ``D``, ID ``0x``-hex)."""

    sep = _COMMA

    def __init__(self, reader) -> None:
        self.reader = reader
        from base64 import b64decode

        import can

        self.b64decode = b64decode
        self.Message = can.Message
        self.names: dict[Any, str] = {}

    def probe(self, kind):
        return lambda text: None  # the first two lines pass unchecked (LineAudit, CSVReader)

    def header_end(self, lines: list[str]) -> int | None:
        return 1 if len(lines) > 1 else None  # line 2 goes to python-can unchecked (the audit)

    def audit_head(self, run, texts: list[str]) -> list[str]:
        run.kind(texts[1])  # the audit's header state: its first call passes (line 2)
        return texts

    def header(self, lines: list[str]) -> list:
        return [(1, self.line(lines[1]))]

    def fast_ok(self) -> bool:
        return True

    def line(self, line: str):
        """python-can ``CSVReader.__iter__``'s handling of one line."""
        timestamp, arbitration_id, extended, remote, error, dlc, data = line.split(",")
        return self.Message(
            timestamp=float(timestamp),
            is_remote_frame=(remote == "1"),
            is_extended_id=(extended == "1"),
            is_error_frame=(error == "1"),
            arbitration_id=int(arbitration_id, base=16),
            dlc=int(dlc),
            data=self.b64decode(data),
        )

    def compiled_rows(self, buf, lone_cr: bool, capacity: int) -> Fast:
        """:meth:`fast_rows` by the compiled scanner (the same rules), the lines found by it."""
        fast, _ = Fast.scanned(_scanner().csv_lines, buf, lone_cr, capacity, scratch=self.scratch)
        fast.channel = np.full(len(fast.ok), self.names.setdefault("", ""), object)
        return fast

    def fast_rows(self, tok, ok) -> Fast:
        out = Fast(len(ok))
        ok &= tok.count == 7
        t = decimals(tok, 0, ok, dot_required=False)
        n = tok.length_of(1, ok)
        prefix = np.all(tok.chars(1, 2) == np.frombuffer(b"0x", np.uint8), axis=1) & (n > 2)
        ident = hex_int(tok, 1, ok, skip=2 * prefix.astype(np.int64))
        extended = literal(tok, 2, ok, (b"0", b"1")) == 1
        for k in (3, 4):  # remote, error: 0 (the reference counts the others)
            literal(tok, k, ok, (b"0",))
        dlc = small_int(tok, 5, ok, most=2)
        data, count = base64_bytes(tok, 6, ok)
        out.ok, out.t, out.ident, out.extended, out.dlc = ok, t, ident, extended, dlc
        out.data, out.count = data, count
        out.channel = np.full(len(ok), self.names.setdefault("", ""), object)
        return out


# the roles of a TRC line's tokens before its data, for the compiled scanner
# (``ingest.textscan.trc_lines``: the token checked as a message number, a time offset, ...)
TRC_ROLES = {"other": 0, "number": 1, "O": 2, "DT": 3, "dir": 4, "B": 5, "I": 6, "L": 7}


class TrcForm(_Form):
    """PEAK TRC 1.0, 1.1, 1.3 (fields by position) and 2.0, 2.1 (by ``$COLUMNS``): data frames
    (2.x type ``DT``, 1.1/1.3 ``Rx``/``Tx``) with 0-8 data bytes of two digits each."""

    sep = _SPACE

    def __init__(self, reader) -> None:
        self.reader = reader
        self.names: dict[Any, str] = {}
        self.layout: dict[str, Any] | None = None

    def header_end(self, lines: list[str]) -> int | None:
        for i, line in enumerate(lines):
            if not line.strip().startswith(";"):
                return i
        return None

    def header(self, lines: list[str]) -> list:
        r = self.reader
        r.file = iter(lines)
        first = r._extract_header()
        self.layout = self._layout()
        message = r._parse_line(first) if first is not None else None
        return [(len(lines) - 1, message)]

    def _layout(self) -> dict[str, Any] | None:
        from can.io.trc import TRCFileVersion

        r = self.reader
        version = r.file_version
        start = r._start_time
        if version in (TRCFileVersion.UNKNOWN, TRCFileVersion.V1_0):
            return {"O": 1, "dir": None, "B": None, "I": 2, "L": 3, "D": 4, "start": None}
        if version == TRCFileVersion.V1_1:
            return {"O": 1, "dir": 2, "B": None, "I": 3, "L": 4, "D": 5, "start": start}
        if version == TRCFileVersion.V1_3:
            return {"O": 1, "dir": 3, "B": 2, "I": 4, "L": 6, "D": 7, "start": start}
        c = r.columns
        last = r._num_columns
        need = {"O", "T", "I", "d", "D"}
        if not need <= set(c) or c["D"] != last or ("L" not in c and "l" not in c):
            return None
        length = c.get("L", c.get("l"))
        return {"O": c["O"], "T": c["T"], "B": c.get("B"), "I": c["I"], "L": length,
                "D": last, "start": start, "v2": True}  # fmt: skip

    def fast_ok(self) -> bool:
        return self.layout is not None

    def line(self, line: str):
        """python-can ``TRCReader.__iter__``'s handling of one line."""
        text = line.strip()
        if text.startswith(";") or len(text) == 0:
            return None
        return self.reader._parse_line(text)

    def _roles(self) -> list[int] | None:
        """The role of each token before the data (:data:`TRC_ROLES`), then
        1 for 2.x, 1 when a start time is added; None when a token has two roles or the data
        start before the fourth token (the numpy parsers take those)."""
        lay = self.layout
        v2 = lay.get("v2", False)
        named = {"O": lay["O"], "DT" if v2 else "dir": lay["T"] if v2 else lay["dir"]}
        named.update(B=lay["B"], I=lay["I"], L=lay["L"])
        at = {name: k for name, k in named.items() if k is not None}
        end = lay["D"]
        if end < 4 or len(set(at.values())) < len(at) or not all(0 < k < end for k in at.values()):
            return None
        roles = [TRC_ROLES["number"]] + [TRC_ROLES["other"]] * (end - 1)
        for name, k in at.items():
            roles[k] = TRC_ROLES[name]
        return [*roles, int(v2), int(lay["start"] is not None)]

    def compiled_ok(self) -> bool:
        return self._roles() is not None

    def compiled_rows(self, buf, lone_cr: bool, capacity: int) -> Fast:
        """:meth:`fast_rows` by the compiled scanner (the same rules), the lines found by it."""
        start = self.layout["start"]
        extra = (np.array(self._roles(), np.int64), 0.0 if start is None else float(start))
        kernel = _scanner().trc_lines
        fast, channel = Fast.scanned(kernel, buf, lone_cr, capacity, extra, self.scratch)
        fast.channel = channel_objects(np.where(fast.ok, channel, 1), self.names)
        return fast

    def fast_rows(self, tok, ok) -> Fast:
        lay = self.layout
        v2 = lay.get("v2", False)
        out = Fast(len(ok))
        ok &= tok.count >= max(4, lay["D"])
        # the audit: the first token is a message number ("1" or "1)")
        n = tok.length_of(0, ok)
        close = (char_at(tok, 0, n - 1) == ord(")")).astype(np.int64)
        small_int(tok, 0, ok, most=10, trim=close)
        t = decimals(tok, lay["O"], ok, dot_required=False) / 1000.0
        if lay["start"] is not None:
            t = t + lay["start"]
        if v2:
            literal(tok, lay["T"], ok, (b"DT",))
        elif lay["dir"] is not None:
            literal(tok, lay["dir"], ok, (b"Rx", b"Tx"))
        if lay["B"] is not None:
            channel = small_int(tok, lay["B"], ok)
        else:
            channel = np.ones(len(ok), np.int64)
        n = tok.length_of(lay["I"], ok)
        ident = hex_int(tok, lay["I"], ok)
        extended = n > 4
        if not v2:  # 1.0: "FFFFFFFF" is bus information
            ok &= ~((n == 8) & (ident == 0xFFFFFFFF))
        dlc = small_int(tok, lay["L"], ok, most=1)
        ok &= dlc <= MAX_DATA
        data_tokens = tok.count - lay["D"]
        if v2:
            # all the tokens after the last column are the data (bytearray.fromhex)
            count = np.where(dlc > 0, data_tokens, 0)
            ok &= (dlc == 0) | (data_tokens >= 1)
        else:
            count = dlc
            ok &= (data_tokens >= dlc) & ((dlc > 0) | (data_tokens == 0))  # not "RTR"
        data = hex_pairs(tok, lay["D"], count, ok)
        out.ok, out.t, out.ident, out.extended, out.dlc = ok, t, ident, extended, dlc
        out.data, out.count = data, count
        out.channel = channel_objects(np.where(ok, channel, 1), self.names)
        return out


# ----------------------------------------------------------------------------------------------
# The engine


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
    def _split(self, raw: bytes, at_end: bool, parse: bool):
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
            if not tail.endswith(("\n", "\r")) and tail.strip():
                self.cut = (self.line_number + len(starts), self.position + int(starts[-1]))
                starts, ends, nexts = starts[:-1], ends[:-1], nexts[:-1]
                if fast is not None:
                    fast = fast.head(len(starts))
        return buf, size, starts, ends, nexts, fast

    def first_block(self, raw: bytes, at_end: bool) -> list:
        buf, size, starts, ends, nexts, _ = self._split(raw, at_end, False)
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
        return self._parse(raw, starts, nexts, last + 1, head, fast, buf, size, ends)

    def block(self, raw: bytes, at_end: bool) -> list:
        buf, size, starts, ends, nexts, fast = self._split(raw, at_end, True)
        return self._parse(raw, starts, nexts, 0, [], fast, buf, size, ends)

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

    def _parse(self, raw, starts, nexts, skip, head, fast, buf, size, ends) -> list:
        n = len(starts)
        if fast is None and n:
            self.form.lone_cr = self.lone_cr
            fast = fast_lines(self.form, buf, size, starts, ends)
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
        self.position += size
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


__all__ = ["AscForm", "CsvForm", "Fallback", "TrcForm", "text_blocks"]
