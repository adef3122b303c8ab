"""Compiled single-pass line parsers of :mod:`ingest.textblocks` (issue 29): one loop over a
block's bytes finds the lines, and one over each line its fields, checked byte by byte against
the plain data frame of its format and converted into preallocated arrays. A line that is not of
that shape is flagged (``ok`` False) and goes the reference way, exactly as from the numpy
parsers, whose rules these follow one for one (``textblocks.AscForm.fast_rows`` …).

This module imports numba: :mod:`ingest.textblocks` imports it only when it parses a block of a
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
def terminators(buf):
    """(line feeds, lone carriage returns) of the block: its lines end at the line feeds and,
    when it has a lone carriage return (one not followed by a line feed), at those too."""
    size = len(buf)
    n_nl = 0
    n_cr = 0
    n_crlf = 0
    for i in range(size - 1):
        c = buf[i]
        n_nl += c == _NL
        n_cr += c == _CR
        n_crlf += (c == _CR) & (buf[i + 1] == _NL)
    if size:
        n_nl += buf[size - 1] == _NL
        n_cr += buf[size - 1] == _CR
    return n_nl, n_cr - n_crlf


@njit(**_JIT)
def _finish(buf, i, lone_cr):
    """(content end, next start, printable) of the rest of a line from ``i``: it ends at a line
    feed, and with ``lone_cr`` also at a carriage return not followed by one, as
    ``canblocks._line_bounds`` ends lines; the content is without the \\n, \\r\\n or lone \\r;
    printable: space to ~ only."""
    size = len(buf)
    good = True
    while i < size:
        c = buf[i]
        if c >= 32 and c <= 126:
            i += 1
            continue
        if c == _NL:
            return i, i + 1, good
        if c == _CR:
            if i + 1 < size and buf[i + 1] == _NL:
                return i, i + 2, good
            if lone_cr:
                return i, i + 1, good
        good = False
        i += 1
    return size, size, good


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
def _decimal(buf, s, e, dot_required, pow10):
    """(ok, value) of a ``\\d+(\\.\\d+)?`` token (``dot_required``: ``\\d+\\.\\d+``) of at most
    18 digits and integer at most 2**53, ``float(token)`` exactly."""
    size = e - s
    if size < 1 or size > MAX_STAMP:
        return False, 0.0
    dot = -1
    value = np.int64(0)
    for i in range(s, e):
        c = buf[i]
        if c == 46 and dot < 0:
            dot = i - s
            continue
        d = np.int64(c) - 48
        if d < 0 or d > 9:
            return False, 0.0
        value = value * 10 + d
    if dot < 0:
        if dot_required:
            return False, 0.0
    elif dot == 0 or dot > size - 2:
        return False, 0.0
    if (size if dot < 0 else size - 1) > 18:
        return False, 0.0
    if value > MAX_EXACT:
        return False, 0.0
    if dot < 0:
        return True, value / 1.0
    return True, value / pow10[size - 1 - dot]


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
def _hexint(buf, s, e, hexv):
    """(ok, value) of a token of 1 to 8 hexadecimal digits."""
    size = e - s
    if size < 1 or size > 8:
        return False, 0
    value = 0
    for i in range(s, e):
        d = hexv[buf[i]]
        if d == 255:
            return False, 0
        value = value * 16 + np.int64(d)
    return True, value


@njit(**_JIT)
def _is(buf, s, e, a, b):
    """Whether the token is the one or two characters ``a`` ``b`` (b < 0: one)."""
    if b < 0:
        return e - s == 1 and buf[s] == a
    return e - s == 2 and buf[s] == a and buf[s + 1] == b


@njit(**_JIT)
def _pair(buf, a, b, hexv):
    """Value of a token of two hexadecimal digits (-1: not)."""
    if b - a != 2:
        return -1
    hi = hexv[buf[a]]
    lo = hexv[buf[a + 1]]
    if hi == 255 or lo == 255:
        return -1
    return (np.int64(hi) << 4) | np.int64(lo)


@njit(**_JIT)
def asc_lines(buf, lone_cr, bounds, values, t, data, tables):
    """ASC: ``t channel ID[x] Rx|Tx d DLC b0 … b(DLC-1) [anything]``, DLC 0-8. Returns the
    number of lines (their bounds in ``bounds``, ``values[0]`` 1 where a line is a frame)."""
    pow10, hexv, _ = tables
    size = len(buf)
    p = 0
    row = -1
    while p < size or row < 0:
        row += 1
        values[0, row] = _asc_line(buf, p, row, values, t, data, pow10, hexv)
        e, nxt, good = _finish(buf, values[6, row], lone_cr)
        if not good:
            values[0, row] = 0
        bounds[0, row], bounds[1, row], bounds[2, row] = p, e, nxt
        p = nxt
    return row + 1


@njit(**_JIT)
def _asc_line(buf, p, row, values, t, data, pow10, hexv):
    """1 and the frame's values if the line from ``p`` is of the fast shape (its rest from
    ``values[6, row]`` still to be checked by :func:`_finish`), else 0."""
    values[6, row] = p
    a, b = _word(buf, p)
    good, stamp = _decimal(buf, a, b, True, pow10)
    if not good:
        return 0
    a, b = _word(buf, b)
    good, ch = _uint(buf, a, b, 3)
    if not good:
        return 0
    a, b = _word(buf, b)
    ext = b - a > 1 and (buf[b - 1] | 32) == 120  # x or X
    good, value = _hexint(buf, a, b - 1 if ext else b, hexv)
    if not good:
        return 0
    a, b = _word(buf, b)
    first = buf[a] | 32 if b > a else 0
    if b - a != 2 or (first != 114 and first != 116) or (buf[a + 1] | 32) != 120:
        return 0  # rx, tx in any case
    a, b = _word(buf, b)
    if not (_is(buf, a, b, 100, -1) or _is(buf, a, b, 68, -1)):
        return 0  # d or D
    a, b = _word(buf, b)
    good, length = _uint(buf, a, b, 1)
    if not good or length > MAX_DATA:
        return 0
    for j in range(length):
        a, b = _word(buf, b)
        byte = _pair(buf, a, b, hexv)
        if byte < 0:
            return 0
        data[row, j] = byte
    values[6, row] = b
    t[row] = stamp
    values[1, row] = value
    values[2, row] = ext
    values[3, row] = length
    values[4, row] = length
    values[5, row] = ch - 1
    return 1


@njit(**_JIT)
def trc_lines(buf, lone_cr, bounds, values, t, data, tables, roles, start):
    """TRC by the column ``roles`` (of each token before the data, as
    :data:`ingest.textblocks.TRC_ROLES` numbers them; the last two entries: 1 for a 2.x file, 1
    when ``start`` is added to the times): data frames (2.x type ``DT``, 1.1/1.3 ``Rx``/``Tx``)
    with 0-8 data bytes of two digits each."""
    pow10, hexv, _ = tables
    size = len(buf)
    p = 0
    row = -1
    while p < size or row < 0:
        row += 1
        values[0, row] = _trc_line(buf, p, row, values, t, data, pow10, hexv, roles, start)
        e, nxt, good = _finish(buf, values[6, row], lone_cr)
        if not good:
            values[0, row] = 0
        bounds[0, row], bounds[1, row], bounds[2, row] = p, e, nxt
        p = nxt
    return row + 1


@njit(**_JIT)
def _trc_line(buf, p, row, values, t, data, pow10, hexv, roles, start):
    """1 and the frame's values if the line from ``p`` is of the fast shape (its rest from
    ``values[6, row]`` still to be checked by :func:`_finish`), else 0."""
    values[6, row] = p
    columns = len(roles) - 2
    v2 = roles[columns] == 1
    stamp, ch, value, width, length = 0.0, 1, 0, 0, 0
    b = p
    for k in range(columns):
        a, b = _word(buf, b)
        if a == b:
            return 0
        role = roles[k]
        if role == 1:  # the audit: the first token is a message number ("1" or "1)")
            good, _ = _uint(buf, a, b - 1 if buf[b - 1] == 41 else b, 10)
        elif role == 2:
            good, stamp = _decimal(buf, a, b, False, pow10)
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
            width = b - a
            good, value = _hexint(buf, a, b, hexv)
            if not v2 and width == 8 and value == 0xFFFFFFFF:
                return 0  # 1.0: bus information
        elif role == 7:
            good, length = _uint(buf, a, b, 1)
            good = good and length <= MAX_DATA
        else:
            good = True
        if not good:
            return 0
    got = 0
    if v2 and length > 0:
        # all the tokens after the last column are the data (bytearray.fromhex)
        while True:
            a, c = _word(buf, b)
            if a == c:
                break
            byte = _pair(buf, a, c, hexv)
            if byte < 0 or got == MAX_DATA:
                return 0
            data[row, got] = byte
            got += 1
            b = c
        if got == 0:
            return 0
    elif not v2:
        for j in range(length):
            a, b = _word(buf, b)
            byte = _pair(buf, a, b, hexv)
            if byte < 0:
                return 0
            data[row, j] = byte
        got = length
        if length == 0:
            a, c = _word(buf, b)
            if a != c:
                return 0  # "RTR" and the like
    values[6, row] = b
    t[row] = stamp
    values[1, row] = value
    values[2, row] = width > 4
    values[3, row] = length
    values[4, row] = got
    values[5, row] = ch
    return 1


@njit(**_JIT)
def _base64(buf, s, e, data, row, b64):
    """Bytes of a base64 token as ``base64.b64decode`` gives them (-1: not of the fast shape:
    length a multiple of 4 up to 12, ``=`` only as the last one or two characters)."""
    size = e - s
    if size % 4 != 0 or size > 12:
        return -1
    if size == 0:
        return 0
    pad = 0
    if buf[e - 1] == 61:
        pad = 1
        if buf[e - 2] == 61:
            pad = 2
    got = 3 * size // 4 - pad
    if got > MAX_DATA:
        return -1
    k = 0
    for g in range(s, e, 4):
        word = 0
        for j in range(4):
            i = g + j
            v = 0
            if i < e - pad:
                v = b64[buf[i]]
                if v == 255:
                    return -1
            word = (word << 6) | v
        for j in range(3):
            if k < got:
                data[row, k] = (word >> (16 - 8 * j)) & 255
            k += 1
    return got


@njit(**_JIT)
def csv_lines(buf, lone_cr, bounds, values, t, data, tables):
    """python-can CSV: ``t,ID,0|1,0,0,DLC,base64`` (t ``D.F`` or ``D``, ID ``0x``-hex)."""
    pow10, hexv, b64 = tables
    size = len(buf)
    p = 0
    row = -1
    while p < size or row < 0:
        row += 1
        values[0, row] = _csv_line(buf, p, row, values, t, data, pow10, hexv, b64)
        e, nxt, good = _finish(buf, values[6, row], lone_cr)
        if not good:
            values[0, row] = 0
        bounds[0, row], bounds[1, row], bounds[2, row] = p, e, nxt
        p = nxt
    return row + 1


@njit(**_JIT)
def _csv_line(buf, p, row, values, t, data, pow10, hexv, b64):
    """1 and the frame's values if the line from ``p`` is of the fast shape (its end from
    ``values[6, row]`` still to be checked by :func:`_finish`), else 0."""
    values[6, row] = p
    size = len(buf)
    a = p
    b = _field(buf, a)
    if b >= size or buf[b] != _COMMA:
        return 0
    good, stamp = _decimal(buf, a, b, False, pow10)
    if not good:
        return 0
    a = b + 1
    b = _field(buf, a)
    if b >= size or buf[b] != _COMMA:
        return 0
    if b - a > 2 and buf[a] == 48 and buf[a + 1] == 120:  # 0x
        good, value = _hexint(buf, a + 2, b, hexv)
    else:
        good, value = _hexint(buf, a, b, hexv)
    if not good:
        return 0
    # extended 0|1, remote 0, error 0 (the reference counts the others)
    if b + 6 >= size or (buf[b + 1] != 48 and buf[b + 1] != 49) or buf[b + 2] != _COMMA:
        return 0
    ext = buf[b + 1] == 49
    if buf[b + 3] != 48 or buf[b + 4] != _COMMA or buf[b + 5] != 48 or buf[b + 6] != _COMMA:
        return 0
    a = b + 7
    b = _field(buf, a)
    if b >= size or buf[b] != _COMMA:
        return 0
    good, length = _uint(buf, a, b, 2)
    if not good:
        return 0
    a = b + 1
    b = _field(buf, a)
    if b < size and buf[b] == _COMMA:
        return 0  # an eighth field
    got = _base64(buf, a, b, data, row, b64)
    if got < 0:
        return 0
    values[6, row] = b
    t[row] = stamp
    values[1, row] = value
    values[2, row] = ext
    values[3, row] = length
    values[4, row] = got
    return 1
