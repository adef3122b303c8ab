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
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.set_defaults(func=demo.cmd_demo)
