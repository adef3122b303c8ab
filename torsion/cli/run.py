"""``torsion run``: the whole chain on the user's own campaign manifest
(:mod:`torsion.workflow.campaign`)."""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "run",
        help="the whole chain on your campaign: ingest, track, calibrate, simulate, report",
        description=(
            "Ingest the manifest's logs, track every run once (the manifest's [tracking] table), "
            "calibrate what its [calibration] table names, simulate every measured case under "
            "its own conditions, track the simulations with the same settings, and write the "
            "report and the recording into --out (layout: torsion.workflow.campaign)."
        ),
    )
    p.add_argument("manifest", metavar="CAMPAIGN.toml", help="the campaign manifest")
    p.add_argument("--out", required=True, metavar="DIR", help="results folder")
    p.add_argument(
        "--resume", action="store_true", help="skip stages finished before with the same inputs"
    )
    p.add_argument("--workers", type=int, default=None, help="processes (default: all cores)")
    p.add_argument("--no-rrd", action="store_true", help="skip the rerun recording")
    p.add_argument(
        "--orders",
        metavar="ORDER[,ORDER…]",
        default=None,
        help="engine orders to track and whose resonances are the calibration targets "
        "(overrides the manifest's [tracking] and [calibration] orders; default 3). A CAN "
        "engine speed at 100 Hz carries order 3 up to ~900 rpm only; pickup or encoder "
        "channels carry all",
    )
    p.add_argument(
        "--quiet", action="store_true", help="no progress lines and no warnings on stderr"
    )
    p.set_defaults(func=cmd_run)


def cmd_run(args: argparse.Namespace) -> int:
    from torsion.cli.notices import notices_of
    from torsion.workflow.campaign import load_plan, run_campaign

    def say(text: str) -> None:
        if not args.quiet:
            print(text, file=sys.stderr, flush=True)

    plan = load_plan(args.manifest)
    if args.orders is not None:
        from dataclasses import replace

        from torsion.calib.targets import as_orders
        from torsion.workflow.campaign import CampaignError

        if plan.calibration is None:
            raise CampaignError(
                f"--orders {args.orders}: {args.manifest} has no [calibration] table (add one "
                "naming the free parameters, or leave --orders out)"
            )
        orders = as_orders(args.orders)
        calibration = replace(plan.calibration, orders=orders)
        # the campaign's orders: tracked (a CAN engine speed cannot carry order 3) and calibrated
        plan = replace(plan, calibration=calibration, tracking=plan.tracking.with_(orders=orders))
    result = run_campaign(
        plan,
        args.out,
        resume=args.resume,
        workers=args.workers,
        recording=not args.no_rrd,
        quiet=args.quiet,
        say=say,
    )
    stats = result.report
    print(f"campaign:  {plan.name} ({len(result.runs)} runs)")
    if result.calibration is not None:
        from torsion.cli.calibrate import print_parameters, print_quality
        from torsion.display import number

        c = result.calibration
        print(
            f"calibrate: {', '.join(c.free) or '-'}; χ²/dof "
            + (number(c.chi2_per_dof, 3) if math.isfinite(c.chi2_per_dof) else "-")
            + f" ({c.folder / 'parameters.toml' if c.folder else 'calibration/parameters.toml'})"
        )
        print_parameters(c)  # as torsion calibrate prints them
        print_quality(c)
    elif plan.calibration is None:
        print(
            f"calibrate: none: {args.manifest} has no [calibration] table (add one naming the "
            "free parameters, see the README's 'torsion run'); simulated with the preset"
        )
    print(f"report:    {stats.path} ({stats.cases} cases, {stats.figures} figures)")
    if not args.no_rrd:
        print(f"recording: {result.out / 'recording.rrd'}")
    print(
        "time:      "
        + ", ".join(f"{k} {v:.1f} s" for k, v in result.timings.items())
        + (f"; skipped (--resume): {', '.join(result.skipped)}" if result.skipped else "")
    )
    notices = notices_of(args)
    notices.extend(result.warnings, where=result.warnings_file)
    notices.relative_to(result.out, Path(args.manifest).parent)  # the campaign's files
    return 0
