"""SAE J1939 decoding: CAN frames → one tidy table of physical signal values.

Messages are matched by **parameter group number (PGN)**, not by the whole 29-bit identifier, so the
source address and priority may be anything (field conventions; cantools ``frame_id_mask
0x03FFFF00``). The source address is kept as a column. J1939-71 "not available" and "error" codes
become NaN — a 0xFF pedal byte is missing, not 102 %. Multi-frame parameter groups sent with the
transport protocol (TP.CM BAM / RTS-CTS, PGN 60416, and TP.DT, PGN 60160; J1939-21 §5.10) are
reassembled before decoding.

The table has the columns ``time_s, pgn, spn, signal, role, value, unit, source_address``; ``role``
says what the workbench uses a signal for and is assigned by SPN (suspect parameter number), so a
user's DBC with other signal names still works.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from importlib import resources
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from .errors import IngestError

# What the workbench uses a signal for, by J1939-71 SPN.
ROLE_BY_SPN = {
    190: "engine_speed",  # EEC1 bytes 4-5, 0.125 rpm/bit
    91: "pedal",  # EEC2 byte 2, accelerator pedal position 1, 0.4 %/bit
    523: "gear",  # ETC2 byte 4, transmission current gear, offset -125
    84: "vehicle_speed",  # CCVS1 bytes 2-3, wheel-based vehicle speed, 1/256 km/h per bit
    513: "engine_torque",  # EEC1 byte 3, actual engine percent torque, offset -125 %
    1760: "vehicle_weight",  # CVW bytes 3-4, gross combination vehicle weight, 10 kg/bit
}

SIGNAL_COLUMNS = ("time_s", "pgn", "spn", "signal", "role", "value", "unit", "source_address")

PGN_TP_CM = 60416  # 0xEC00 transport protocol connection management (J1939-21)
PGN_TP_DT = 60160  # 0xEB00 transport protocol data transfer
TP_TIMEOUT_S = 0.75  # J1939-21 T1: a receiver gives up 750 ms after the last packet

WORKBENCH_DBC = "j1939_workbench.dbc"


def pgn_from_id(arbitration_id: np.ndarray | int) -> np.ndarray | int:
    """PGN of 29-bit identifiers: data page + PDU format, plus PDU specific when PF ≥ 240.

    When the PDU format is below 240 (PDU1) the PDU-specific byte is a destination address and not
    part of the PGN (J1939-21 §5.1.2).
    """
    ident = np.asarray(arbitration_id, dtype=np.int64) & 0x1FFFFFFF
    pgn = (ident >> 8) & 0x3FFFF
    pdu_format = (pgn >> 8) & 0xFF
    pgn = np.where(pdu_format < 240, pgn & 0x3FF00, pgn)
    return int(pgn) if np.ndim(pgn) == 0 else pgn


def workbench_dbc_path() -> Path:
    """Path of the J1939 DBC that ships with the workbench."""
    return Path(str(resources.files("torsion.ingest") / "data" / WORKBENCH_DBC))


@lru_cache(maxsize=8)
def _load_dbc_cached(path: str) -> Any:
    import cantools

    try:
        # frame_id_mask: match whatever the source address or priority (environment notes).
        return cantools.database.load_file(path, frame_id_mask=0x03FFFF00, strict=False)
    except Exception as exc:  # cantools raises its own parse errors
        raise IngestError(f"{path}: cannot read the DBC file: {exc}") from exc


def load_dbc(dbc: Any = None) -> Any:
    """A cantools database from a path, a loaded database, or ``None`` (the workbench's)."""
    if dbc is None:
        return _load_dbc_cached(str(workbench_dbc_path()))
    if isinstance(dbc, str | Path):
        path = Path(dbc)
        if not path.is_file():
            raise IngestError(f"{path}: DBC file not found")
        return _load_dbc_cached(str(path.resolve()))
    return dbc


@dataclass(frozen=True)
class _SignalPlan:
    name: str
    spn: int | None
    unit: str
    start: int
    length: int
    little_endian: bool
    signed: bool
    scale: float
    offset: float
    cantools_signal: Any


def _signal_spn(signal: Any) -> int | None:
    spn = getattr(signal, "spn", None)
    if spn in (None, 0):
        return None
    return int(spn)


@lru_cache(maxsize=1)
def _workbench_spn_by_layout() -> dict[tuple[int, int, int], int]:
    """(PGN, start bit, length) → SPN of the workbench DBC, for DBCs without SPN attributes."""
    shipped = _shipped_plans()
    if shipped is not None:
        by_pgn, _ = shipped
        return {
            (pgn, plan.start, plan.length): plan.spn
            for pgn, (_, plans) in by_pgn.items()
            for plan in plans
            if plan.spn is not None
        }
    db = load_dbc(None)
    table = {}
    for message in db.messages:
        pgn = pgn_from_id(message.frame_id)
        for signal in message.signals:
            spn = _signal_spn(signal)
            if spn is not None:
                table[(pgn, signal.start, signal.length)] = spn
    return table


WORKBENCH_PLANS = "j1939_workbench.plans.json"
PLANS_FORMAT = 1


@dataclass(frozen=True)
class _MessageShape:
    """What decoding reads of a DBC message (a cantools ``Message`` has the same attributes)."""

    name: str
    frame_id: int
    length: int
    is_extended_frame: bool


def _vectorised(plan: _SignalPlan) -> bool:
    """Decoded by numpy alone (:func:`_decode_group`), never by cantools' per-frame path."""
    return plan.little_endian and not plan.signed


def plans_record(dbc_path: str | Path) -> dict[str, Any]:
    """The decoding plans of a DBC, as cantools reads it, JSON-ready (with the DBC's SHA-256):
    what ``j1939_workbench.plans.json`` holds for the shipped DBC, so that a decode with it does
    not import cantools (0.3-0.6 s and 26-100 MB of a fresh ingest: its ``tester`` imports
    python-can and asammdf; issue 29). ``tests/ingest/test_j1939_plans.py`` checks the shipped
    file against this."""
    import hashlib

    dbc_path = Path(dbc_path)
    by_pgn, by_standard_id = _message_plans(_load_dbc_cached(str(dbc_path.resolve())))

    def group(key: int, message, plans: list[_SignalPlan]) -> list:
        shape = [message.name, message.frame_id, message.length, message.is_extended_frame]
        fields_ = ("name", "spn", "unit", "start", "length", "little_endian", "signed")
        rows = [[getattr(p, f) for f in fields_] + [p.scale, p.offset] for p in plans]
        return [key, shape, rows]

    return {
        "format": PLANS_FORMAT,
        "dbc": dbc_path.name,
        "dbc_sha256": hashlib.sha256(dbc_path.read_bytes()).hexdigest(),
        "by_pgn": [group(k, *v) for k, v in by_pgn.items()],
        "by_standard_id": [group(k, *v) for k, v in by_standard_id.items()],
    }


def write_workbench_plans(path: str | Path | None = None) -> Path:
    """Write the shipped DBC's plans (:func:`plans_record`) to ``path`` (default: beside it)."""
    import json

    target = Path(path) if path else workbench_dbc_path().with_name(WORKBENCH_PLANS)
    record = plans_record(workbench_dbc_path())
    target.write_text(json.dumps(record, indent=1) + "\n", encoding="utf-8")
    return target


@lru_cache(maxsize=1)
def _shipped_plans() -> tuple[dict, dict] | None:
    """The workbench DBC's plans from its shipped JSON, or None (the file missing, of another
    format, made from other DBC bytes, or with a signal only cantools decodes)."""
    import hashlib
    import json

    dbc = workbench_dbc_path()
    try:
        record = json.loads(dbc.with_name(WORKBENCH_PLANS).read_text(encoding="utf-8"))
        if record.get("format") != PLANS_FORMAT:
            return None
        if record.get("dbc_sha256") != hashlib.sha256(dbc.read_bytes()).hexdigest():
            return None

        def groups(rows: list) -> dict:
            out = {}
            for key, shape, signals in rows:
                plans = [_SignalPlan(*row, cantools_signal=None) for row in signals]
                if not all(_vectorised(p) for p in plans):
                    raise ValueError("a signal needs cantools")
                out[int(key)] = (_MessageShape(*shape), plans)
            return out

        return groups(record["by_pgn"]), groups(record["by_standard_id"])
    except (OSError, ValueError, TypeError, KeyError, AttributeError):
        return None


def decoding_plans(dbc: Any = None) -> tuple[dict, dict]:
    """Decoding plans keyed by PGN and by standard identifier (:func:`_message_plans`): of the
    workbench DBC (``None`` or its path) from its shipped JSON when it matches the DBC, without
    cantools; of any other DBC through cantools."""
    if dbc is None or (
        isinstance(dbc, str | Path) and Path(dbc).resolve() == workbench_dbc_path().resolve()
    ):
        shipped = _shipped_plans()
        if shipped is not None:
            return shipped
    return _message_plans(load_dbc(dbc))


def _message_plans(db: Any) -> tuple[dict[int, tuple[Any, list[_SignalPlan]]], dict]:
    """Decoding plans keyed by PGN (extended frames) and by identifier (standard frames)."""
    by_pgn: dict[int, tuple[Any, list[_SignalPlan]]] = {}
    by_standard_id: dict[int, tuple[Any, list[_SignalPlan]]] = {}
    layout_spn = _workbench_spn_by_layout()
    for message in db.messages:
        pgn = pgn_from_id(message.frame_id) if message.is_extended_frame else None
        plans = []
        for signal in message.signals:
            spn = _signal_spn(signal)
            if spn is None and pgn is not None:
                spn = layout_spn.get((pgn, signal.start, signal.length))
            plans.append(
                _SignalPlan(
                    name=signal.name,
                    spn=spn,
                    unit=signal.unit or "",
                    start=signal.start,
                    length=signal.length,
                    little_endian=signal.byte_order == "little_endian",
                    signed=bool(signal.is_signed),
                    scale=float(signal.scale),
                    offset=float(signal.offset),
                    cantools_signal=signal,
                )
            )
        if message.is_extended_frame:
            by_pgn[pgn] = (message, plans)
        else:
            by_standard_id[message.frame_id] = (message, plans)
    return by_pgn, by_standard_id


def _missing_raw(raw: np.ndarray, length: int) -> np.ndarray:
    """J1939-71 §5.1.4 / Table 1: which raw values are "not available" or "error" codes.

    Parameters of one byte or more: the top range (0xFB.. reserved, 0xFE.. error, 0xFF.. not
    available) of the most significant byte. Bit fields: all ones = not available, all ones minus
    one = error (for a 2-bit status: 3 and 2).
    """
    if length >= 8:
        return raw >= (np.uint64(0xFB) << np.uint64(length - 8))
    if length >= 2:
        all_ones = np.uint64((1 << length) - 1)
        return raw >= all_ones - np.uint64(1)
    return np.zeros(raw.shape, dtype=bool)


def _extract_little_endian(payload: np.ndarray, start: int, length: int) -> np.ndarray | None:
    """Raw unsigned values of an Intel (little-endian) signal, vectorized; None if it cannot be."""
    first_byte, last_byte = start // 8, (start + length - 1) // 8
    if last_byte - first_byte >= 8 or length > 64:
        return None
    raw = np.zeros(payload.shape[0], dtype=np.uint64)
    for i, byte_index in enumerate(range(first_byte, last_byte + 1)):
        raw |= payload[:, byte_index].astype(np.uint64) << np.uint64(8 * i)
    raw >>= np.uint64(start % 8)
    if length < 64:
        raw &= np.uint64((1 << length) - 1)
    return raw


def _payload_matrix(data: list[bytes], width: int) -> tuple[np.ndarray, np.ndarray]:
    """Rows of bytes padded with 0xFF to ``width``; also each row's true length in bytes."""
    lengths = np.fromiter((len(d) for d in data), dtype=np.int64, count=len(data))
    if len(data) and lengths.min() == lengths.max() == width:
        flat = np.frombuffer(b"".join(data), dtype=np.uint8)
        return flat.reshape(len(data), width), lengths
    matrix = np.full((len(data), width), 0xFF, dtype=np.uint8)
    for i, d in enumerate(data):
        n = min(len(d), width)
        matrix[i, :n] = np.frombuffer(d[:n], dtype=np.uint8)
    return matrix, lengths


def _decode_group(
    message: Any,
    plans: list[_SignalPlan],
    times: np.ndarray,
    data: list[bytes],
    source_address: np.ndarray,
    pgn: int,
    j1939_codes: bool,
) -> list[_Piece]:
    width = max(message.length, 8)
    payload, lengths = _payload_matrix(data, width)
    pieces = []
    for plan in plans:
        raw = (
            _extract_little_endian(payload, plan.start, plan.length) if plan.little_endian else None
        )
        if raw is not None and not plan.signed:
            missing = _missing_raw(raw, plan.length) if j1939_codes else np.zeros(len(raw), bool)
            value = raw.astype(np.float64) * plan.scale + plan.offset
        else:
            value, missing = _decode_with_cantools(message, plan, payload, j1939_codes)
        # A signal that reaches beyond the bytes the frame carried is missing, not padding.
        missing |= lengths * 8 < _signal_end_bit(plan)
        value = np.where(missing, np.nan, value)
        pieces.append(
            _Piece(
                np.asarray(times, dtype=np.float64),
                pgn,
                plan.spn,
                plan.name,
                ROLE_BY_SPN.get(plan.spn, ""),
                value,
                plan.unit,
                np.asarray(source_address, dtype=np.int64),
            )
        )
    return pieces


@dataclass
class _Piece:
    """One signal of one message group: arrays, and the text columns as one value each."""

    time_s: np.ndarray
    pgn: int
    spn: int | None
    signal: str
    role: str
    value: np.ndarray
    unit: str
    source_address: np.ndarray


def _assemble(pieces: list[_Piece]) -> pd.DataFrame:
    """The signals table of ``pieces``, sorted by time, built once (no per-piece frames: the
    text columns are categorical, a few bytes a row instead of a string each)."""
    sizes = np.array([len(p.time_s) for p in pieces])
    order = np.argsort(np.concatenate([p.time_s for p in pieces]), kind="stable")

    def numbers(name: str, dtype) -> np.ndarray:
        joined = np.concatenate(
            [np.broadcast_to(getattr(p, name), n) for p, n in zip(pieces, sizes, strict=True)]
        )
        return joined.astype(dtype, copy=False)[order]

    def text(name: str) -> pd.Categorical:
        words = [getattr(p, name) for p in pieces]
        categories = list(dict.fromkeys(words))
        code_of = {w: i for i, w in enumerate(categories)}
        codes = np.repeat(np.array([code_of[w] for w in words], dtype=np.int32), sizes)[order]
        return pd.Categorical.from_codes(codes, categories=categories)

    spn = np.repeat(
        np.array([-1 if p.spn is None else p.spn for p in pieces], dtype=np.int64), sizes
    )[order]
    return pd.DataFrame(
        {
            "time_s": numbers("time_s", np.float64),
            "pgn": numbers("pgn", np.int64),
            "spn": pd.arrays.IntegerArray(np.where(spn < 0, 0, spn), spn < 0),
            "signal": text("signal"),
            "role": text("role"),
            "value": numbers("value", np.float64),
            "unit": text("unit"),
            "source_address": numbers("source_address", np.int64),
        },
        copy=False,
    )


def _signal_end_bit(plan: _SignalPlan) -> int:
    if plan.little_endian:
        return plan.start + plan.length
    # Motorola: start is the most significant bit in the DBC saw-tooth numbering.
    return (plan.start // 8 + (plan.length + (7 - plan.start % 8) + 7) // 8) * 8


def _decode_with_cantools(message, plan, payload, j1939_codes):
    """Per-frame decoding through cantools for layouts the vectorized path does not cover."""
    raw = np.empty(payload.shape[0], dtype=np.float64)
    for i, row in enumerate(payload):
        decoded = message.decode(
            bytes(row), decode_choices=False, scaling=False, allow_truncated=True
        )
        raw[i] = decoded.get(plan.name, np.nan)
    if j1939_codes and not plan.signed:
        finite = np.nan_to_num(raw, nan=0).astype(np.uint64)
        missing = _missing_raw(finite, plan.length) | np.isnan(raw)
    else:
        missing = np.isnan(raw)
    return raw * plan.scale + plan.offset, missing


@dataclass
class TransportMessage:
    """One reassembled multi-frame parameter group."""

    time_s: float
    pgn: int
    source_address: int
    destination_address: int
    data: bytes


class TransportReassembler:
    """TP.CM (BAM or RTS/CTS) + TP.DT reassembly (J1939-21 §5.10) over frames fed in chunks.

    A session is keyed by (sender, destination). It completes when all announced packets arrived;
    it is reported and dropped when a packet is missing, a new announcement interrupts it or more
    than T1 = 750 ms pass between packets. TP.DT packets without an announcement are counted.
    Open sessions carry over from one chunk to the next; :meth:`finish` reports what is left.
    """

    def __init__(self, source: str = "") -> None:
        self.source = source
        self.sessions: dict[tuple[int, int], dict[str, Any]] = {}
        self.orphan_packets = 0
        self.first_orphan: float | None = None
        self.broken: list[str] = []
        self.broken_count = 0

    def _broke(self, text: str) -> None:
        self.broken_count += 1
        if len(self.broken) < 10:
            self.broken.append(text)

    def feed(self, frames: pd.DataFrame) -> list[TransportMessage]:
        messages: list[TransportMessage] = []
        if frames is None or len(frames) == 0:
            return messages
        ident = frames["arbitration_id"].to_numpy(dtype=np.int64)
        extended = frames["is_extended"].to_numpy(dtype=bool)
        pgn = pgn_from_id(ident)
        is_tp = extended & ((pgn == PGN_TP_CM) | (pgn == PGN_TP_DT))
        if not is_tp.any():
            return messages
        sessions = self.sessions
        times = frames["time_s"].to_numpy(dtype=np.float64)
        datas = frames["data"].to_numpy()
        for i in np.flatnonzero(is_tp):
            t, data = float(times[i]), bytes(datas[i])
            sender, destination = int(ident[i] & 0xFF), int((ident[i] >> 8) & 0xFF)
            key = (sender, destination)
            if pgn[i] == PGN_TP_CM:
                if len(data) < 8:
                    self._broke(f"TP.CM at {t:.6f} s with only {len(data)} data bytes")
                    continue
                control = data[0]
                if control in (32, 16):  # BAM, RTS
                    if key in sessions:
                        old = sessions[key]
                        self._broke(
                            f"PGN {old['pgn']} from 0x{sender:02X} started at "
                            f"{old['start']:.6f} s interrupted by a new announcement at "
                            f"{t:.6f} s ({len(old['packets'])} of {old['count']} packets)"
                        )
                    size = data[1] | (data[2] << 8)
                    sessions[key] = {
                        "pgn": data[5] | (data[6] << 8) | (data[7] << 16),
                        "size": size,
                        "count": data[3],
                        "packets": {},
                        "start": t,
                        "last": t,
                    }
                elif control == 255:  # connection abort
                    sessions.pop((destination, sender), None)
                    sessions.pop(key, None)
                continue
            # TP.DT: sequence number then 7 data bytes
            session = sessions.get(key)
            if session is None or t - session["last"] > TP_TIMEOUT_S:
                if session is not None:
                    self._broke(
                        f"PGN {session['pgn']} from 0x{sender:02X} started at "
                        f"{session['start']:.6f} s timed out (> {TP_TIMEOUT_S} s between "
                        f"packets) at {t:.6f} s"
                    )
                    del sessions[key]
                self.orphan_packets += 1
                if self.first_orphan is None:
                    self.first_orphan = t
                continue
            if len(data) < 2:
                continue
            session["packets"][data[0]] = data[1:8]
            session["last"] = t
            if len(session["packets"]) >= session["count"]:
                sequence = [session["packets"].get(n) for n in range(1, session["count"] + 1)]
                del sessions[key]
                if any(p is None for p in sequence):
                    self._broke(
                        f"PGN {session['pgn']} from 0x{sender:02X} at {t:.6f} s: packet "
                        f"sequence numbers {sorted(session['packets'])} do not run "
                        f"1..{session['count']}"
                    )
                    continue
                payload = b"".join(sequence)[: session["size"]]
                messages.append(TransportMessage(t, session["pgn"], sender, destination, payload))
        return messages

    def finish(self) -> list[str]:
        """The warnings: orphan packets, broken sessions and those open at the end of the log."""
        for key, session in self.sessions.items():
            self._broke(
                f"PGN {session['pgn']} from 0x{key[0]:02X} started at {session['start']:.6f} s "
                f"incomplete at the end of the log ({len(session['packets'])} of "
                f"{session['count']} packets)"
            )
        self.sessions = {}
        where = f"{self.source}: " if self.source else ""
        warnings = []
        if self.orphan_packets:
            warnings.append(
                f"{where}{self.orphan_packets} TP.DT packets without a TP.CM announcement "
                f"ignored, first at {self.first_orphan:.6f} s"
            )
        for text in self.broken:
            warnings.append(f"{where}transport protocol: {text}")
        if self.broken_count > 10:
            warnings.append(
                f"{where}transport protocol: {self.broken_count - 10} more broken sessions"
            )
        return warnings


def reassemble_transport(
    frames: pd.DataFrame, source: str = ""
) -> tuple[list[TransportMessage], list[str]]:
    """Reassemble the TP.CM + TP.DT sessions of a frames table (:class:`TransportReassembler`)."""
    reassembler = TransportReassembler(source)
    messages = reassembler.feed(frames)
    return messages, reassembler.finish()


def empty_signals() -> pd.DataFrame:
    return pd.DataFrame(
        {
            "time_s": pd.Series(dtype="float64"),
            "pgn": pd.Series(dtype="int64"),
            "spn": pd.Series(dtype="Int64"),
            "signal": pd.Series(dtype="object"),
            "role": pd.Series(dtype="object"),
            "value": pd.Series(dtype="float64"),
            "unit": pd.Series(dtype="object"),
            "source_address": pd.Series(dtype="int64"),
        }
    )


class StreamDecoder:
    """Decodes a log's frames chunk by chunk; transport sessions carry across chunks.

    ``decode(chunk)`` returns the chunk's signals table (as :func:`decode`); :meth:`finish`
    returns the transport-protocol warnings of the whole log. Chunks that end where the
    timestamp changes give, joined, exactly the table :func:`decode` gives for the whole file.
    """

    def __init__(self, dbc: Any = None, source: str = "") -> None:
        self.by_pgn, self.by_standard_id = decoding_plans(dbc)
        self.transport = TransportReassembler(source)
        self.frames = 0  # frames fed
        self.matched = 0  # of them, frames (or transported messages) the DBC holds a message of
        self.pgns: set[int] = set()  # PGNs of the extended frames and transported messages seen

    def decode(self, frames_df: pd.DataFrame) -> pd.DataFrame:
        if frames_df is None or len(frames_df) == 0:
            return empty_signals()
        by_pgn, by_standard_id = self.by_pgn, self.by_standard_id
        ident = frames_df["arbitration_id"].to_numpy(dtype=np.int64)
        extended = frames_df["is_extended"].to_numpy(dtype=bool)
        times = frames_df["time_s"].to_numpy(dtype=np.float64)
        datas = frames_df["data"].to_numpy()
        pgn = np.where(extended, pgn_from_id(ident), -1)
        source_address = np.where(extended, ident & 0xFF, -1)
        self.frames += len(ident)
        self.pgns.update(int(v) for v in np.unique(pgn[extended]))

        pieces: list[_Piece] = []
        for group_pgn, (message, plans) in by_pgn.items():
            selected = np.flatnonzero(pgn == group_pgn)
            if len(selected) == 0:
                continue
            self.matched += len(selected)
            pieces += _decode_group(
                message,
                plans,
                times[selected],
                [bytes(datas[i]) for i in selected],
                source_address[selected],
                group_pgn,
                j1939_codes=True,
            )
        for frame_id, (message, plans) in by_standard_id.items():
            selected = np.flatnonzero(~extended & (ident == frame_id))
            self.matched += len(selected)
            if len(selected):
                pieces += _decode_group(
                    message,
                    plans,
                    times[selected],
                    [bytes(datas[i]) for i in selected],
                    np.full(len(selected), -1),
                    -1,
                    j1939_codes=False,
                )

        transported = self.transport.feed(frames_df)
        groups: dict[int, list[TransportMessage]] = {}
        for item in transported:
            groups.setdefault(item.pgn, []).append(item)
        self.pgns.update(groups)
        for group_pgn, items in groups.items():
            if group_pgn not in by_pgn:
                continue
            self.matched += len(items)
            message, plans = by_pgn[group_pgn]
            pieces += _decode_group(
                message,
                plans,
                np.array([m.time_s for m in items]),
                [m.data for m in items],
                np.array([m.source_address for m in items]),
                group_pgn,
                j1939_codes=True,
            )
        if not pieces:
            return empty_signals()
        return _assemble(pieces)  # columns in SIGNAL_COLUMNS order, built without a copy

    def finish(self) -> list[str]:
        return self.transport.finish()

    def coverage_warnings(self, source: str, dbc: str | Path, needed=None) -> list[str]:
        """What a user DBC ``dbc`` missed of the log ``source``: none of its frames decoded,
        or a quantity run detection reads (``needed``, default ``ingest.spill.RUN_SPNS``) whose
        PGN the log carries and the workbench DBC decodes, but ``dbc`` does not."""
        if not self.frames:
            return []
        if not self.matched:
            return [
                f"{source}: the DBC {dbc} decodes none of the log's {self.frames} frames "
                f"(PGNs in the log: {_pgn_list(self.pgns)}): no signals, no runs; give a DBC "
                "with these messages, or none for the workbench's J1939 DBC"
            ]
        if needed is None:
            from .spill import RUN_SPNS as needed
        workbench, _ = decoding_plans(None)
        have = {p.spn for _, plans in self.by_pgn.values() for p in plans if p.spn is not None}
        missing = []
        for spn in needed:
            pgns = [
                pgn
                for pgn, (_, plans) in workbench.items()
                if pgn in self.pgns and any(p.spn == spn for p in plans)
            ]
            if pgns and spn not in have:
                message, plans = workbench[pgns[0]]
                name = next(p.name for p in plans if p.spn == spn)
                what = RUN_QUANTITIES.get(spn, name)
                missing.append(f"{what} (SPN {spn} {name}, PGN 0x{pgns[0]:04X} {message.name})")
        if not missing:
            return []
        return [
            f"{source}: the log carries what runs are cut by, but the DBC {dbc} does not decode "
            f"it (the workbench's J1939 DBC does): {'; '.join(missing)}; runs are cut without "
            "it: add the signals to the DBC, or ingest without --dbc"
        ]


# the quantities run detection reads (ingest.runs), by SPN, as a warning names them
RUN_QUANTITIES = {
    190: "the engine speed",
    91: "the accelerator pedal",
    191: "the output-shaft speed",
    1760: "the vehicle weight",
    523: "the current gear",
    574: "the shift-in-process state",
    598: "the clutch switch",
    522: "the clutch slip",
    560: "the driveline-engaged state",
}


def _pgn_list(pgns, most: int = 8) -> str:
    listed = sorted(pgns)
    text = ", ".join(f"0x{p:04X}" for p in listed[:most])
    return (text + f" and {len(listed) - most} more" if len(listed) > most else text) or "none"


def decode(
    frames_df: pd.DataFrame,
    dbc: Any = None,
    *,
    warnings: list[str] | None = None,
    source: str = "",
) -> pd.DataFrame:
    """Decode CAN frames with a DBC into the tidy signals table.

    Parameters
    ----------
    frames_df : DataFrame with ``time_s [s], arbitration_id, is_extended, data (bytes)`` as in
        :class:`ingest.types.TestLog.can_frames`.
    dbc : path of a DBC file, a cantools database, or None for the workbench's J1939 DBC.
    warnings : a list that transport-protocol problems are appended to (optional).

    Returns
    -------
    DataFrame ``time_s, pgn, spn, signal, role, value, unit, source_address`` sorted by time;
    ``value`` is NaN where J1939-71 marks a value as not available or in error.
    """
    decoder = StreamDecoder(dbc, source)
    if frames_df is None or len(frames_df) == 0:
        return empty_signals()
    signals = decoder.decode(frames_df)
    tp_warnings = decoder.finish()
    if warnings is not None:
        warnings.extend(tp_warnings)
    return signals


def signal_series(
    signals: pd.DataFrame, role: str, source_address: int | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Times and values of one role, from the source address sending the most valid values.

    Several ECUs may send the same PGN (a second source with "not available" values is common);
    analyses take the source whose values are present.
    """
    rows = signals[signals["role"] == role]
    if len(rows) == 0:
        return np.empty(0), np.empty(0)
    if source_address is None:
        valid = rows.dropna(subset=["value"])
        if len(valid) == 0:
            return np.empty(0), np.empty(0)
        source_address = int(valid["source_address"].value_counts().idxmax())
    rows = rows[rows["source_address"] == source_address].dropna(subset=["value"])
    return rows["time_s"].to_numpy(dtype=float), rows["value"].to_numpy(dtype=float)
