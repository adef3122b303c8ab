"""Shared helpers of the reliability tests: run the command line in-process, write small logs."""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[2]
SAMPLE = ROOT / "sample_data"


def run_cli(argv: list[str]) -> tuple[int, str, str]:
    """``torsion ARGV`` in this process: (exit code, stdout, stderr)."""
    from torsion.cli.main import main

    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = main([str(a) for a in argv])
        except SystemExit as exc:  # argparse errors
            code = exc.code if isinstance(exc.code, int) else 2
    return code, out.getvalue(), err.getvalue()


def assert_clean_failure(code: int, err: str, expect: int | None = 2) -> str:
    """A non-zero exit, no traceback, and a one-line message on stderr; returns the line."""
    assert code != 0, err
    if expect is not None:
        assert code == expect, (code, err)
    assert "Traceback" not in err, err
    lines = [line for line in err.splitlines() if line.strip() and not line.startswith("[")]
    errors = [line for line in lines if " error" in line or line.startswith("usage:")]
    assert errors, err
    assert all(len(line) < 2000 for line in errors)
    return errors[-1]


def frames(count: int = 200, seed: int = 0):
    """J1939-like frames at 10 ms: EEC1 (engine speed) 0x0CF00400 with a ramp in bytes 3-4."""
    from torsion.ingest.canlogs import frames_table

    t = np.arange(count) * 0.01
    rpm = 800 + 5 * (np.arange(count) % 1000)
    data = []
    for value in rpm:
        raw = int(value / 0.125)
        data.append(bytes([0xFF, 0x7D, 0x7D, raw & 0xFF, raw >> 8, 0xFF, 0xFF, 0xFF]))
    return frames_table(t, [0x0CF00400] * count, [True] * count, [8] * count, data, ["0"] * count)


def write_can_log(path: Path, count: int = 200) -> Path:
    """A CAN log in the format of ``path``'s suffix (python-can writers, candump -L text)."""
    import can

    table = frames(count)
    suffix = path.suffix.lower()
    messages = [
        can.Message(
            timestamp=1_600_000_000.0 + row.time_s,
            arbitration_id=int(row.arbitration_id),
            is_extended_id=True,
            data=row.data,
            channel=0,
        )
        for row in table.itertuples()
    ]
    if suffix == ".log":
        with open(path, "w") as handle:
            for m in messages:
                handle.write(
                    f"({m.timestamp:.6f}) can0 {m.arbitration_id:08X}#{m.data.hex().upper()}\n"
                )
        return path
    if suffix == ".mcap":
        from torsion.ingest.testlog import write_testlog
        from torsion.ingest.types import TestLog

        return write_testlog(path, TestLog(source=str(path), can_frames=table))
    writer = {
        ".asc": can.ASCWriter,
        ".trc": can.TRCWriter,
        ".csv": can.CSVWriter,
        ".blf": can.BLFWriter,
    }[suffix](str(path))
    for m in messages:
        writer.on_message_received(m)
    writer.stop()
    return path


def speed_csv(path: Path, rows: int = 4096, rate: float = 1024.0) -> Path:
    """A speed CSV of a run-up: ``time [s], flywheel [rpm], gearbox_input [rpm]``."""
    t = np.arange(rows) / rate
    rpm = 700 + 300 * t
    with open(path, "w") as handle:
        handle.write("time [s],flywheel [rpm],gearbox_input [rpm]\n")
        for ti, r in zip(t, rpm, strict=True):
            handle.write(f"{ti:.6f},{r:.4f},{r + 2 * np.sin(2 * np.pi * 3 * r / 60 * ti):.4f}\n")
    return path


def tree_snapshot(folder: Path) -> dict[str, tuple[int, int]]:
    """Every file under ``folder`` (relative path -> size, mtime_ns)."""
    out = {}
    for p in sorted(folder.rglob("*")):
        if p.is_file():
            st = p.stat()
            out[p.relative_to(folder).as_posix()] = (st.st_size, st.st_mtime_ns)
    return out
