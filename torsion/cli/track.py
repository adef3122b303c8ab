"""``torsion track``: order tracking of a run from the command line.

Registration imports only argparse; numpy, scipy and matplotlib are imported when the command
runs, so ``torsion --help`` stays fast.
"""

from __future__ import annotations

import argparse

from torsion.errors import TorsionError

DESCRIPTION = """\
Track speed channels against the reference speed: colormaps (frequency-rpm and order-rpm),
order cuts by map (RMS band sum) or Vold-Kalman filter, and per channel and order the critical
engine speed, resonant frequency (order x rpm / 60), peak amplitude and -3 dB width, plus the RMS
of the clutch relative speed (flywheel - gearbox_input). FILE_OR_RUN is a speed CSV ('time [s]'
then 'name [rpm]' columns), a test-log MCAP, or an ingested run (runs/<name>.csv or its
directory). Amplitudes are speed fluctuations in rpm (peak by default; RMS = peak / sqrt 2).

An ingest folder (runs.csv + runs/*.csv, what 'torsion ingest --out DIR' writes) is tracked run
by run with the same settings; each result is saved into --out DIR as <run>.json + <run>.npz
(the settings, the resonances and every array; reloadable). --out also saves a single run.
"""


class CommandLineError(TorsionError, ValueError):
    """A command-line value that cannot be used; the message names the option."""


