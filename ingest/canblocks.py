"""candump text logs parsed in vectorised blocks over byte buffers (issue 29).

The file is read in blocks of whole lines (:data:`BLOCK_BYTES`) into one ``uint8`` array each,
and every field of a frame (timestamp, channel, identifier, DLC, data bytes) is found and
converted with numpy over the whole block: no Python object per line, only the ``bytes`` of each
frame's data that the frames table holds. Lines of one length with their separators in the same
columns (one layout: most lines of a logger's file) become a byte matrix parsed column by column
(:func:`_by_layout`); the other lines are split into space-separated tokens
(:func:`_fast_lines`).

A line goes this fast way only when its shape is the plain one of its form, checked byte by byte
(printable ASCII, the tokens' counts and lengths, hexadecimal digits, a timestamp of at most 18
significant digits, below 2**53); every other line -- error and remote frames, CAN FD,
malformed lines, tabs, odd spacing -- is handed to the line parser of :mod:`ingest.canlogs`
(``form.parse``), the reference, so both ways give the same frame, the same error and the same
warning, in file order.

A timestamp ``D.F`` is the integer ``DF`` divided by ``10**len(F)``: both exact in float64 (the
integer below 2**53), the one division correctly rounded, so the same double ``float("D.F")``
gives. Chunks end as :class:`ingest.frames.FrameBatch` ends them (full, and at a change of
timestamp).
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pandas as pd
from numpy.lib.stride_tricks import sliding_window_view

from .errors import MalformedLineError
from .frames import CHANNEL_NAMES, DATA_LENGTHS, truncated_message

BLOCK_BYTES = 2 << 20  # bytes per block (whole lines; about 45 000 candump lines)
MIN_BLOCK_BYTES = 64 << 10
MAX_STAMP = 24  # characters of "(seconds.fraction)" on the fast way
MAX_CHANNEL = 16  # characters of a channel name on the fast way
MAX_DATA = 8  # data bytes of a frame on the fast way (classical CAN)
_CAN_ERR_FLAG = 0x20000000

_HEX_VALUE = np.full(256, 255, np.uint8)
for _i, _c in enumerate(b"0123456789"):
    _HEX_VALUE[_c] = _i
for _i, _c in enumerate(b"abcdef"):
    _HEX_VALUE[_c] = 10 + _i
    _HEX_VALUE[_c - 32] = 10 + _i
_DIGIT = np.full(256, 255, np.uint8)
_DIGIT[48:58] = np.arange(10, dtype=np.uint8)
MAX_EXACT = 2**53  # integers up to it are exact doubles
PAD = 64  # zero bytes after a block, so that fixed-width windows stay inside it
_SPACE, _NL, _CR = 32, 10, 13


def block_bytes(chunk_frames: int | None) -> int:
    """Bytes per block: :data:`BLOCK_BYTES`, or fewer when streaming in small chunks (a block's
    temporaries are about ten times its bytes; a chunk's frames table about 180 bytes a
    frame, its text about 45), so that parsing a block needs less than its chunk's table."""
    if not chunk_frames:
        return BLOCK_BYTES
    return int(min(BLOCK_BYTES, max(MIN_BLOCK_BYTES, 8 * chunk_frames)))


def _blocks(path: Path, plain: bool, size: int) -> Iterator[tuple[bytes, bool]]:
    """(bytes of whole lines, at_end) blocks of the file; at the end the rest, cut or not. A plain
    (text-mode) candump also ends lines at a lone carriage return, as the text reader did."""
    rest = b""
    with open(path, "rb") as handle:
        while True:
            chunk = handle.read(size)
            if not chunk:
                if rest:
                    yield rest, True
                return
            data = rest + chunk
            end = data.rfind(b"\n")
            if plain:
                # a lone \r ends a line too, but not one that may be the \r of a \r\n to come
                end_cr = data.rfind(b"\r", 0, len(data) - 1)
                if end_cr > end and data[end_cr + 1 : end_cr + 2] != b"\n":
                    end = end_cr
            if end < 0:
                rest = data
                continue
            yield data[: end + 1], False
            rest = data[end + 1 :]


