"""What ``torsion live`` composes from its options: the sources, settings, sinks, summary."""

from __future__ import annotations

import sys


def _manifest_tracking(path):
    """The manifest's ``[tracking]`` over the tracking defaults (as ``torsion run`` reads it),
    or None without one: the run's end is tracked as the campaign tracks it."""
    from torsion.errors import InputError
    from torsion.fileio import read_toml
    from torsion.ingest.tracking.settings import TrackingSettings

    table = read_toml(path, InputError, "campaign manifest").get("tracking")
    return None if table is None else TrackingSettings.from_table(table, f"{path}: [tracking]")


def build_session(args, orders, params_file):
    from torsion.ingest.manifest import Manifest, load_manifest
    from torsion.ingest.tracking.track import resolve_settings

    from .clock import SystemClock
    from .session import LiveSession, LiveSettings
    from .sources import CanSource, ReplaySource, parse_rate
    from .viewer import LiveViewer

    # without a manifest, the speed rate `torsion ingest` gives plain files
    sensors, rate_hz, prefix, base = {}, Manifest(None, []).speed_rate_hz, "live", None
    if args.manifest:
        manifest = load_manifest(args.manifest)
        sensors = {k: dict(v) for k, v in manifest.sensors.items()}
        rate_hz = manifest.speed_rate_hz
        base = _manifest_tracking(args.manifest)
    sources = []
    rate = parse_rate(args.rate)
    if args.replay:
        from pathlib import Path

        sources.append(ReplaySource(args.replay, rate=rate, repeat=args.repeat))
        prefix = Path(args.replay).stem
    for spec in args.can:
        options = {"bitrate": args.bitrate} if args.bitrate else {}
        sources.append(CanSource(spec, **options))
    given = {"orders": orders, "rpm_step": args.rpm_step, "method": args.method}
    tracking = resolve_settings(base, **{k: v for k, v in given.items() if v is not None})
    settings = LiveSettings(
        sensors=sensors,
        tracking=tracking,
        speed_rate_hz=rate_hz,
        map_step_rpm=args.map_step,
        map_revolutions=args.map_revolutions,
        band=args.band_pct / 100.0,
        dbc=args.dbc,
        params=params_file,
        name_prefix=prefix,
        update_s=0.5 if (args.replay and rate is None) else 0.1,
    )
    viewer = None
    if args.rrd or args.serve or args.connect or args.spawn:
        viewer = LiveViewer(args.rrd, args.serve, args.connect, args.spawn, port=args.port)
        if args.serve:
            print(
                f"serving the recording at {viewer.url} (every interface): connect a viewer "
                f"with 'rerun {viewer.url}', from another machine with this one's name for "
                "127.0.0.1",
                flush=True,
            )
    return LiveSession(sources, settings, clock=SystemClock(), save=args.save, viewer=viewer)


def write_summary(path, summary):
    from torsion.fileio import write_json

    return write_json(path, summary)


def _resonance_text(r: dict) -> str:
    """One cut's resonance as ``torsion track`` says it: a cut that is no resonance (its
    critical speed and frequency NaN) as ``-`` with its maximum and where it lies."""
    if r.get("resonance", True):
        return (
            f"critical {r['critical_rpm']:.1f} rpm, {r['frequency_hz']:.2f} Hz, "
            f"peak {r['peak_amplitude_rpm']:.2f} rpm"
        )
    return (
        f"critical - rpm, - Hz, peak {r['peak_amplitude_rpm']:.2f} rpm, no resonance "
        f"(max at {r.get('max_at_rpm', float('nan')):.0f} rpm)"
    )


def print_summary(summary: dict, out=sys.stdout) -> None:
    for run in summary["runs"]:
        print(
            f"{run['name']}: {run['start_s']:.2f}-{run['end_s']:.2f} s, "
            + ", ".join(
                f"{what} {run[what] if run[what] is not None else 'unknown'}"
                for what in ("gear", "load", "throttle")
            ),
            file=out,
        )
        for name, orders in run["channels"].items():
            for order, r in orders.items():
                print(f"  {name:15s} order {order}: {_resonance_text(r)}", file=out)
        if run.get("prediction"):
            print(f"  prediction: {run['prediction']}", file=out)
    dropped = ", ".join(f"{k} {v}" for k, v in summary["dropped"].items())
    p50, p99 = summary["latency_p50_ms"], summary["latency_p99_ms"]
    latency = f"{p50:.1f} / {p99:.1f} ms" if p50 is not None else "none"
    print(f"dropped: {dropped or 'none'}; latency p50 / p99: {latency}", file=out)
    prediction = summary.get("prediction")
    if prediction is not None:
        ran = ", ".join(prediction["ran"]) or "none"
        missed = [*prediction["failed"], *prediction["not_finished"]]
        rest = f"; failed or not finished: {', '.join(missed)}" if missed else ""
        print(f"model prediction ({prediction['params']}): ran for {ran}{rest}", file=out)


def summary_warnings(summary: dict) -> list[str]:
    """The session's warnings, then each run's own (named by the run), each once: what the
    command hands to the one warnings rule (``torsion.cli.notices``), as ``torsion ingest``
    does."""
    texts = list(summary["warnings"])
    for run in summary["runs"]:
        for w in run.get("warnings", ()):
            texts.append(w if w.startswith(run["name"]) else f"{run['name']}: {w}")
    return list(dict.fromkeys(texts))
