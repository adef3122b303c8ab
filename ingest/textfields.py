"""The numpy block parsers of the text logs (issue 29): a block's lines split into tokens and
every field of a frame converted with numpy over the whole block (:mod:`ingest.textblocks`
drives them; :mod:`ingest.textforms` says which field is where for each format).

A line's tokens are read two ways with one interface (``length_of``, ``chars``): lines of one
length with their separators in the same columns (most lines of a logger's file) share one layout
(:class:`GroupTokens`, columns of a byte matrix); the others are split one by one
(:class:`Tokens`). Each field parser (:func:`decimals`, :func:`small_int`, :func:`hex_int`,
:func:`literal`, :func:`hex_pairs`, :func:`base64_bytes`) clears a line's ``ok`` where its token
is not of the exact shape python-can reads the same way; such a line goes to the reference.
:class:`Fast` holds the values of a block's lines, from these parsers or from the compiled
scanners (:mod:`ingest.textscan`, :meth:`Fast.scanned`).

Nothing here imports numba: a small log is read without its start.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from .canblocks import MAX_DATA, MAX_EXACT, _printable, _window

_SPACE, _COMMA, _NL, _CR = 32, 44, 10, 13
MAX_STAMP = 24  # characters of a timestamp token on the fast way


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


__all__ = [
    "Fast",
    "GroupTokens",
    "Tokens",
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
]
