"""CAN log ingest against python-can's ``LogReader`` (issue 29: >= 10x).

A candump ``-L`` log of ``--mb`` MB (the J1939 bus of ``benchmarks/ingest.py``'s generator) and
the same frames in plain candump, and (its first ``--other-frames`` frames) in ASC, TRC, python-can
CSV and BLF (written by python-can's writers), are read three ways, interleaved, ``--repeats``
times each, and the min of each is printed: the workbench's reader (``ingest.canlogs``: the
frames table, checked), python-can's ``can.LogReader`` iterating the same file (its messages
only, the floor the issue names; plain candump, which python-can does not read: the line loop
the reader had before), and the file's bytes read into memory (the machine's floor). Each line
gives the ratio and the load average.

Run: python benchmarks/canlogs.py [--mb 60] [--repeats 5]
     [--format asc|trc|csv|candump|blf|all, or a comma list; candump is -L and plain]
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from ingest import write_candump  # benchmarks/ingest.py: the generated J1939 bus


def _python_can(path: Path) -> int:
    import can

    n = 0
    for _ in can.LogReader(str(path)):
        n += 1
    return n


def _ours(path: Path) -> int:
    from torsion.ingest import canlogs

    readers = {
        ".log": canlogs.read_candump,
        ".asc": canlogs.read_asc,
        ".trc": canlogs.read_trc,
        ".csv": canlogs.read_can_csv,
        ".blf": canlogs.read_blf,
    }
    return len(readers[path.suffix](path).can_frames)


def _reference(path: Path) -> int:
    """The line loop the candump readers had before the vectorised blocks."""
    from torsion.ingest import canlogs

    canlogs.VECTORISED_CANDUMP = False
    try:
        return _ours(path)
    finally:
        canlogs.VECTORISED_CANDUMP = True


def _bytes(path: Path) -> int:
    return len(path.read_bytes())


def _convert(source: Path, folder: Path, fmt: str, frames: int) -> Path:
    """The candump log's frames in another text format, written by python-can."""
    import can

    if fmt == "plain":
        out = folder / "plain.log"
        with open(source) as src, open(out, "w") as dst:
            for line in src:
                stamp, channel, body = line.split()
                ident, data = body.split("#")
                pairs = " ".join(data[i : i + 2] for i in range(0, len(data), 2))
                dst.write(f" {stamp}  {channel}  {ident:>8}   [{len(data) // 2}]  {pairs}\n")
        return out
    out = folder / f"log.{fmt}"
    with can.Logger(str(out)) as writer:
        for i, msg in enumerate(can.LogReader(str(source))):
            if i >= frames:
                break
            writer.on_message_received(msg)
    return out


FORMATS = {"candump": ["log", "plain"], "asc": ["asc"], "trc": ["trc"], "csv": ["csv"]}
FORMATS["blf"] = ["blf"]


def _formats(text: str) -> list[str]:
    """The formats of ``--format``: names of FORMATS (``all``: every one), comma separated."""
    names = list(FORMATS) if text == "all" else text.split(",")
    unknown = [n for n in names if n not in FORMATS]
    if unknown:
        raise SystemExit(f"--format: unknown {unknown} (known: {', '.join(FORMATS)}, all)")
    return [fmt for name in names for fmt in FORMATS[name]]


def _load() -> float:
    return os.getloadavg()[0] if hasattr(os, "getloadavg") else float("nan")


def _timed(fn, path: Path) -> float:
    t0 = time.perf_counter()
    fn(path)
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--mb", type=float, default=60.0)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--format", default="all", help="asc|trc|csv|candump|blf|all, or a list")
    parser.add_argument(
        "--other-frames",
        type=int,
        default=200_000,
        help="frames in the ASC, TRC and CSV logs (python-can's writers are slow)",
    )
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        log = folder / "bus.log"
        frames = write_candump(log, args.mb)
        _ours(folder.joinpath("bus.log"))  # imports outside the timing
        _python_can(log)
        print(f"load average at the start: {_load():.1f} on {os.cpu_count()} cores")
        for fmt in _formats(args.format):
            path = log if fmt == "log" else _convert(log, folder, fmt, args.other_frames)
            size = path.stat().st_size
            # python-can does not read plain candump: there the floor is the former line loop
            floor, name = (
                (_reference, "the line loop")
                if fmt == "plain"
                else (
                    _python_can,
                    "python-can LogReader",
                )
            )
            ours_n, theirs_n = _ours(path), floor(path)
            best = {"ours": float("inf"), "floor": float("inf"), "bytes": float("inf")}
            for _ in range(args.repeats):
                best["ours"] = min(best["ours"], _timed(_ours, path))
                best["floor"] = min(best["floor"], _timed(floor, path))
                best["bytes"] = min(best["bytes"], _timed(_bytes, path))
            mb = size / 1e6
            print(
                f"{fmt:5s} {mb:6.1f} MB, {ours_n} frames ({name} {theirs_n}): torsion "
                f"{best['ours']:.3f} s ({mb / best['ours']:.0f} MB/s); {name} "
                f"{best['floor']:.3f} s ({mb / best['floor']:.1f} MB/s); reading the file "
                f"{best['bytes']:.4f} s ({mb / best['bytes']:.0f} MB/s); ratio "
                f"{best['floor'] / best['ours']:.1f}x {name} (issue 29: >= 10x python-can), "
                f"{best['ours'] / best['bytes']:.0f}x the file read (min of {args.repeats} "
                f"interleaved runs; load average {_load():.1f})",
                flush=True,
            )
        del frames


if __name__ == "__main__":
    main()
