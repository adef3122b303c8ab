"""The ``torsion`` command line: a thin layer that parses arguments and calls the packages.

Each module of :mod:`torsion.cli` has ``register(subparsers)``; it adds its subcommands and sets
``func`` on each. Registration imports nothing heavy: the work (numpy, scipy,
python-can, matplotlib …) is imported inside the command functions, so ``torsion --help`` is fast.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import re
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
    "torsion.cli.live",
)

# the module that registers each command: a command's parser needs its own module only, so
# `torsion simulate` does not import the other commands' modules and their defaults (checked
# against the modules' registrations by tests/cli/test_lazy_commands.py)
COMMANDS = {
    "params": "torsion.cli.model",
    "modes": "torsion.cli.model",
    "campbell": "torsion.cli.model",
    "simulate": "torsion.cli.model",
    "response": "torsion.cli.model",
    "ingest": "torsion.cli.ingest",
    "track": "torsion.cli.track",
    "calibrate": "torsion.cli.calibrate",
    "optimize": "torsion.cli.calibrate",
    "report": "torsion.cli.report",
    "run": "torsion.cli.run",
    "demo": "torsion.cli.demo",
    "live": "torsion.cli.live",
}
TOP_FLAGS = ("--debug",)  # the top-level options that may stand before the command


def command_of(argv: list[str]) -> str | None:
    """The command ``argv`` names (its first word after the top-level flags), or None (help,
    --version, no command, or a word that is no command: the full parser answers those)."""
    for word in argv:
        if word in TOP_FLAGS:
            continue
        return word if word in COMMANDS else None
    return None


# options naming what a command reads and what it writes (the check that no output is an input)
INPUT_OPTIONS = (
    "inputs",
    "file",
    "params",
    "pressure_table",
    "dbc",
    "campaign",
    "targets",
    "results_dir",
    "manifest",
)
OUTPUT_OPTIONS = {
    "out": "--out",
    "json": "--json",
    "plot": "--plot",
    "html": "--html",
    "rrd": "--rrd",
    "summary": "--summary",
}
# outputs checked only for being writable (a test log written by live: its own rules)
WRITE_ONLY_OPTIONS = {"save": "--save"}
# outputs a command writes when their option is not given: command -> (the option, the input
# folder it then goes in, its name there)
DEFAULT_OUTPUTS = {"report": ("html", "results_dir", "report.html")}
# outputs that are folders, per command (the others are files)
FOLDER_OUTPUTS = {
    "ingest": {"--out"},
    "calibrate": {"--out"},
    "demo": {"--out"},
    "optimize": {"--out"},
    "track": {"--plot", "--out"},
    "run": {"--out"},
}

BUG_REPORT = "a defect of the workbench: please report it with the command line"


def _inputs(args: argparse.Namespace) -> list[str]:
    found: list[str] = []
    for name in INPUT_OPTIONS:
        value = getattr(args, name, None)
        if value is None:
            continue
        found += [str(v) for v in value] if isinstance(value, list | tuple) else [str(value)]
    return found


def check_io(args: argparse.Namespace) -> None:
    """No output option of the command may name (or hard-link to) one of its inputs, and every
    output must be writable (checked before any work: its folder exists or can be made, and
    takes a new file)."""
    from torsion import fileio, output_checks

    outputs = {
        flag: getattr(args, dest)
        for dest, flag in OUTPUT_OPTIONS.items()
        if getattr(args, dest, None)
    }
    inputs = _inputs(args)
    output_checks.check_outputs(
        outputs,
        inputs,
        force=getattr(args, "force", False),
        output_folders=FOLDER_OUTPUTS.get(args.command, ()),
    )
    for dest, flag in WRITE_ONLY_OPTIONS.items():
        if getattr(args, dest, None):
            output_checks.check_writable(getattr(args, dest), flag)
    default = DEFAULT_OUTPUTS.get(args.command)
    if default and not getattr(args, default[0], None) and getattr(args, default[1], None):
        from pathlib import Path

        folder = Path(getattr(args, default[1]))
        if folder.is_dir():  # else the command names the missing input
            output_checks.check_writable(folder / default[2], f"--{default[0]} (default)")
    fileio.clear_protected()
    fileio.protect_inputs(inputs)


@contextlib.contextmanager
def _stdout_for_data(args: argparse.Namespace):
    """An output given as ``-`` goes to the standard output; the command's own lines then go
    to stderr, so that the data stays clean (``torsion params --json - | jq``)."""
    from torsion import fileio

    folders = FOLDER_OUTPUTS.get(args.command, ())
    dashed = [flag for dest, flag in OUTPUT_OPTIONS.items() if str(getattr(args, dest, "")) == "-"]
    for flag in dashed:
        if flag in folders:
            raise fileio.OutputError(f"{flag} -: a results folder cannot be the standard output")
    if len(dashed) > 1:
        raise fileio.OutputError(f"{' and '.join(dashed)} -: only one output can be stdout")
    if not dashed:
        yield
        return
    fileio.STDOUT_STREAMS.append(sys.stdout)
    try:
        with contextlib.redirect_stdout(sys.stderr):
            yield
    finally:
        fileio.STDOUT_STREAMS.pop()


def plain(text: str | None) -> str | None:
    """A docstring's text as a terminal shows it: ``x`` and :func:`x` (reST markup) as x."""
    if not text:
        return text
    text = re.sub(r":[a-z]+:`~?([^`]+)`", r"\1", text)
    return re.sub(r"``([^`]+)``", r"\1", text)


def _one_line(exc: BaseException) -> str:
    text = " ".join(str(exc).split()) or type(exc).__name__
    return text


def _version() -> str:
    from torsion import __version__

    return __version__


