"""``torsion live``: a CAN bus or a replayed log tracked as it arrives (docs/live.md).

Registration imports only argparse; the live package (numpy, python-can, rerun …) is imported
when the command runs.
"""

from __future__ import annotations

import argparse

from torsion.errors import TorsionError

DESCRIPTION = """\
Read one or more sources into one time-stamped stream and track it as it arrives: speed from
pulses (tooth spacing learned over the first revolutions, then frozen), runs detected as they
happen (gear from ETC2 or the speed ratio, throttle, load from CVW), one order-map column per
completed rpm increment and a short-window order cut, and at each run's end the offline
tracking of the run with the same settings as 'torsion track'. With --params (or a calibration
folder) the model's like-for-like prediction for the detected gear and load is drawn beside
the measurement and a warning is given when the measurement leaves its band.

Sources: --can INTERFACE:CHANNEL (python-can: socketcan, pcan, vector, virtual ...), or
--replay LOG --rate 1|10|max (CAN frames through MessageSync onto a virtual bus, pulses and
speeds in timed chunks). Sinks: --serve, --connect URL, --spawn, --rrd FILE (rerun), --save
FILE.mcap (every frame and chunk as it arrives), --summary FILE.json (at the end, also after
Ctrl-C or SIGTERM).
"""


class CommandLineError(TorsionError, ValueError):
    """A command-line value that cannot be used; the message names the option."""


