"""``torsion report``: the validation report and the rerun recording of a results folder.

Registration imports only argparse; jinja2, matplotlib and rerun are imported when the command
runs, so ``torsion --help`` stays fast.
"""

from __future__ import annotations

import argparse

DESCRIPTION = """\
Render a campaign's results folder (as torsion run writes it: ingest/, tracking/, simulation/,
calibration/, parameters/) as one self-contained HTML validation report (figures inline, no
network, opens offline in any browser) and optionally a rerun recording of every signal. Parts
that are missing are missing sections, never errors. Deviations are (simulated - measured) /
measured in %, as the study states its validation (+6.25 % frequency, +3.75 % amplitude).
"""


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "report",
        help="validation report (self-contained HTML) and rerun recording of a results folder",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("results_dir", metavar="RESULTS_DIR", help="the campaign's results folder")
    parser.add_argument(
        "--html", metavar="FILE", help="the HTML report to write (default RESULTS_DIR/report.html)"
    )
    parser.add_argument("--rrd", metavar="FILE", help="also write a rerun recording (.rrd)")
    parser.add_argument(
        "--places",
        default="gearbox_input",
        metavar="NAMES",
        help="places whose colormaps are drawn, comma-separated (default gearbox_input)",
    )
    parser.add_argument(
        "--frequency-tolerance",
        type=float,
        default=8.0,
        metavar="PCT",
        help="a case agrees when the resonant frequency deviates at most this much (default 8)",
    )
    parser.add_argument(
        "--amplitude-tolerance",
        type=float,
        default=20.0,
        metavar="PCT",
        help="… and the peak amplitude at most this much (default 20)",
    )
    parser.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help="processes drawing the figures (default: all cores; 1 = serial)",
    )
    parser.add_argument("--preset", help="the preset the parameter files are layered over")
    parser.add_argument("--title", help="title of the report")
    parser.set_defaults(func=run_report)


def run_report(args: argparse.Namespace) -> int:
    from pathlib import Path

    from torsion.cli.notices import notices_of
    from torsion.errors import InputError
    from torsion.reports.report.html import warning_texts, write_report
    from torsion.reports.report.results import incomplete_stages

    places = [p.strip() for p in args.places.split(",") if p.strip()]
    if not places:
        raise InputError("--places: give at least one place, e.g. gearbox_input")
    for option in ("frequency_tolerance", "amplitude_tolerance"):
        if not getattr(args, option) > 0:
            raise InputError(f"--{option.replace('_', '-')}: expected a positive percentage")
    if args.workers is not None and args.workers < 1:
        raise InputError("--workers: expected 1 or more")
    results_dir = Path(args.results_dir)
    if not results_dir.is_dir():
        raise FileNotFoundError(f"{results_dir}: no such results folder")
    html = Path(args.html) if args.html else results_dir / "report.html"
    notices_of(args).extend(incomplete_stages(results_dir))
    stats = write_report(
        results_dir,
        html,
        workers=args.workers,
        colormap_places=places,
        frequency_tolerance_pct=args.frequency_tolerance,
        amplitude_tolerance_pct=args.amplitude_tolerance,
        preset=args.preset,
        title=args.title,
        progress=not getattr(args, "quiet", False),
    )
    print(
        f"wrote {stats.path}: {stats.cases} cases, {stats.figures} figures, "
        f"{stats.bytes / 1e6:.1f} MB, {stats.warnings} warnings ({stats.seconds:.1f} s)"
    )
    notices_of(args).extend(warning_texts(stats.context), where=stats.path)
    if args.rrd:
        from torsion.reports.recording import record_results

        path = record_results(results_dir, args.rrd, colormap_places=places, preset=args.preset)
        print(f"wrote {path} ({path.stat().st_size / 1e6:.1f} MB); open it with 'rerun {path}'")
    return 0
