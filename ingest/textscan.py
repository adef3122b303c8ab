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
MAX_TOKENS = 16  # tokens of a line remembered (the fields of a frame and its data bytes)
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
    """(line feeds, carriage returns) in the block: an upper bound of its lines."""
    n_nl = 0
    n_cr = 0
    for i in range(len(buf)):
        c = buf[i]
        n_nl += c == _NL
        n_cr += c == _CR
    return n_nl, n_cr


@njit(**_JIT)
def _line(buf, p, lone_cr):
    """(content end, next start, printable) of the line from ``p``, as
    ``canblocks._line_bounds`` ends it: at a line feed, and with ``lone_cr`` also at a carriage
    return not followed by one; the content without the \\n, \\r\\n or lone \\r. Printable:
    space to ~ only."""
    size = len(buf)
    good = True
    i = p
    while i < size:
        c = buf[i]
        if c >= 32 and c <= 126:
            i += 1
            continue
        if c == _NL:
            end = i - 1 if i > p and buf[i - 1] == _CR else i
            return end, i + 1, good
        if c == _CR and lone_cr and (i + 1 == size or buf[i + 1] != _NL):
            return i, i + 1, good
        if c != _CR or i + 1 == size or buf[i + 1] != _NL:
            good = False
        i += 1
    end = size - 1 if size > p and buf[size - 1] == _CR else size
    return end, size, good


@njit(**_JIT)
def _split(buf, s, e, sep, ts, te):
    """Tokens of ``buf[s:e]`` (space: runs of non-spaces; comma: every field, empty ones kept)
    into ``ts``/``te`` (the first MAX_TOKENS); returns how many there are."""
    count = 0
    if sep == _SPACE:
        i = s
        while i < e:
            while i < e and buf[i] == _SPACE:
                i += 1
            if i >= e:
                break
            a = i
            while i < e and buf[i] != _SPACE:
                i += 1
            if count < MAX_TOKENS:
                ts[count] = a
                te[count] = i
            count += 1
        return count
    a = s
    for i in range(s, e + 1):
        if i == e or buf[i] == sep:
            if count < MAX_TOKENS:
                ts[count] = a
                te[count] = i
            count += 1
            a = i + 1
    return count


@njit(**_JIT)
def _decimal(buf, s, e, dot_required, pow10):
    """(ok, value) of a ``\\d+(\\.\\d+)?`` token (``dot_required``: ``\\d+\\.\\d+``) of at most
    18 digits and integer at most 2**53, ``float(token)`` exactly."""
    size = e - s
    if size < 1 or size > MAX_STAMP:
        return False, 0.0
    dot = -1
    for i in range(s, e):
        if buf[i] == 46:
            dot = i - s
            break
    if dot < 0:
        if dot_required:
            return False, 0.0
    elif dot == 0 or dot > size - 2:
        return False, 0.0
    digits = size if dot < 0 else size - 1
    if digits > 18:
        return False, 0.0
    value = np.int64(0)
    for i in range(s, e):
        if i - s == dot:
            continue
        d = np.int64(buf[i]) - 48
        if d < 0 or d > 9:
            return False, 0.0
        value = value * 10 + d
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
def _pairs(buf, ts, te, first, count, data, row, hexv):
    """Data bytes of the ``count`` tokens from ``first``, each two hexadecimal digits."""
    for j in range(count):
        s = ts[first + j]
        if te[first + j] - s != 2:
            return False
        hi = hexv[buf[s]]
        lo = hexv[buf[s + 1]]
        if hi == 255 or lo == 255:
            return False
        data[row, j] = (hi << 4) | lo
    return True


@njit(**_JIT)
def asc_lines(buf, lone_cr, bounds, values, t, data, tables):
    """ASC: ``t channel ID[x] Rx|Tx d DLC b0 … b(DLC-1) [anything]``, DLC 0-8."""
    pow10, hexv, _ = tables
    ts = np.empty(MAX_TOKENS, np.int64)
    te = np.empty(MAX_TOKENS, np.int64)
    p = 0
    row = -1
    while p < len(buf) or row < 0:
        row += 1
        s = p
        e, p, good = _line(buf, p, lone_cr)
        bounds[0, row], bounds[1, row], bounds[2, row] = s, e, p
        values[0, row] = 0
        if e <= s or not good:
            continue
        n = _split(buf, s, e, _SPACE, ts, te)
        if n < 6:
            continue
        good, stamp = _decimal(buf, ts[0], te[0], True, pow10)
        if not good:
            continue
        good, ch = _uint(buf, ts[1], te[1], 3)
        if not good:
            continue
        a, b = ts[2], te[2]
        ext = b - a > 1 and (buf[b - 1] | 32) == 120  # x or X
        good, value = _hexint(buf, a, b - 1 if ext else b, hexv)
        if not good:
            continue
        first = buf[ts[3]] | 32
        if te[3] - ts[3] != 2 or (first != 114 and first != 116) or (buf[ts[3] + 1] | 32) != 120:
            continue  # rx, tx in any case
        if not (_is(buf, ts[4], te[4], 100, -1) or _is(buf, ts[4], te[4], 68, -1)):
            continue  # d or D
        good, length = _uint(buf, ts[5], te[5], 1)
        if not good or length > MAX_DATA or n < 6 + length:
            continue
        if not _pairs(buf, ts, te, 6, length, data, row, hexv):
            continue
        values[0, row] = 1
        t[row] = stamp
        values[1, row] = value
        values[2, row] = ext
        values[3, row] = length
        values[4, row] = length
        values[5, row] = ch - 1
    return row + 1


