"""Compiled single-pass line parsers of the CAN text logs (issue 29; driven by
:mod:`ingest.textblocks`, their formats in :mod:`ingest.textforms`): one loop over a
block's bytes finds the lines, and one over each line its fields, checked byte by byte against
the plain data frame of its format and converted into preallocated arrays. A line that is not of
that shape is flagged (``ok`` False) and goes the reference way, exactly as from the numpy
parsers, whose rules these follow one for one (``textforms.AscForm.fast_rows`` …).

This module imports numba: :mod:`ingest.textforms` imports it only when it parses a block of a
large file (:data:`ingest.textblocks.COMPILED_MIN_BYTES`), so a small log never loads numba.

Timestamps are ``float(token)`` bit for bit: a ``D.F`` token of at most 18 digits whose integer
``DF`` is at most 2**53 is that integer (an exact double) divided by ``10**len(F)`` (an exact
double up to 10**22), and one IEEE division is correctly rounded, as ``float`` is; other tokens
are not of the fast shape.
"""

from __future__ import annotations

import numpy as np
from numba import njit

MAX_DATA = 8
MAX_STAMP = 24
MAX_EXACT = 2**53
_SPACE, _COMMA, _NL, _CR = 32, 44, 10, 13

# tables compiled into the kernels (numba freezes global arrays as constants)
POW10 = np.array([10.0**k for k in range(23)])
HEX = np.full(256, 255, np.uint8)
for _i, _c in enumerate(b"0123456789abcdef"):
    HEX[_c] = _i
for _i, _c in enumerate(b"ABCDEF"):
    HEX[_c] = 10 + _i
B64 = np.full(256, 255, np.uint8)
for _i, _c in enumerate(b"ABCDEFGHIJKLMNOPQRSTUVWXYZabcdefghijklmnopqrstuvwxyz0123456789+/"):
    B64[_c] = _i

_JIT = {"cache": True, "nogil": True}


@njit(**_JIT)
def _finish(buf, i, lone_cr):
    """(content end, next start, printable, lone) of the rest of a line from ``i``: it ends at a
    line feed, and with ``lone_cr`` also at a carriage return not followed by one, as
    ``canblocks._line_bounds`` ends lines; the content is without the \\n, \\r\\n or lone \\r;
    printable: space to ~ only; lone: a lone carriage return met (without ``lone_cr``: the block
    is to be read again with it)."""
    size = len(buf)
    good = True
    lone = False
    while i < size:
        c = buf[i]
        if c >= 32 and c <= 126:
            i += 1
            continue
        if c == _NL:
            return i, i + 1, good, lone
        if c == _CR:
            if i + 1 < size and buf[i + 1] == _NL:
                return i, i + 2, good, lone
            if lone_cr:
                return i, i + 1, good, lone
            lone = True
        good = False
        i += 1
    return size, size, good, lone


@njit(**_JIT)
def _word(buf, i):
    """(start, end) of the next space-separated token from ``i``: spaces skipped, then the
    printable non-spaces (start == end: none before the line's end or a control byte)."""
    size = len(buf)
    while i < size and buf[i] == _SPACE:
        i += 1
    a = i
    while i < size and buf[i] > 32 and buf[i] <= 126:
        i += 1
    return a, i


@njit(**_JIT)
def _skip(buf, i):
    """The first non-space from ``i``."""
    size = len(buf)
    while i < size and buf[i] == _SPACE:
        i += 1
    return i


@njit(**_JIT)
def _field(buf, i):
    """End of the comma-separated field from ``i``: the next comma or control byte."""
    size = len(buf)
    while i < size:
        c = buf[i]
        if c == _COMMA or c < 32 or c > 126:
            return i
        i += 1
    return i


@njit(**_JIT)
def _ends(buf, i, sep):
    """Whether a token ends at ``i``: at a comma (``sep`` comma), or (space) at a space, a
    control byte or the block's end."""
    if sep == _COMMA:
        return i < len(buf) and buf[i] == _COMMA
    return i >= len(buf) or buf[i] <= 32 or buf[i] > 126


