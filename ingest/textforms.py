"""The formats of the text logs read in blocks (issue 29): for Vector ASC, python-can CSV and
PEAK TRC, the plain data frame's shape on the fast way (``fast_rows``: the numpy parsers of
:mod:`ingest.textfields`; ``compiled_rows``: the same rules by a compiled scanner of
:mod:`ingest.textscan`) and python-can's own handling of every other line (``line``) and of the
header (``header_end``, ``header``), so that both ways give the same frame, error and warning.
:mod:`ingest.textblocks` reads a file's blocks through one of them.
"""

from __future__ import annotations

import re
from typing import Any

import numpy as np

from .canblocks import MAX_DATA
from .textfields import (
    _COMMA,
    _SPACE,
    Fast,
    base64_bytes,
    channel_objects,
    char_at,
    decimals,
    hex_int,
    hex_pairs,
    literal,
    small_int,
)


def _scanner():
    """The compiled line parsers (numba is imported here, on first use)."""
    from . import textscan

    return textscan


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


__all__ = ["TRC_ROLES", "AscForm", "CsvForm", "TrcForm"]