def register(subparsers) -> None:
    # every default is TrackingSettings' own (settings.py documents each field): none restated
    from torsion.ingest.tracking.settings import DEFAULTS as d

    parser = subparsers.add_parser(
        "track",
        help="order tracking: colormaps, order cuts, resonances",
        description=DESCRIPTION,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("file", metavar="FILE_OR_RUN", nargs="?", help="speed CSV, MCAP or run")
    parser.add_argument(
        "--channels",
        nargs="+",
        metavar="NAME",
        help="channels to track, comma- or space-separated (default: all speed channels)",
    )
    parser.add_argument(
        "--reference", help="reference speed channel (default: flywheel, or the run's reference)"
    )
    orders = ",".join(f"{o:g}" for o in d.orders)
    parser.add_argument(
        "--orders", default=orders, help=f"orders to cut, e.g. 3,6,9 (default {orders})"
    )
    parser.add_argument(
        "--rpm-step",
        type=float,
        default=d.rpm_step,
        help=f"rpm increment of the tracking (default {d.rpm_step:g})",
    )
    parser.add_argument(
        "--amplitude",
        choices=("peak", "rms", "pp"),
        default=d.amplitude,
        help=f"amplitude format (default {d.amplitude}; rms = peak / sqrt 2, pp = 2 peak)",
    )
    parser.add_argument(
        "--method",
        choices=("map", "vkf"),
        default=d.method,
        help="order cuts from the maps (RMS band sum) or by Vold-Kalman filter "
        f"(default {d.method})",
    )
    parser.add_argument("--json", metavar="FILE", help="write the results as JSON (atomically)")
    parser.add_argument(
        "--out",
        metavar="DIR",
        help="save each tracking result (JSON + arrays .npz, with its settings) into DIR; "
        "required for an ingest folder",
    )
    parser.add_argument("--plot", metavar="DIR", help="write PNG colormaps and order-cut plots")
    _add_processing_options(parser.add_argument_group("processing settings"), d)
    parser.set_defaults(func=run_track)


def _add_processing_options(group, d) -> None:
    """The map and Vold-Kalman settings (defaults: ``d``, the TrackingSettings defaults)."""
    group.add_argument(
        "--frame",
        type=float,
        metavar="S",
        help="frequency-map frame length [s] (default: the frame over which the reference "
        "moves by 40 rpm at the run's sweep rate)",
    )
    group.add_argument(
        "--resolution", type=float, metavar="HZ", help="frequency-map resolution [Hz] (1/frame)"
    )
    group.add_argument(
        "--revolutions", type=float, metavar="N", help="order-map block length [revolutions]"
    )
    group.add_argument(
        "--window",
        choices=("hann", "flattop", "uniform"),
        default=d.window,
        help=f"(default {d.window})",
    )
    group.add_argument(
        "--correction",
        choices=("amplitude", "energy"),
        default=d.correction,
        help="window correction of the colormaps (cuts always sum energy-corrected lines)",
    )
    group.add_argument(
        "--db",
        action="store_true",
        default=d.db,
        help=f"colormaps in dB re {d.db_reference_rpm:g} rpm",
    )
    group.add_argument(
        "--band",
        metavar="WIDTH",
        help="map cut band, full width: in orders (e.g. 1) or Hz (e.g. 4Hz); default ±2 lines",
    )
    group.add_argument(
        "--cut-from",
        choices=("order", "frequency"),
        default=d.cut_from,
        help="map the 'map' cuts come from (default the order map)",
    )
    group.add_argument(
        "--bandwidth",
        metavar="HZ",
        help="Vold-Kalman full -3 dB bandwidth in Hz, or N%% of the order frequency "
        "(default: set from the resonance passage)",
    )
    group.add_argument(
        "--no-joint",
        dest="joint_neighbours",
        action="store_false",
        default=d.joint_neighbours,
        help="Vold-Kalman: do not track the adjacent engine half orders jointly (default: "
        "tracked jointly when the sweep leaves them distinguishable)",
    )
    group.add_argument(
        "--direction",
        choices=("auto", "up", "down"),
        default=d.direction,
        help="run-up or run-down (default auto: from the reference's trend)",
    )
    group.add_argument(
        "--natural-frequencies",
        metavar="HZ",
        help="natural frequencies to draw on the colormaps, e.g. 3.3,42.1",
    )


def _numbers(text: str, option: str) -> list[float]:
    values = []
    for part in text.replace(";", ",").split(","):
        part = part.strip()
        if not part:
            continue
        try:
            values.append(float(part))
        except ValueError:
            raise CommandLineError(
                f"{option}: expected numbers separated by commas (e.g. 3,6,9), found {part!r}"
            ) from None
    if not values:
        raise CommandLineError(f"{option}: expected at least one number, found {text!r}")
    return values


def _band(text: str | None) -> dict:
    if text is None:
        return {}
    t = text.strip().lower().replace(" ", "")
    try:
        if t.endswith("hz"):
            return {"band_hz": float(t[:-2])}
        return {"band_orders": float(t.removesuffix("orders").removesuffix("order"))}
    except ValueError:
        raise CommandLineError(
            f"--band: expected a full width in orders (e.g. 1) or Hz (e.g. 4Hz), found {text!r}"
        ) from None


def _bandwidth(text: str | None) -> dict:
    if text is None:
        return {}
    t = text.strip().lower().replace(" ", "")
    try:
        if t.endswith("%"):
            return {"bandwidth_fraction": float(t[:-1]) / 100.0}
        return {"bandwidth_hz": float(t.removesuffix("hz"))}
    except ValueError:
        raise CommandLineError(
            f"--bandwidth: expected Hz (e.g. 8) or a percentage of the order frequency "
            f"(e.g. 20%), found {text!r}"
        ) from None


def settings_from_args(args: argparse.Namespace, channels=None):
    """The :class:`TrackingSettings` the command line asks for."""
    from torsion.ingest.tracking.track import resolve_settings

    return resolve_settings(
        None,
        orders=tuple(_numbers(args.orders, "--orders")),
        method=args.method,
        rpm_step=args.rpm_step,
        amplitude=args.amplitude,
        channels=tuple(channels) if channels else None,
        reference=args.reference,
        window=args.window,
        correction=args.correction,
        db=args.db,
        frame_s=args.frame,
        resolution_hz=args.resolution,
        frame_revolutions=args.revolutions,
        cut_from=args.cut_from,
        direction=args.direction,
        joint_neighbours=args.joint_neighbours,
        **_band(args.band),
        **_bandwidth(args.bandwidth),
    )


def _track_folder(args: argparse.Namespace, settings) -> int:
    import sys

    from torsion.cli.notices import notices_of
    from torsion.ingest.tracking.batch import track_folder

    if not args.out:
        raise CommandLineError(
            f"--out: {args.file} is an ingest folder (runs.csv + runs/*.csv); give --out DIR "
            f"for the saved results of its runs"
        )
    if args.json or args.plot:
        raise CommandLineError("--json/--plot take one run; an ingest folder is saved by --out")
    done = track_folder(args.file, args.out, settings)
    failed = [d for d in done if d.error]
    for d in done:
        if d.error:
            print(f"{d.name}: not tracked: {d.error}", file=sys.stderr)
        else:
            print(f"{d.name}: wrote {d.saved}")
            notices_of(args).extend(f"{d.name}: {w}" for w in d.warnings)
    print(f"tracked {len(done) - len(failed)} of {len(done)} runs into {args.out}")
    return 1 if failed else 0


def run_track(args: argparse.Namespace) -> int:
    from pathlib import Path

    from torsion.cli.notices import notices_of
    from torsion.ingest.tracking.batch import is_ingest_folder
    from torsion.ingest.tracking.io import load_run
    from torsion.ingest.tracking.track import track_run

    channels = None
    if args.channels:
        channels = [c.strip() for item in args.channels for c in item.split(",") if c.strip()]
    path = args.file
    if path is None and channels and Path(channels[-1]).exists():
        path = channels.pop()  # 'torsion track --channels a b FILE': the file came last
        args.file = path
    if path is None:
        raise CommandLineError("FILE_OR_RUN: give the speed CSV, MCAP or run to track")
    settings = settings_from_args(args, channels)
    if is_ingest_folder(path) and len(list((Path(path) / "runs").glob("*.csv"))) != 1:
        return _track_folder(args, settings)
    run = load_run(path, args.reference)
    result = track_run(run, settings)
    s = result.settings
    print(
        f"{run.name}: {len(run.time_s) / run.rate_hz:.2f} s at {run.rate_hz:g} Hz, reference "
        f"{result.reference} {s['rpm_range'][0]:.0f}-{s['rpm_range'][1]:.0f} rpm "
        f"(run-{s['direction']}, {abs(s['sweep_rate_rpm_per_s']):.0f} rpm/s), "
        f"step {s['rpm_step']:g} rpm"
    )
    if "frame_s" in s:
        print(
            f"frequency map: frame {s['frame_s']:.3f} s (df {s['resolution_hz']:.2f} Hz), "
            f"{s['frame_span_rpm']:.0f} rpm swept per frame, overlap {100 * s['overlap']:.0f} %; "
            f"order map: {s['frame_revolutions']:g} rev blocks (d-order "
            f"{s['order_resolution']:.3g}), {s['order_map_span_rpm']:.0f} rpm per block; "
            f"{s['window']} window"
        )
    if "vkf" in s:
        v = s["vkf"]
        at_peak = "; ".join(
            f"{ch} " + ", ".join(f"order {o} {b:.1f} Hz" for o, b in bands.items())
            for ch, bands in v.get("bandwidth_hz_at_peak", {}).items()
        )
        joint = ", ".join(f"{o:g}" for o in v.get("joint_orders", [])) or "none"
        print(f"Vold-Kalman: band at the peak {at_peak}; jointly tracked neighbours: {joint}")
    print(result.table())
    notices_of(args).extend(result.warnings)  # printed after the command (torsion.cli.notices)
    if args.json:
        from torsion.fileio import write_json

        target = write_json(args.json, result.to_json_dict())
        print(f"wrote {target}")
    if args.plot:
        from torsion.reports.tracking_plots import write_tracking_plots

        natural = (
            _numbers(args.natural_frequencies, "--natural-frequencies")
            if (args.natural_frequencies)
            else []
        )
        written = write_tracking_plots(result, args.plot, natural_frequencies_hz=natural)
        print(f"wrote {len(written)} plots to {args.plot}")
    if args.out:
        print(f"wrote {result.save(Path(args.out) / f'{run.name}.json')}")
    return 0