@njit(**_JIT)
def _decimal_at(buf, s, dot_required, sep):
    """(ok, value, end) of a ``\\d+(\\.\\d+)?`` token from ``s`` (``dot_required``:
    ``\\d+\\.\\d+``) ending at a ``sep`` (:func:`_ends`), of at most 18 digits and integer at
    most 2**53: ``float(token)`` exactly, read in the one pass that finds its end."""
    size = len(buf)
    i = s
    dot = -1
    value = np.int64(0)
    while i < size:
        d = np.int64(buf[i]) - 48
        if d >= 0 and d <= 9:
            if i - s > 19:
                return False, 0.0, i  # too long (18 digits and a dot at most)
            value = value * 10 + d
        elif d == -2 and dot < 0:  # the dot
            dot = i - s
        else:
            break
        i += 1
    if not _ends(buf, i, sep):
        return False, 0.0, i
    length = i - s
    if length < 1:
        return False, 0.0, i
    if dot < 0:
        if dot_required:
            return False, 0.0, i
    elif dot == 0 or dot > length - 2:
        return False, 0.0, i
    if (length if dot < 0 else length - 1) > 18 or value > MAX_EXACT:
        return False, 0.0, i
    if dot < 0:
        return True, value / 1.0, i
    return True, value / POW10[length - 1 - dot], i


@njit(**_JIT)
def _hex_at(buf, s):
    """(digits, value, end) of the run of at most 9 hexadecimal digits from ``s`` (the caller
    checks what ends it)."""
    size = len(buf)
    i = s
    value = 0
    while i < size and i - s < 9:
        d = HEX[buf[i]]
        if d == 255:
            break
        value = value * 16 + np.int64(d)
        i += 1
    return i - s, value, i


@njit(**_JIT)
def _pairs_at(buf, i, count):
    """(ok, end, data word) of ``count`` space-separated tokens from ``i`` of two hexadecimal
    digits each, the bytes in a word (little-endian: byte j at bits 8j)."""
    size = len(buf)
    word = np.uint64(0)
    for j in range(count):
        while i < size and buf[i] == _SPACE:
            i += 1
        if i + 1 >= size:
            return False, i, word
        hi = HEX[buf[i]]
        lo = HEX[buf[i + 1]]
        if hi == 255 or lo == 255 or not _ends(buf, i + 2, _SPACE):
            return False, i, word
        word |= np.uint64((np.int64(hi) << 4) | np.int64(lo)) << np.uint64(8 * j)
        i += 2
    return True, i, word


@njit(**_JIT)
def _uint(buf, s, e, most):
    """(ok, value) of a token of 1 to ``most`` decimal digits."""
    size = e - s
    if size < 1 or size > most:
        return False, 0
    value = 0
    for i in range(s, e):
        d = np.int64(buf[i]) - 48
        if d < 0 or d > 9:
            return False, 0
        value = value * 10 + d
    return True, value


@njit(**_JIT)
def _is(buf, s, e, a, b):
    """Whether the token is the one or two characters ``a`` ``b`` (b < 0: one)."""
    if b < 0:
        return e - s == 1 and buf[s] == a
    return e - s == 2 and buf[s] == a and buf[s + 1] == b


@njit(**_JIT)
def _pair(buf, a, b):
    """Value of a token of two hexadecimal digits (-1: not)."""
    if b - a != 2:
        return -1
    hi = HEX[buf[a]]
    lo = HEX[buf[a + 1]]
    if hi == 255 or lo == 255:
        return -1
    return (np.int64(hi) << 4) | np.int64(lo)


@njit(**_JIT)
def _base64(buf, s, e):
    """(bytes, data word) of a base64 token as ``base64.b64decode`` gives them (bytes -1: not of
    the fast shape: length a multiple of 4 up to 12, ``=`` only as the last one or two
    characters)."""
    size = e - s
    word = np.uint64(0)
    if size % 4 != 0 or size > 12:
        return -1, word
    if size == 0:
        return 0, word
    pad = 0
    if buf[e - 1] == 61:
        pad = 1
        if buf[e - 2] == 61:
            pad = 2
    got = 3 * size // 4 - pad
    if got > MAX_DATA:
        return -1, word
    body = e - pad
    k = 0
    for g in range(s, e, 4):
        group = 0
        for i in range(g, g + 4):
            v = np.int64(B64[buf[i]]) if i < body else 0
            if v > 63:
                return -1, word
            group = (group << 6) | v
        stop = min(3, got - k)
        for j in range(stop):
            byte = (group >> (16 - 8 * j)) & 255
            word |= np.uint64(byte) << np.uint64(8 * (k + j))
        k += 3
    return got, word


@njit(**_JIT)
def lines(buf, lone_cr, bounds):
    """The bounds of the lines of ``buf`` only (as the scanners find them); returns their
    number and whether a lone carriage return was met."""
    size = len(buf)
    p = 0
    row = -1
    lone_seen = False
    while p < size or row < 0:
        row += 1
        e, nxt, _, lone = _finish(buf, p, lone_cr)
        lone_seen |= lone
        bounds[0, row], bounds[1, row], bounds[2, row] = p, e, nxt
        p = nxt
    return row + 1, lone_seen