def _line_bounds(buf: np.ndarray, plain: bool) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(starts, content ends, next starts) of the lines of a block; the content excludes the
    line end (\\n, \\r\\n, or in a plain file a lone \\r)."""
    is_nl = buf == _NL
    if plain:
        is_cr = buf == _CR
        lone = is_cr.copy()
        lone[:-1] &= ~is_nl[1:]
        term = np.flatnonzero(is_nl | lone)
    else:
        term = np.flatnonzero(is_nl)
    nexts = term + 1
    if len(nexts) == 0 or nexts[-1] != len(buf):
        nexts = np.append(nexts, len(buf))  # the last piece, without a line end (at the end)
    starts = np.concatenate(([0], nexts[:-1]))
    ends = nexts.copy()
    has_nl = (ends > starts) & (buf[np.maximum(ends - 1, 0)] == _NL)
    ends -= has_nl
    has_cr = (ends > starts) & (buf[np.maximum(ends - 1, 0)] == _CR)
    ends -= has_cr
    return starts, ends, nexts


def _hex_digits(chars: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(values, valid) of hexadecimal digit characters, by arithmetic (no table look-up):
    0-9 are c - 48, A-F and a-f are (c & 15) + 9."""
    digit = (chars - np.uint8(48)) < 10
    letter = ((chars | np.uint8(32)) - np.uint8(97)) < 6
    return (chars & np.uint8(15)) + np.uint8(9) * (chars >> np.uint8(6)), digit | letter


def _window(buf: np.ndarray, start: np.ndarray, width: int) -> np.ndarray:
    """(n, width) bytes from each start (``buf`` padded by :data:`PAD` past the block)."""
    return sliding_window_view(buf, width)[start]


def _hex_int(buf, start, length, ok):
    """Value of hexadecimal fields of 1 to 8 digits (ok cleared where one is not)."""
    value = np.zeros(len(start), np.int64)
    ok &= (length >= 1) & (length <= 8)
    for size in np.unique(length[ok]).tolist():
        rows = np.flatnonzero(ok & (length == size))
        digits = _HEX_VALUE[_window(buf, start[rows], size)]
        ok[rows[np.any(digits == 255, axis=1)]] = False
        weights = np.int64(16) ** np.arange(size - 1, -1, -1, dtype=np.int64)
        value[rows] = digits.astype(np.int64) @ weights
    return value


def _stamps(buf, start, length, ok):
    """Seconds of "(D.F)" or "(D)" tokens, by layout (length and dot), a few per block (ok
    cleared where a token is not of that shape, or has more significant digits than a double
    holds exactly)."""
    t = np.zeros(len(start))
    ok &= (length >= 3) & (length <= MAX_STAMP)
    rows = np.flatnonzero(ok)
    ok[rows] = False  # set again for the rows of a valid layout
    chars = _window(buf, start[rows], MAX_STAMP)
    dot = chars == ord(".")
    dot_at = np.where(dot.any(axis=1), dot.argmax(axis=1), 0)  # 0: none (column 0 is "(")
    key = length[rows] * 32 + dot_at
    for layout in np.unique(key).tolist():
        size, at = divmod(layout, 32)
        if at and (at < 2 or at > size - 3):
            continue  # \d+(\.\d+)?: a digit on either side of the dot
        cols = [j for j in range(1, size - 1) if j != at]
        if len(cols) > 18:
            continue  # beyond int64: the reference parses it
        sel = np.flatnonzero(key == layout)
        c = chars[sel]
        digits = c[:, cols] - np.uint8(48)
        good = (c[:, 0] == ord("(")) & (c[:, size - 1] == ord(")"))
        good &= np.all(digits < 10, axis=1)
        weights = np.int64(10) ** np.arange(len(cols) - 1, -1, -1, dtype=np.int64)
        value = digits.astype(np.int64) @ weights
        good &= value <= MAX_EXACT
        # both exact doubles: the one division is float("D.F") (correctly rounded)
        t[rows[sel]] = value / (10.0 ** (size - 2 - at) if at else 1.0)
        ok[rows[sel[good]]] = True
    return t