class _VersionAction(argparse.Action):
    """``--version``: the installed version, looked up only when asked."""

    def __init__(self, option_strings, dest=argparse.SUPPRESS, **kwargs):
        kwargs.setdefault("help", "show the version and exit")
        super().__init__(option_strings, dest, nargs=0, default=argparse.SUPPRESS, **kwargs)

    def __call__(self, parser, namespace, values, option_string=None):
        parser._print_message(f"torsion {_version()}\n", sys.stdout)  # as argparse's own
        parser.exit()


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The ``torsion`` parser: every command's, or with ``command`` only the module that
    registers it (the other commands are then unknown to it)."""
    parser = argparse.ArgumentParser(
        prog="torsion",
        description="Torsional-vibration workbench: test logs to calibrated powertrain models.",
    )
    parser.add_argument("--version", action=_VersionAction)
    parser.add_argument(
        "--debug", action="store_true", help="show the full traceback when a command fails"
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in (COMMANDS[command],) if command in COMMANDS else COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name and (name == exc.name or name.startswith(exc.name + ".")):
                continue  # that package offers no commands yet
            raise
        module.register(subparsers)
    from torsion.cli.guards import add_limit_options
    from torsion.cli.notices import add_options as add_notice_options

    for name, sub in subparsers.choices.items():
        dests = {action.dest for action in sub._actions}
        if "out" in dests and "force" not in dests:
            sub.add_argument(
                "--force",
                action="store_true",
                help="write --out even where a measured log (MCAP, MF4, BLF, ASC, TRC, .log, "
                "CAN CSV) of that name is: it is overwritten (outputs of earlier runs are "
                "replaced without it)",
            )
        if "max_points" not in dests:
            add_limit_options(sub)
        add_notice_options(sub)  # --quiet, --strict: the one warnings rule (torsion.cli.notices)
        sub.description = plain(sub.description)  # help is plain text, not reST
        sub.set_defaults(command=name)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser(command_of(argv))
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    from torsion.cli.notices import Notices, WarningsAsErrors, emit
    from torsion.errors import TorsionError

    args.notices = Notices()
    try:
        from torsion.cli.guards import check

        check(args)
        check_io(args)
        with _stdout_for_data(args):
            result = args.func(args)
        from torsion import fileio

        args.notices.extend(fileio.STAGE_WARNINGS)  # index entries not trusted, left alone
        emit(args, args.notices)  # after the command's progress and output
    except WarningsAsErrors as exc:
        print(f"torsion {args.command}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # the reader of our output went away (`torsion params | head`): not an error
        sys.stderr.close()
        return 0
    except (TorsionError, ValueError, OSError) as exc:
        # the package errors name the file, key or option and what was expected (a bare
        # ValueError of a library check too)
        if args.debug:
            raise
        print(f"torsion {args.command}: error: {_one_line(exc)}", file=sys.stderr)
        return 2
    except MemoryError:
        if args.debug:
            raise
        print(
            f"torsion {args.command}: error: out of memory; make the grid, time span or output "
            "smaller (coarser --rpm-step, shorter --end-time, lower --rate) or use a machine "
            "with more memory",
            file=sys.stderr,
        )
        return 2
    except KeyboardInterrupt:
        print("torsion: interrupted", file=sys.stderr)
        end_children()
        return 130
    except Exception as exc:  # a defect: one short line, the traceback only under --debug
        if args.debug:
            raise
        print(
            f"torsion {args.command}: internal error ({type(exc).__name__}: "
            f"{_one_line(exc)[:160]}); {BUG_REPORT}; 'torsion --debug {args.command} …' "
            "shows the traceback",
            file=sys.stderr,
        )
        return 3
    finally:
        from torsion import fileio

        fileio.clear_protected()
        fileio.STAGE_WARNINGS.clear()
    return int(result or 0)


def end_children(grace_s: float | None = None) -> None:
    """After Ctrl-C: end the worker processes still alive (a pool the command did not close),
    after a short grace, so that the exit handlers (which join every child) do not wait on one
    and none outlives the command. Pools close themselves first (torsion.deploy.close_pool)."""
    if "multiprocessing" not in sys.modules:
        return
    import multiprocessing

    from torsion.deploy import POOL_GRACE_S, end_processes

    end_processes(multiprocessing.active_children(), POOL_GRACE_S if grace_s is None else grace_s)


def console() -> None:
    """The ``torsion`` command: :func:`main`, then a quick exit.

    A process that loaded numba's compiler spends ~0.15 s tearing down its objects at exit, after
    every output is written and closed. Once the exit handlers have run (``atexit``: logging,
    multiprocessing, dask, rerun) and the standard streams are flushed, nothing is left to do, so
    the process ends there. It exits the normal way while another thread still runs, or under a
    profiler or tracer (which write their results at teardown). A flush that fails (a full disk)
    is an error, exit 120, as Python's own; a reader that went away is not.
    """
    import atexit
    import os
    import threading

    code = main()
    run_exit_handlers = getattr(atexit, "_run_exitfuncs", None)
    others = [t for t in threading.enumerate() if t is not threading.main_thread() and t.is_alive()]
    watched = sys.getprofile() is not None or sys.gettrace() is not None
    if run_exit_handlers is None or watched or any(not t.daemon for t in others):
        sys.exit(code)
    run_exit_handlers()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except BrokenPipeError:  # the reader went away (`torsion params | head`): not an error
            pass
        except ValueError:  # closed: nothing to flush
            pass
        except OSError as exc:
            with contextlib.suppress(OSError, ValueError):
                print(f"torsion: error: could not write the output: {exc}", file=sys.stderr)
            code = code or 120
    os._exit(code)


if __name__ == "__main__":
    console()
