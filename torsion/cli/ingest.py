"""``torsion ingest``: the command line of the ingest package (argparse only at import time)."""

from __future__ import annotations

import argparse


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "ingest",
        help="read test logs into signals, speed channels and acceleration runs",
        description=(
            "Read test logs (MCAP, MF4, BLF, ASC, TRC, candump .log, CSV, .npy/.npz) or a campaign "
            "manifest (.toml) and write signals.parquet, runs.csv, runs/<run>.csv and "
            "summary.json to --out. A file that cannot be read is listed in the summary; the "
            "others are still ingested."
        ),
    )
    parser.add_argument(
        "inputs", nargs="+", metavar="MANIFEST_OR_FILES", help="a manifest .toml or log files"
    )
    parser.add_argument("--out", required=True, metavar="DIR", help="output folder (created)")
    parser.add_argument(
        "--dbc", metavar="FILE", help="DBC for CAN decoding (default: the workbench's J1939 DBC)"
    )
    parser.add_argument(
        "--strict",
        action="store_true",
        help="malformed lines and truncated files are errors, and so is any other warning",
    )
    parser.add_argument(
        "--quiet", action="store_true", help="no progress lines and no warnings on stderr"
    )
    parser.set_defaults(func=run_ingest)


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}" + ("" if n == 1 else "s")


def _failure_text(failure: dict) -> str:
    """What went wrong with one file, without its name twice: a message that names the file
    (the workbench's errors do) is shown without the exception's class."""
    text, file = str(failure["error"]), str(failure["file"])
    kind, sep, message = text.partition(": ")
    if sep and kind.isidentifier() and message.startswith(file + ": "):
        return message[len(file) + 2 :]
    return text


def run_ingest(args: argparse.Namespace) -> int:
    from pathlib import Path

    from torsion.cli.notices import notices_of
    from torsion.ingest.errors import IngestError
    from torsion.ingest.manifest import load_manifest, manifest_from_files
    from torsion.ingest.pipeline import ingest_batch

    manifests = [p for p in args.inputs if Path(p).suffix.lower() == ".toml"]
    if manifests and len(args.inputs) > 1:
        raise IngestError("give either one manifest (.toml) or log files, not both")
    if not manifests and not any(Path(p).is_file() for p in args.inputs):
        # nothing to ingest at all: a usage error before any output folder is made
        from torsion.ingest.readers import not_a_file

        raise IngestError("; ".join(not_a_file(Path(p)) for p in args.inputs))
    manifest = load_manifest(manifests[0]) if manifests else manifest_from_files(args.inputs)
    if args.dbc and not Path(args.dbc).is_file():
        raise IngestError(f"--dbc {args.dbc}: file not found")
    summary = ingest_batch(
        manifest, args.out, dbc=args.dbc, strict=args.strict, progress=not args.quiet
    )
    read = len(summary["files"])
    print(
        f"ingested {read} of {read + len(summary['failures'])} files: "
        f"{_count(summary['runs'], 'run')}, {_count(len(summary['warnings']), 'warning')} "
        f"-> {args.out}"
    )
    for failure in summary["failures"]:
        print(f"  failed: {failure['file']}: {_failure_text(failure)}")
    # a failed file is listed above: its "not ingested" warning (kept in summary.json) is not
    # printed a third time
    failed = tuple(f"{failure['file']}: not ingested: " for failure in summary["failures"])
    shown = [w for w in summary["warnings"] if not str(w).startswith(failed)] if failed else None
    notices_of(args).extend(
        summary["warnings"] if shown is None else shown, where=Path(args.out) / "summary.json"
    )
    return 1 if summary["failures"] else 0