class _Tokens:
    """The space-separated tokens of a block's lines: for line i, its k-th token starts at
    ``start[first[i] + k]`` and is ``length[...]`` bytes long; ``count[i]`` tokens."""

    def __init__(self, buf: np.ndarray, starts: np.ndarray, ends: np.ndarray):
        # a token byte: neither a space nor a line end (a line with a carriage return inside
        # is not printable: off the fast way whatever its tokens)
        word = (buf != _SPACE) & (buf != _NL) & (buf != _CR)
        begin = word.copy()
        begin[1:] &= ~word[:-1]
        finish = word.copy()
        finish[:-1] &= ~word[1:]
        self.start = np.flatnonzero(begin)
        stop = np.flatnonzero(finish) + 1
        self.length = stop - self.start
        self.first = np.searchsorted(self.start, starts)
        self.count = np.searchsorted(self.start, ends) - self.first

    def field(self, k: int, use: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        at = np.where(use, self.first + k, 0)
        at = np.minimum(at, max(len(self.start) - 1, 0))
        if len(self.start) == 0:
            zeros = np.zeros(len(use), np.int64)
            return zeros, zeros
        return self.start[at], np.where(use, self.length[at], 0)


def _printable(buf, starts, ends):
    """Lines of printable ASCII only (space to ~) between start and end."""
    bad = np.flatnonzero((buf < 32) | (buf > 126))
    ok = np.ones(len(starts), bool)
    if len(bad):
        line = np.searchsorted(starts, bad, side="right") - 1
        inside = bad < ends[line]
        ok[line[inside]] = False
    return ok


def _channels(buf, start, length, ok, names: dict[bytes, str]) -> np.ndarray:
    """Channel names (str objects, one per distinct name) of the lines."""
    ok &= (length >= 1) & (length <= MAX_CHANNEL)
    raw = _window(buf, start, MAX_CHANNEL).copy()
    raw[np.arange(MAX_CHANNEL) >= np.where(ok, length, 0)[:, None]] = 0
    words = raw.view("<u8")  # (n, 2): most names fit the first word
    if not np.any(words[:, 1]):
        _, first, inverse = np.unique(words[:, 0], return_index=True, return_inverse=True)
    else:
        _, first, inverse = np.unique(raw.view(f"S{MAX_CHANNEL}").ravel(), True, True)
    unique = raw[first].view(f"S{MAX_CHANNEL}").ravel()
    table = np.empty(len(unique), object)
    for i, key in enumerate(unique.tolist()):
        name = names.get(key)
        if name is None:
            name = names[key] = key.decode("ascii")
        table[i] = name
    return table[inverse.ravel()]


def _payloads(hi, lo, ok, count):
    """(n, MAX_DATA) data bytes from the digit pairs' ``hi`` and ``lo`` characters, the first
    ``count`` of each row (ok cleared where one is not hexadecimal)."""
    hi = _HEX_VALUE[hi]
    lo = _HEX_VALUE[lo]
    inside = np.arange(MAX_DATA) < count[:, None]
    ok &= ~np.any(inside & ((hi == 255) | (lo == 255)), axis=1)
    return np.where(inside, (hi << 4) | (lo & 15), 0).astype(np.uint8)


def bytes_objects(data: np.ndarray, count: np.ndarray) -> np.ndarray:
    """One ``bytes`` per row of ``data`` (its first ``count`` bytes), in C calls only: full rows
    not ending in a zero byte from numpy's fixed-width bytes (``S``; its conversion strips
    trailing zeros), the other rows of each length from raw fixed-width records (``V``: kept
    whole, a little slower)."""
    width = data.shape[1]
    whole = (count == width) & (data[:, width - 1] != 0)
    if np.all(whole):
        return np.ascontiguousarray(data).view(f"S{width}").ravel().astype(object)
    out = np.empty(len(count), object)
    rows = np.flatnonzero(whole)
    if len(rows):
        full = np.ascontiguousarray(data if len(rows) == len(count) else data[rows])
        out[rows] = full.view(f"S{width}").ravel().astype(object)
    rest = np.flatnonzero(~whole)
    lengths = count[rest]
    for size in np.unique(lengths).tolist():
        rows = rest[lengths == size]
        if size == 0:
            out[rows] = [b""] * len(rows)
            continue
        part = np.ascontiguousarray(data[rows, :size])
        out[rows] = part.view(f"V{size}").ravel().astype(object)
    return out


class Parsed:
    """The frames of one block or more as arrays (file order): the columns of the frames table
    (:data:`FIELDS`) and the data lengths."""

    FIELDS = ("time_s", "arbitration_id", "is_extended", "dlc", "data", "channel", "lengths")

    def __init__(self, columns: dict[str, np.ndarray], names: dict[int, str] | None = None):
        self.columns = columns
        # the distinct channel objects of the frames (by id; the names the file has shown up
        # to these frames: a chunk's table is counted with each once, ingest.frames_bytes)
        self.names = names or {}

    def __len__(self) -> int:
        return len(self.columns["time_s"])

    @property
    def t(self) -> np.ndarray:
        return self.columns["time_s"]

    def take(self, stop: int) -> Parsed:
        """The first ``stop`` frames (removed from this one)."""
        head = Parsed({k: v[:stop] for k, v in self.columns.items()}, self.names)
        # the rest copied: the joined arrays go with the head's table
        self.columns = {k: v[stop:].copy() for k, v in self.columns.items()}
        return head

    @staticmethod
    def join(parts: list[Parsed]) -> Parsed:
        if len(parts) == 1:
            return parts[0]
        names = {k: v for p in parts for k, v in p.names.items()}
        columns = {f: np.concatenate([p.columns[f] for p in parts]) for f in Parsed.FIELDS}
        return Parsed(columns, names)

    def table(self) -> pd.DataFrame:
        """The frames table (:func:`ingest.frames.frames_table`'s columns and types), its data
        lengths in ``attrs`` for the checker."""
        c = self.columns
        # the arrays as they are (no copy into pandas' consolidated blocks: 4 ms a 200 000)
        frames = pd.DataFrame(
            {
                "time_s": c["time_s"],
                "arbitration_id": c["arbitration_id"],
                "is_extended": c["is_extended"],
                "dlc": c["dlc"],
                "data": pd.Series(c["data"], dtype=object, copy=False),
                "channel": pd.Series(c["channel"], dtype=object, copy=False),
            },
            copy=False,
        )
        frames.attrs[DATA_LENGTHS] = c["lengths"]
        frames.attrs[CHANNEL_NAMES] = list(self.names.values())
        return frames


def _fast_lines(buf, size, starts, ends, plain, names):
    """(ok, t, ids, extended, dlc, data rows, data counts, channels) of the lines of the fast
    shape, field by field over their space-separated tokens; ok False elsewhere (the other
    arrays hold anything there). ``buf`` is the block padded past its ``size`` bytes."""
    ok = _printable(buf[:size], starts, ends) & (ends > starts)
    tokens = _Tokens(buf[:size], starts, ends)
    if len(tokens.start) == 0:
        ok[:] = False
        tokens.start = tokens.length = np.zeros(1, np.int64)
    s0, l0 = tokens.field(0, ok)
    t = _stamps(buf, s0, l0, ok)
    s1, l1 = tokens.field(1, ok)
    channel = _channels(buf, s1, l1, ok, names)
    s2, l2 = tokens.field(2, ok)
    k = np.arange(MAX_DATA)
    if plain:
        # (t) channel ID [n] b0 b1 ...: 4 + n tokens, each data token two digits
        count = np.clip(tokens.count - 4, 0, MAX_DATA)
        ok &= (tokens.count >= 4) & (tokens.count - 4 <= MAX_DATA)
        ident = _hex_int(buf, s2, l2, ok)
        s3, l3 = tokens.field(3, ok)
        bracket = _window(buf, s3, 4)
        two = l3 == 4
        ok &= (l3 >= 3) & (l3 <= 4) & (bracket[:, 0] == ord("["))
        ok &= np.where(two, bracket[:, 3], bracket[:, 2]) == ord("]")
        d1 = _DIGIT[bracket[:, 1]].astype(np.int64)
        d2 = _DIGIT[bracket[:, 2]].astype(np.int64)
        ok &= (d1 != 255) & (~two | (d2 != 255))
        dlc = np.where(two, d1 * 10 + d2, d1)
        use = ok[:, None] & (k < count[:, None])
        at = np.minimum(np.where(use, tokens.first[:, None] + 4 + k, 0), len(tokens.start) - 1)
        pair_start = np.where(use, tokens.start[at], 0)
        ok &= ~np.any(use & (tokens.length[at] != 2), axis=1)
        count = np.where(ok, count, 0)
        data = _payloads(buf[pair_start], buf[pair_start + 1], ok, count)
        extended = l2 > 3
    else:
        # (t) channel ID#DATA: 3 tokens, ID 1..8 digits, DATA an even number of digits
        ok &= tokens.count == 3
        hashes = np.flatnonzero(buf[:size] == ord("#"))
        at = np.searchsorted(hashes, s2)
        ok &= at < len(hashes)
        hash_pos = hashes[np.minimum(at, len(hashes) - 1)] if len(hashes) else s2
        id_len = hash_pos - s2
        ok &= (id_len >= 1) & (id_len <= 8) & (id_len < l2)
        digits = s2 + l2 - hash_pos - 1
        ok &= (digits % 2 == 0) & (digits <= 2 * MAX_DATA)
        ident = _hex_int(buf, s2, id_len, ok)
        ok &= ~((id_len == 8) & ((ident & _CAN_ERR_FLAG) != 0))  # error frames: reference
        count = np.where(ok, digits // 2, 0)
        pairs = _window(buf, np.where(ok, hash_pos + 1, 0), 2 * MAX_DATA)
        data = _payloads(pairs[:, 0::2], pairs[:, 1::2], ok, count)
        dlc = count
        extended = id_len > 3
        ident = ident & 0x1FFFFFFF
    return ok, t, ident, extended, dlc, data, count, channel


# byte classes of the fixed-layout way: lines of one length whose bytes fall in the same classes
# at every column share one layout, parsed by columns
_C_SPACE, _C_HASH, _C_OPEN, _C_CLOSE, _C_DOT, _C_LBRACKET, _C_RBRACKET = 0, 1, 2, 3, 4, 5, 6
_C_OTHER, _C_BAD = 7, 8
_CLASS = np.full(256, _C_BAD, np.uint8)
_CLASS[33:127] = _C_OTHER
for _c, _k in ((" ", _C_SPACE), ("#", _C_HASH), ("(", _C_OPEN), (")", _C_CLOSE), (".", _C_DOT)):
    _CLASS[ord(_c)] = _k
_CLASS[ord("[")] = _C_LBRACKET
_CLASS[ord("]")] = _C_RBRACKET
TEMPLATES_PER_LENGTH = 3  # layouts tried per line length before the token way takes the rest


def _runs(template: np.ndarray) -> list[tuple[int, int]]:
    """(start, stop) of the runs of non-space columns of a layout."""
    word = template != _C_SPACE
    edges = np.flatnonzero(np.diff(np.concatenate(([0], word.view(np.int8), [0]))))
    return list(zip(edges[0::2].tolist(), edges[1::2].tolist(), strict=True))


def _layout(template: np.ndarray, plain: bool):
    """The columns of a layout's fields, or None when the layout is not a frame's:
    (stamp digit columns, fraction digits, channel (start, stop), ID columns, DLC digit
    columns or None, data digit-pair columns)."""
    runs = _runs(template)
    if len(runs) < 3 or _C_BAD in template:
        return None
    (a0, b0), (a1, b1), (a2, b2) = runs[:3]
    stamp = template[a0:b0]
    if b0 - a0 < 3 or stamp[0] != _C_OPEN or stamp[-1] != _C_CLOSE:
        return None
    inner = stamp[1:-1]
    dots = np.flatnonzero(inner == _C_DOT)
    if len(dots) > 1 or np.any((inner != _C_OTHER) & (inner != _C_DOT)):
        return None
    if len(dots) and (dots[0] == 0 or dots[0] == len(inner) - 1):
        return None
    cols = [a0 + 1 + j for j in range(len(inner)) if inner[j] == _C_OTHER]
    if len(cols) > 18:
        return None
    fraction = len(inner) - 1 - int(dots[0]) if len(dots) else 0
    if plain:
        if len(runs) < 4 or len(runs) - 4 > MAX_DATA or b2 - a2 > 8:
            return None
        a3, b3 = runs[3]
        bracket = template[a3:b3]
        if b3 - a3 not in (3, 4) or bracket[0] != _C_LBRACKET or bracket[-1] != _C_RBRACKET:
            return None
        if np.any(template[a2:b2] != _C_OTHER) or np.any(bracket[1:-1] != _C_OTHER):
            return None
        pairs = []
        for a, b in runs[4:]:
            if b - a != 2 or np.any(template[a:b] != _C_OTHER):
                return None
            pairs.append(a)
        return cols, fraction, (a1, b1), list(range(a2, b2)), list(range(a3 + 1, b3 - 1)), pairs
    if len(runs) != 3:
        return None
    hashes = np.flatnonzero(template[a2:b2] == _C_HASH)
    if len(hashes) != 1:
        return None
    at = a2 + int(hashes[0])
    digits = b2 - at - 1
    if not 1 <= at - a2 <= 8 or digits % 2 or digits > 2 * MAX_DATA:
        return None
    if np.any(template[at + 1 : b2] != _C_OTHER) or np.any(template[a2:at] != _C_OTHER):
        return None
    return cols, fraction, (a1, b1), list(range(a2, at)), None, list(range(at + 1, b2, 2))


def _by_layout(lines: np.ndarray, layout, plain: bool, names: dict[bytes, str]):
    """(good, t, ident, extended, dlc, data, count, channel) of lines of one layout (an (m, L)
    byte matrix); good False where a field's characters are not its digits."""
    cols, fraction, (c0, c1), id_cols, dlc_cols, pairs = layout
    digits = lines[:, cols] - np.uint8(48)
    good = np.all(digits < 10, axis=1)
    weights = np.int64(10) ** np.arange(len(cols) - 1, -1, -1, dtype=np.int64)
    value = digits.astype(np.int64) @ weights
    good &= value <= MAX_EXACT
    t = value / (10.0**fraction)
    hexes, valid = _hex_digits(lines[:, id_cols])
    good &= np.all(valid, axis=1)
    weights = np.int64(16) ** np.arange(len(id_cols) - 1, -1, -1, dtype=np.int64)
    ident = hexes.astype(np.int64) @ weights
    m = lines.shape[0]
    count = np.full(m, len(pairs), np.int64)
    if plain:
        d = _DIGIT[lines[:, dlc_cols]]
        good &= np.all(d != 255, axis=1)
        dlc = d.astype(np.int64) @ (np.int64(10) ** np.arange(len(dlc_cols) - 1, -1, -1))
    else:
        dlc = count
        if len(id_cols) == 8:
            good &= (ident & _CAN_ERR_FLAG) == 0  # error frames: the reference counts them
        ident = ident & 0x1FFFFFFF
    data = np.zeros((m, MAX_DATA), np.uint8)
    if pairs:
        a = pairs[0]
        if pairs == list(range(a, a + 2 * len(pairs), 2)):  # the -L form: one run of digits
            values, valid = _hex_digits(lines[:, a : a + 2 * len(pairs)])
            hi, lo = values[:, 0::2], values[:, 1::2]
        else:
            hi, valid_hi = _hex_digits(lines[:, pairs])
            lo, valid = _hex_digits(lines[:, [p + 1 for p in pairs]])
            valid &= valid_hi
        good &= np.all(valid, axis=1)
        data[:, : len(pairs)] = (hi << np.uint8(4)) | lo
    chan = np.ascontiguousarray(lines[:, c0:c1])
    good &= np.all((chan > 32) & (chan < 127), axis=1)  # printable, no space
    if len(chan) and np.all(chan == chan[0]):
        key = chan[0].tobytes()
        name = names.get(key)
        if name is None:
            name = names[key] = key.decode("ascii")
        channel = np.empty(m, object)
        channel[:] = name
    else:
        keys = chan.view(f"S{c1 - c0}").ravel()
        unique, inverse = np.unique(keys, return_inverse=True)
        table = np.empty(len(unique), object)
        for i, key in enumerate(unique.tolist()):
            key = key.ljust(c1 - c0, b"\0")  # numpy strips trailing zeros (none: printable)
            name = names.get(key)
            if name is None:
                name = names[key] = key.decode("ascii")
            table[i] = name
        channel = table[inverse.ravel()]
    extended = np.full(m, len(id_cols) > 3)
    return good, t, ident, extended, dlc, data, count, channel


def _parse_lines(buf, size, starts, ends, plain, names):
    """:func:`_fast_lines` of a block, the lines of a common layout first by columns."""
    n = len(starts)
    ok = np.zeros(n, bool)
    t = np.zeros(n)
    ident = np.zeros(n, np.int64)
    extended = np.zeros(n, bool)
    dlc = np.zeros(n, np.int64)
    data = np.zeros((n, MAX_DATA), np.uint8)
    count = np.zeros(n, np.int64)
    channel = np.empty(n, object)
    lengths = ends - starts
    order = np.argsort(lengths, kind="stable")
    bounds = np.flatnonzero(np.diff(lengths[order])) + 1
    for group in np.split(order, bounds):
        size_l = int(lengths[group[0]]) if len(group) else 0
        if size_l == 0:
            continue
        lines = _window(buf, starts[group], size_l)
        todo = np.ones(len(group), bool)
        for _ in range(TEMPLATES_PER_LENGTH):
            left = np.flatnonzero(todo)
            if len(left) == 0:
                break
            first = lines[left[0]]
            template = _CLASS[first]
            layout = _layout(template, plain)
            # the lines with the template's separators in the same columns (their other
            # columns, the fields, are checked digit by digit in _by_layout)
            separators = np.flatnonzero(template != _C_OTHER)
            sub = lines if len(left) == len(group) else lines[left]
            match = left[np.all(sub[:, separators] == first[separators], axis=1)]
            todo[match] = False
            if layout is None:
                continue
            whole = len(match) == n  # one layout for the whole block (the common case)
            good, *fields = _by_layout(lines if whole else lines[match], layout, plain, names)
            if whole and good.all():
                return (good, *fields)  # already in line order: nothing to place
            rows = group[match[good]]
            ok[rows] = True
            for out, values in zip(
                (t, ident, extended, dlc, data, count, channel), fields, strict=True
            ):
                out[rows] = values[good]
        # the rest of the group (other layouts, digits that are not) the token way
        ok_rest = group[~ok[group]]
        if len(ok_rest) == 0:
            continue
        ok_rest.sort()
        fast = _fast_lines(buf, size, starts[ok_rest], ends[ok_rest], plain, names)
        for out, values in zip(
            (ok, t, ident, extended, dlc, data, count, channel), fast, strict=True
        ):
            out[ok_rest] = values
    return ok, t, ident, extended, dlc, data, count, channel


def candump_blocks(stream, form, plain: bool) -> Iterator[pd.DataFrame]:
    """The frames tables of a candump log in chunks, for ``form`` (``canlogs._CandumpL`` or
    ``_CandumpPlain``, whose ``parse`` takes the lines off the fast way); the warnings go to
    ``stream._read_warnings`` as the line loop put them."""
    path = stream.path
    limit = stream.chunk_frames or 0
    malformed: list[tuple[int, str]] = []
    names: dict[bytes, str] = {}
    slow_names: dict[str, str] = {}
    cut = None
    line_number = 0
    position = 0  # byte offset of the block (as the line loop counted it)
    last = None
    pending: list[Parsed] = []
    held = 0
    for raw, at_end in _blocks(path, plain, block_bytes(stream.chunk_frames)):
        size = len(raw)
        buf = np.frombuffer(raw + bytes(PAD), np.uint8)
        starts, ends, nexts = _line_bounds(buf[:size], plain)
        if at_end and len(starts):
            # the last piece: cut short when it has no line end (blank or not: a cut in a
            # line's leading spaces loses the record as surely as one in its digits)
            tail = raw[starts[-1] :]
            if tail and not tail.endswith((b"\n", b"\r")):
                cut_line = line_number + len(starts)
                cut_offset = position + _text_size(raw[: starts[-1]], plain)
                cut = f"line {cut_line}, byte {cut_offset}"
                starts, ends, nexts = starts[:-1], ends[:-1], nexts[:-1]
        fast = _parse_lines(buf, size, starts, ends, plain, names)
        lines = _Lines(raw, starts, ends, nexts, line_number)
        extra = _slow_lines(lines, fast[0], plain, form, stream, malformed)
        line_number += len(starts)
        position += _text_size(raw, plain) if not at_end else 0
        part = _block_part(fast, extra, names, slow_names)
        if part is None:
            continue
        last = float(part.t[-1])
        pending.append(part)
        held += len(part)
        if limit and held > limit:
            joined = Parsed.join(pending)
            yield from _full_chunks(joined, limit)
            pending = [joined]
            held = len(joined)
    if pending:
        joined = Parsed.join(pending)
        if len(joined):
            if limit:
                yield from _full_chunks(joined, limit)
            if len(joined):
                yield joined.table()
    warnings = form.warnings(path, malformed)
    if cut is not None:
        warnings.append(truncated_message(path, cut, last))
    stream._read_warnings += warnings


@dataclass(frozen=True)
class _Lines:
    """The lines of one block: its bytes, each line's start, end (before the line end) and
    the next line's start, and the number of the lines before the block."""

    raw: bytes
    starts: np.ndarray
    ends: np.ndarray
    nexts: np.ndarray
    before: int


def _slow_lines(lines: _Lines, ok: np.ndarray, plain: bool, form, stream, malformed) -> dict:
    """The lines the fast way did not take, parsed one by one: ``{line index: frame values}``;
    malformed lines are recorded in ``malformed`` (an error under ``stream.strict``)."""
    extra = {}
    for i in np.flatnonzero(~ok & (lines.ends > lines.starts)).tolist():
        line_raw = lines.raw[lines.starts[i] : lines.nexts[i]]
        line = line_raw if not plain else line_raw.decode("utf-8", "replace")
        if not line.strip():
            continue
        parsed = form.parse(line)
        if parsed is None:
            continue
        if hasattr(parsed, "reason"):  # canlogs._Malformed
            number = lines.before + i + 1
            if stream.strict:
                text = line if plain else line.decode("utf-8", "replace")
                quoted = f": {text.strip()[:80]!r}" if parsed.quote else ""
                raise MalformedLineError(f"{stream.path}, line {number}: {parsed.reason}{quoted}")
            malformed.append((number, parsed.reason))
            continue
        extra[i] = parsed
    return extra


def _block_part(fast, extra: dict, names: dict, slow_names: dict, copy=False) -> Parsed | None:
    """One block's frames, the fast way's and the slow lines' in line order (None: none);
    ``copy``: the fast way's arrays are to be reused (the part holds copies, never views)."""
    ok, t, ident, extended, dlc, data, count, channel = fast
    if len(ok) and ok.all() and not extra:  # every line a frame of the fast way: no selection
        rows = slice(None)
        payload = bytes_objects(data, count)
        if copy:
            t, ident, extended, dlc, count = (a.copy() for a in (t, ident, extended, dlc, count))
    else:
        frame = ok.copy()
        frame[list(extra)] = True
        rows = np.flatnonzero(frame)
        if len(rows) == 0:
            return None
        fast_rows = ok[rows]
        payload = np.empty(len(rows), object)
        fr = rows[fast_rows]
        payload[np.flatnonzero(fast_rows)] = bytes_objects(data[fr], count[fr])
    lengths = count[rows]
    part = Parsed(
        {
            "time_s": t[rows],
            "arbitration_id": ident[rows],
            "is_extended": extended[rows],
            "dlc": dlc[rows],
            "data": payload,
            "channel": channel[rows],
            "lengths": lengths,
        },
        {id(name): name for name in names.values()},
    )
    if extra:
        where = np.searchsorted(rows, np.fromiter(extra, np.int64, len(extra)))
        c = part.columns
        for j, values in zip(where.tolist(), extra.values(), strict=True):
            ft, fid, fext, fdlc, fdata, fch = values
            c["time_s"][j], c["arbitration_id"][j], c["is_extended"][j] = ft, fid, fext
            fch = slow_names.setdefault(fch, fch)  # one object per name, as the fast way
            c["dlc"][j], c["data"][j], c["channel"][j] = fdlc, fdata, fch
            lengths[j] = len(fdata)
            part.names[id(fch)] = fch
    return part


def _full_chunks(joined: Parsed, limit: int) -> Iterator[pd.DataFrame]:
    """The complete chunks of ``limit`` frames at the head of ``joined`` (taken off it)."""
    while True:
        stop = _chunk_end(joined.t, limit)
        if stop is None:
            return
        yield joined.take(stop).table()


def _chunk_end(t: np.ndarray, limit: int) -> int | None:
    """Where :class:`FrameBatch` ends a chunk of ``t``: the first frame at or after ``limit``
    frames whose time differs from the one before (None: not within ``t``)."""
    if len(t) <= limit:
        return None
    change = np.flatnonzero(t[limit:] != t[limit - 1 : -1])
    return None if len(change) == 0 else limit + int(change[0])


def _text_size(raw: bytes, plain: bool) -> int:
    """Bytes of ``raw`` as the line loop counted them: the bytes themselves, or in a plain
    (text-mode) file the size of its UTF-8 text with undecodable bytes replaced."""
    if not plain or raw.isascii():
        return len(raw)
    return len(raw.decode("utf-8", "replace").encode("utf-8", "replace"))