@njit(**_JIT)
def _store(row, bounds, values, t, data, printable, line, ends):
    """A line's bounds and values (``line``: ok, stamp, identifier, extended, DLC, bytes,
    channel, data word; a frame if ok and the line ``printable``) into the arrays; ``ends``:
    its start, content end and next start."""
    ok, stamp, ident, ext, dlc, count, channel, word = line
    bounds[0, row], bounds[1, row], bounds[2, row] = ends
    ok = ok if printable else 0
    values[0, row] = ok
    if ok:
        t[row] = stamp
        values[1, row] = ident
        values[2, row] = ext
        values[3, row] = dlc
        values[4, row] = count
        values[5, row] = channel
        data[row] = word


@njit(**_JIT)
def asc_lines(buf, lone_cr, bounds, values, t, data):
    """ASC: ``t channel ID[x] Rx|Tx d DLC b0 … b(DLC-1) [anything]``, DLC 0-8. Returns the
    number of lines (their bounds in ``bounds``, ``values[0]`` 1 where a line is a frame, its
    data bytes in ``data``: one word a line, little-endian) and whether a lone carriage return
    was met (:func:`_finish`)."""
    size = len(buf)
    p = 0
    row = -1
    lone_seen = False
    while p < size or row < 0:
        row += 1
        rest, line = _asc_line(buf, p)
        e, nxt, good, lone = _finish(buf, rest, lone_cr)
        lone_seen |= lone
        _store(row, bounds, values, t, data, good, line, (p, e, nxt))
        p = nxt
    return row + 1, lone_seen


_NO_LINE = (0, 0.0, 0, 0, 0, 0, 0, np.uint64(0))


@njit(**_JIT)
def _asc_line(buf, p):
    """(where its rest starts, the line's values (:func:`_store`)): ok 1 if the line from
    ``p`` is of the fast shape (its rest still to be checked by :func:`_finish`)."""
    good, stamp, b = _decimal_at(buf, _skip(buf, p), True, _SPACE)
    if not good:
        return p, _NO_LINE
    a, b = _word(buf, b)
    good, ch = _uint(buf, a, b, 3)
    if not good:
        return p, _NO_LINE
    digits, value, b = _hex_at(buf, _skip(buf, b))
    ext = b < len(buf) and (buf[b] | 32) == 120  # x or X
    if digits < 1 or digits > 8 or not _ends(buf, b + ext, _SPACE):
        return p, _NO_LINE
    a, b = _word(buf, b + ext)
    first = buf[a] | 32 if b > a else 0
    if b - a != 2 or (first != 114 and first != 116) or (buf[a + 1] | 32) != 120:
        return p, _NO_LINE  # rx, tx in any case
    a, b = _word(buf, b)
    if not (_is(buf, a, b, 100, -1) or _is(buf, a, b, 68, -1)):
        return p, _NO_LINE  # d or D
    a, b = _word(buf, b)
    good, length = _uint(buf, a, b, 1)
    if not good or length > MAX_DATA:
        return p, _NO_LINE
    good, b, word = _pairs_at(buf, b, length)
    if not good:
        return p, _NO_LINE
    return b, (1, stamp, value, int(ext), length, length, ch - 1, word)


@njit(**_JIT)
def trc_lines(buf, lone_cr, bounds, values, t, data, roles, start):
    """TRC by the column ``roles`` (of each token before the data, as
    :data:`ingest.textforms.TRC_ROLES` numbers them; the last two entries: 1 for a 2.x file, 1
    when ``start`` is added to the times): data frames (2.x type ``DT``, 1.1/1.3 ``Rx``/``Tx``)
    with 0-8 data bytes of two digits each."""
    size = len(buf)
    p = 0
    row = -1
    lone_seen = False
    while p < size or row < 0:
        row += 1
        rest, line = _trc_line(buf, p, roles, start)
        e, nxt, good, lone = _finish(buf, rest, lone_cr)
        lone_seen |= lone
        _store(row, bounds, values, t, data, good, line, (p, e, nxt))
        p = nxt
    return row + 1, lone_seen