@njit(**_JIT)
def trc_lines(buf, lone_cr, bounds, values, t, data, tables, layout, start):
    """TRC by the columns of ``layout`` (O, dir, B, I, L, D, v2, has_start; -1: none): data
    frames (2.x type ``DT``, 1.1/1.3 ``Rx``/``Tx``) with 0-8 data bytes of two digits each."""
    col_o, col_dir, col_b = layout[0], layout[1], layout[2]
    col_i, col_l, col_d = layout[3], layout[4], layout[5]
    v2 = layout[6] == 1
    has_start = layout[7] == 1
    least = max(4, col_d)
    pow10, hexv, _ = tables
    ts = np.empty(MAX_TOKENS, np.int64)
    te = np.empty(MAX_TOKENS, np.int64)
    p = 0
    row = -1
    while p < len(buf) or row < 0:
        row += 1
        s = p
        e, p, good = _line(buf, p, lone_cr)
        bounds[0, row], bounds[1, row], bounds[2, row] = s, e, p
        values[0, row] = 0
        if e <= s or not good:
            continue
        n = _split(buf, s, e, _SPACE, ts, te)
        if n < least:
            continue
        # the audit: the first token is a message number ("1" or "1)")
        a, b = ts[0], te[0]
        if b - a >= 1 and buf[b - 1] == 41:
            b -= 1
        good, _ = _uint(buf, a, b, 10)
        if not good:
            continue
        good, stamp = _decimal(buf, ts[col_o], te[col_o], False, pow10)
        if not good:
            continue
        stamp = stamp / 1000.0
        if has_start:
            stamp = stamp + start
        if v2:
            if not _is(buf, ts[col_dir], te[col_dir], 68, 84):  # DT (col_dir: the T column)
                continue
        elif col_dir >= 0:
            a, b = ts[col_dir], te[col_dir]
            if not (_is(buf, a, b, 82, 120) or _is(buf, a, b, 84, 120)):
                continue  # Rx, Tx
        ch = 1
        if col_b >= 0:
            good, ch = _uint(buf, ts[col_b], te[col_b], 3)
            if not good:
                continue
        width = te[col_i] - ts[col_i]
        good, value = _hexint(buf, ts[col_i], te[col_i], hexv)
        if not good:
            continue
        if not v2 and width == 8 and value == 0xFFFFFFFF:
            continue  # 1.0: bus information
        good, length = _uint(buf, ts[col_l], te[col_l], 1)
        if not good or length > MAX_DATA:
            continue
        data_tokens = n - col_d
        if v2:
            # all the tokens after the last column are the data (bytearray.fromhex)
            got = data_tokens if length > 0 else 0
            if length > 0 and data_tokens < 1:
                continue
        else:
            got = length
            if data_tokens < length or (length == 0 and data_tokens != 0):
                continue  # not "RTR"
        if got > MAX_DATA or col_d + got > MAX_TOKENS:
            continue
        if not _pairs(buf, ts, te, col_d, got, data, row, hexv):
            continue
        values[0, row] = 1
        t[row] = stamp
        values[1, row] = value
        values[2, row] = width > 4
        values[3, row] = length
        values[4, row] = got
        values[5, row] = ch
    return row + 1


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
    ts = np.empty(MAX_TOKENS, np.int64)
    te = np.empty(MAX_TOKENS, np.int64)
    p = 0
    row = -1
    while p < len(buf) or row < 0:
        row += 1
        s = p
        e, p, good = _line(buf, p, lone_cr)
        bounds[0, row], bounds[1, row], bounds[2, row] = s, e, p
        values[0, row] = 0
        if e <= s or not good:
            continue
        if _split(buf, s, e, _COMMA, ts, te) != 7:
            continue
        good, stamp = _decimal(buf, ts[0], te[0], False, pow10)
        if not good:
            continue
        a, b = ts[1], te[1]
        if b - a > 2 and buf[a] == 48 and buf[a + 1] == 120:  # 0x
            a += 2
        good, value = _hexint(buf, a, b, hexv)
        if not good:
            continue
        if _is(buf, ts[2], te[2], 49, -1):
            ext = True
        elif _is(buf, ts[2], te[2], 48, -1):
            ext = False
        else:
            continue
        if not (_is(buf, ts[3], te[3], 48, -1) and _is(buf, ts[4], te[4], 48, -1)):
            continue  # remote, error: 0 (the reference counts the others)
        good, length = _uint(buf, ts[5], te[5], 2)
        if not good:
            continue
        got = _base64(buf, ts[6], te[6], data, row, b64)
        if got < 0:
            continue
        values[0, row] = 1
        t[row] = stamp
        values[1, row] = value
        values[2, row] = ext
        values[3, row] = length
        values[4, row] = got
    return row + 1