def register(subparsers) -> None:
    from torsion.ingest.tracking.settings import DEFAULTS as d

    parser = subparsers.add_parser(
        "live",
        help="track a CAN bus or a replayed log as it arrives, into the rerun viewer",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    _add_sources(parser.add_argument_group("sources"))
    _add_model_and_sinks(parser)
    _add_tracking(parser.add_argument_group("tracking"), d)
    parser.set_defaults(func=run_live)


def _add_sources(source) -> None:
    """The sources: a bus, or a replayed log with what it needs."""
    source.add_argument(
        "--can",
        action="append",
        metavar="INTERFACE:CHANNEL",
        default=[],
        help="a python-can interface, e.g. socketcan:can0 (repeatable)",
    )
    source.add_argument("--bitrate", type=int, help="bus bitrate [bit/s] for --can")
    source.add_argument("--replay", metavar="LOG", help="replay a log the workbench reads")
    source.add_argument(
        "--rate",
        default="1",
        choices=("1", "10", "max"),
        help="replay speed: real time, ten times, or as fast as processed",
    )
    source.add_argument(
        "--repeat",
        type=int,
        default=1,
        metavar="N",
        help="replay the log N times back to back (default 1)",
    )
    source.add_argument(
        "--manifest",
        metavar="TOML",
        help="a campaign manifest: its [[sensors]] (teeth, keep_orders) and "
        "speed_rate_hz over the log's own sensor metadata",
    )
    source.add_argument("--dbc", metavar="FILE", help="J1939 DBC (default the workbench's)")


def _add_model_and_sinks(parser) -> None:
    """The model beside the measurement, and where everything goes."""
    model = parser.add_argument_group("model")
    model.add_argument(
        "--params",
        metavar="FILE_OR_DIR",
        help="calibrated parameters (a parameters TOML or a calibration folder)",
    )
    model.add_argument(
        "--band",
        dest="band_pct",
        type=float,
        default=25.0,
        metavar="PERCENT",
        help="the prediction's band, +/- percent of its amplitude (default 25)",
    )
    out = parser.add_argument_group("sinks")
    out.add_argument(
        "--serve",
        action="store_true",
        help="serve a gRPC stream on --port that a viewer can connect to at any time "
        "(rerun rerun+http://HOST:PORT/proxy); after a replay's end it keeps serving until "
        "Ctrl-C or SIGTERM",
    )
    out.add_argument(
        "--connect",
        metavar="URL",
        help="send to a running rerun viewer or gRPC server, rerun+http://HOST:PORT/proxy",
    )
    out.add_argument(
        "--spawn", action="store_true", help="start the rerun viewer on --port (needs a display)"
    )
    out.add_argument(
        "--port",
        type=int,
        default=9876,
        help="port of the --serve server or of the --spawn viewer (default 9876)",
    )
    out.add_argument("--rrd", metavar="FILE", help="write the recording to FILE.rrd")
    out.add_argument("--save", metavar="FILE.mcap", help="write everything received as a test log")
    out.add_argument("--summary", metavar="FILE.json", help="write the summary JSON at the end")


def _add_tracking(tracking, d) -> None:
    """How the stream is tracked, live and at each run's end (``d``: the tracking defaults)."""
    orders = ",".join(f"{o:g}" for o in d.orders)
    tracking.add_argument(
        "--orders",
        help=f"orders to cut (default: the --manifest's [tracking], else {orders})",
    )
    tracking.add_argument(
        "--rpm-step",
        type=float,
        help="rpm increment of the offline tracking (default: the --manifest's [tracking], "
        f"else {d.rpm_step:g})",
    )
    tracking.add_argument(
        "--method",
        choices=("map", "vkf"),
        help=f"offline tracking method (default: the --manifest's [tracking], else {d.method})",
    )
    tracking.add_argument(
        "--map-step",
        type=float,
        default=25.0,
        metavar="RPM",
        help="rpm increment of the live order map (default 25)",
    )
    tracking.add_argument(
        "--map-revolutions",
        type=int,
        default=8,
        metavar="N",
        help="revolutions of the live order cut's window (default 8)",
    )


def _params_file(path: str | None) -> str | None:
    from pathlib import Path

    if path is None:
        return None
    p = Path(path)
    if p.is_dir():
        candidate = p / "parameters.toml"
        if not candidate.is_file():
            raise CommandLineError(f"--params {path}: a folder without parameters.toml")
        return str(candidate)
    if not p.is_file():
        raise CommandLineError(f"--params {path}: no such file")
    return str(p)


def run_live(args: argparse.Namespace) -> int:
    import signal
    import threading

    from torsion.cli.notices import notices_of
    from torsion.workflow.live.cli_support import (
        build_session,
        print_summary,
        summary_warnings,
        write_summary,
    )

    if not args.can and not args.replay:
        raise CommandLineError("give a source: --can INTERFACE:CHANNEL or --replay LOG")
    if args.repeat < 1:
        raise CommandLineError(f"--repeat {args.repeat}: expected 1 or more")
    if not 0 < args.port < 65536:
        raise CommandLineError(f"--port {args.port}: expected 1 to 65535")
    if not 0 < args.band_pct < 100:
        raise CommandLineError(f"--band {args.band_pct}: expected a percentage between 0 and 100")
    orders = (
        None
        if args.orders is None
        else tuple(float(o) for o in args.orders.replace(";", ",").split(",") if o.strip())
    )
    session = build_session(args, orders, _params_file(args.params))

    signalled = threading.Event()

    def stop(signum, frame):  # Ctrl-C, SIGTERM: end cleanly (log closed, recording flushed)
        signalled.set()
        session.stop()

    previous = {s: signal.signal(s, stop) for s in (signal.SIGINT, signal.SIGTERM)}
    names = ", ".join(source.name for source in session.sources)
    print(f"streaming from {names}; Ctrl-C or SIGTERM ends it", flush=True)
    try:
        summary = session.run()
        if args.summary:
            print(f"wrote {write_summary(args.summary, summary)}")
        print_summary(summary)
        # on stderr at the end, grouped by kind as every command's (torsion.cli.notices)
        notices_of(args).extend(summary_warnings(summary), where=args.summary)
        serving = session.viewer is not None and session.viewer.serving
        if serving and not signalled.is_set():
            # the warnings now, not after the wait for viewers
            from torsion.cli.notices import Notices, emit

            emit(args, notices_of(args))
            args.notices = Notices()
            _serve_until_stopped(session.viewer.url, signalled)
    finally:
        if session.viewer is not None:
            session.viewer.shutdown()
        for s, handler in previous.items():
            signal.signal(s, handler)
    return 0


def _serve_until_stopped(url: str, signalled) -> None:
    """After a replay's end, --serve keeps the recording for viewers connecting later."""
    print(
        f"the stream has ended; still serving {url} for a viewer to connect to: Ctrl-C or "
        "SIGTERM ends it",
        flush=True,
    )
    while not signalled.wait(0.5):
        pass
