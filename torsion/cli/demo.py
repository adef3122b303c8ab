"""``torsion demo``: the whole workbench on the shipped sample campaign (the chain is
:mod:`torsion.workflow.demo`)."""

from __future__ import annotations


def register(subparsers) -> None:
    from torsion.workflow import demo

    p = subparsers.add_parser(
        "demo",
        help="run the whole workbench on the shipped sample campaign (simulated data)",
        description=demo.__doc__.split("\n\n")[1],
    )
    p.add_argument(
        "--out", default=demo.DEFAULT_OUT, help=f"results folder (default {demo.DEFAULT_OUT})"
    )
    p.add_argument(
        "--sample",
        default=None,
        help="sample campaign folder with its manifest.toml (default: the shipped one)",
    )
    p.add_argument("--no-rrd", action="store_true", help="skip the rerun recording")
    p.add_argument(
        "--resume", action="store_true", help="skip stages finished before with the same inputs"
    )
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    p.add_argument(
        "--quiet", action="store_true", help="no progress lines and no warnings on stderr"
    )
    p.set_defaults(func=cmd_demo)


def cmd_demo(args) -> int:
    from torsion.cli.notices import notices_of
    from torsion.workflow.demo import run_demo, sample_folder

    result = run_demo(
        args.out,
        args.sample,
        quiet=args.quiet,
        recording=not args.no_rrd,
        workers=args.workers,
        resume=args.resume,
    )
    notices = notices_of(args)
    notices.extend(result.warnings, where=result.warnings_file)
    notices.relative_to(result.out, args.sample or sample_folder())  # the campaign's files
    return 0
