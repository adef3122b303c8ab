"""The ``torsion`` command line: a thin layer that parses arguments and calls the packages.

Each module of :mod:`torsion.cli` has ``register(subparsers)``; it adds its subcommands and sets
``func`` on each. Registration imports nothing heavy: the work (numpy, scipy,
python-can, matplotlib …) is imported inside the command functions, so ``torsion --help`` is fast.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# Packages whose ``cli`` module adds subcommands, in the order of the pipeline.
COMMAND_MODULES = (
    "torsion.cli.model",
    "torsion.cli.ingest",
    "torsion.cli.track",
    "torsion.cli.calibrate",
    "torsion.cli.report",
    "torsion.cli.run",
    "torsion.cli.demo",
)


class UserError(Exception):
    """An error the user can act on; printed without a traceback."""


def _version() -> str:
    from torsion import __version__

    return __version__


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="torsion",
        description="Torsional-vibration workbench: test logs to calibrated powertrain models.",
    )
    parser.add_argument("--version", action="version", version=f"torsion {_version()}")
    parser.add_argument(
        "--debug", action="store_true", help="show the full traceback when a command fails"
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name and (name == exc.name or name.startswith(exc.name + ".")):
                continue  # that package offers no commands yet
            raise
        module.register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        result = args.func(args)
    except BrokenPipeError:
        # the reader of our output went away (`torsion params | head`): not an error
        sys.stderr.close()
        return 0
    except (ValueError, OSError, UserError) as exc:
        # ValueError subclasses carry the package errors (ParameterError, NetworkError, …) whose
        # messages name the file, key or option and what was expected.
        if args.debug:
            raise
        print(f"torsion {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("torsion: interrupted", file=sys.stderr)
        return 130
    return int(result or 0)


if __name__ == "__main__":
    sys.exit(main())