@njit(**_JIT)
def _trc_line(buf, p, roles, start):
    """(where its rest starts, the line's values (:func:`_store`)): ok 1 if the line from
    ``p`` is of the fast shape (its rest still to be checked by :func:`_finish`)."""
    columns = len(roles) - 2
    v2 = roles[columns] == 1
    stamp, ch, value, width, length = 0.0, 1, 0, 0, 0
    b = p
    for k in range(columns):
        a, b = _word(buf, b)
        if a == b:
            return p, _NO_LINE
        role = roles[k]
        if role == 1:  # the audit: the first token is a message number ("1" or "1)")
            good, _ = _uint(buf, a, b - 1 if buf[b - 1] == 41 else b, 10)
        elif role == 2:
            good, stamp, _ = _decimal_at(buf, a, False, _SPACE)
            stamp = stamp / 1000.0
            if roles[columns + 1] == 1:
                stamp = stamp + start
        elif role == 3:
            good = _is(buf, a, b, 68, 84)  # DT
        elif role == 4:
            good = _is(buf, a, b, 82, 120) or _is(buf, a, b, 84, 120)  # Rx, Tx
        elif role == 5:
            good, ch = _uint(buf, a, b, 3)
        elif role == 6:
            width, value, end = _hex_at(buf, a)
            good = end == b and 1 <= width <= 8
            good = good and (v2 or width != 8 or value != 0xFFFFFFFF)  # 1.0: bus information
        elif role == 7:
            good, length = _uint(buf, a, b, 1)
            good = good and length <= MAX_DATA
        else:
            good = True
        if not good:
            return p, _NO_LINE
    got = 0
    word = np.uint64(0)
    if v2 and length > 0:
        # all the tokens after the last column are the data (bytearray.fromhex)
        while True:
            a, c = _word(buf, b)
            if a == c:
                break
            byte = _pair(buf, a, c)
            if byte < 0 or got == MAX_DATA:
                return p, _NO_LINE
            word |= np.uint64(byte) << np.uint64(8 * got)
            got += 1
            b = c
        if got == 0:
            return p, _NO_LINE
    elif not v2:
        good, b, word = _pairs_at(buf, b, length)
        if not good:
            return p, _NO_LINE
        got = length
        if length == 0:
            a, c = _word(buf, b)
            if a != c:
                return p, _NO_LINE  # "RTR" and the like
    return b, (1, stamp, value, int(width > 4), length, got, ch, word)


@njit(**_JIT)
def csv_lines(buf, lone_cr, bounds, values, t, data):
    """python-can CSV: ``t,ID,0|1,0,0,DLC,base64`` (t ``D.F`` or ``D``, ID ``0x``-hex)."""
    size = len(buf)
    p = 0
    row = -1
    lone_seen = False
    while p < size or row < 0:
        row += 1
        rest, line = _csv_line(buf, p)
        e, nxt, good, lone = _finish(buf, rest, lone_cr)
        lone_seen |= lone
        _store(row, bounds, values, t, data, good, line, (p, e, nxt))
        p = nxt
    return row + 1, lone_seen


@njit(**_JIT)
def _csv_line(buf, p):
    """(where its rest starts, the line's values (:func:`_store`)): ok 1 if the line from
    ``p`` is of the fast shape (its end still to be checked by :func:`_finish`)."""
    size = len(buf)
    good, stamp, b = _decimal_at(buf, p, False, _COMMA)
    if not good:
        return p, _NO_LINE
    a = b + 1
    if a + 2 < size and buf[a] == 48 and buf[a + 1] == 120:  # 0x (before 1 digit or more)
        a += 2
    digits, value, b = _hex_at(buf, a)
    if digits < 1 or digits > 8 or not _ends(buf, b, _COMMA):
        return p, _NO_LINE
    # extended 0|1, remote 0, error 0 (the reference counts the others)
    if b + 6 >= size or (buf[b + 1] != 48 and buf[b + 1] != 49) or buf[b + 2] != _COMMA:
        return p, _NO_LINE
    ext = int(buf[b + 1] == 49)
    if buf[b + 3] != 48 or buf[b + 4] != _COMMA or buf[b + 5] != 48 or buf[b + 6] != _COMMA:
        return p, _NO_LINE
    a = b + 7
    b = _field(buf, a)
    if b >= size or buf[b] != _COMMA:
        return p, _NO_LINE
    good, length = _uint(buf, a, b, 2)
    if not good:
        return p, _NO_LINE
    a = b + 1
    b = _field(buf, a)
    if b < size and buf[b] == _COMMA:
        return p, _NO_LINE  # an eighth field
    got, word = _base64(buf, a, b)
    if got < 0:
        return p, _NO_LINE
    return b, (1, stamp, value, ext, length, got, 0, word)
