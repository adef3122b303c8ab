"""A batch ingest: files (or a manifest) → signals, speeds, runs and a summary in one folder.

Outputs in ``out_dir`` (each written atomically: a temporary file, then ``os.replace``):

- ``signals.parquet``: decoded CAN signals of every file (``time_s, pgn, spn, signal, role, value,
  unit, source_address`` and ``file``);
- ``runs.csv``: ``run, file, start_s, end_s, gear, load, throttle, start_rpm, end_rpm,
  pedal_mean_pct``;
- ``runs/<run>.csv``: each run's speed channels, ``time [s]`` then ``<channel> [rpm]`` columns;
- ``summary.json``: per file what was read, its gear shifts and speed ranges, every warning, and
  the files that failed. One unreadable file does not stop the batch.
"""

from __future__ import annotations

import json
import re
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .errors import IngestError
from .manifest import Manifest
from .signal_sink import SignalSink, join_parts, signals_schema


def _atomic_write(path: Path, write) -> None:
    from torsion.fileio import atomic_path

    with atomic_path(path) as tmp:
        write(str(tmp))


def _check_outputs(manifest: Manifest, out_dir: Path) -> None:
    out = out_dir.resolve()
    for entry in manifest.files:
        source = entry.path.resolve()
        if source.parent == out:
            raise IngestError(
                f"--out {out_dir}: the output folder holds the input {source}; choose a separate "
                "folder so that nothing is written next to or over the input files"
            )
        if out == source or source in out.parents:
            raise IngestError(f"--out {out_dir}: the output folder lies inside an input file")


def _sensor_meta(log, name: str) -> dict[str, Any]:
    channel = log.channels.get(name) or log.edges.get(name)
    return dict(channel.meta) if channel is not None else {}


def _safe_name(text: str) -> str:
    return re.sub(r"[^A-Za-z0-9_.-]+", "_", text).strip("_") or "log"


def _speeds(
    log, manifest: Manifest, warnings: list[str], others: dict[str, str] | None = None
) -> dict[str, Any]:
    """Speed channels of a log at the campaign's rate: pulses and edges converted, rpm resampled.

    A channel of another quantity the workbench knows (a damper twist in deg, a torque in Nm, a
    pressure…: :data:`ingest.sampled.KNOWN_UNITS`) goes into ``others`` (name -> unit): kept in
    the log, not used for runs, and said once per file; a channel in a unit the workbench does not
    know is a warning."""
    from .runs import PEDAL_CHANNELS
    from .sampled import KNOWN_UNITS
    from .speed import channel_to_speed, stream_speed
    from .testlog import iter_channel_chunks

    rate = manifest.speed_rate_hz
    speeds: dict[str, Any] = {}
    everything = {**log.channels, **log.edges}
    engine = _engine_channel(everything, manifest)
    # the engine's speed first: the other shafts' ratios to it map the engine orders onto them
    ordered = sorted(everything.items(), key=lambda item: item[0] != engine)
    index_channels = {
        str(m["index"]) for m in manifest.sensors.values() if m.get("index") is not None
    }
    for name, channel in ordered:
        # the manifest's sensor over the log's own metadata (issue 24: a manifest corrects it)
        meta = {**channel.meta, **manifest.sensors.get(name, {})}
        channel.meta = meta
        unit = getattr(channel, "unit", "edges")
        if name in index_channels and meta.get("teeth") is None:
            continue  # a once-per-revolution index: used by the sensor that names it
        source = meta.get("streamed_from")
        try:
            if source and unit == "rpm":
                # a speed channel is small: join its chunks
                pieces = [c.data for c in iter_channel_chunks(source, _in_log(name, meta))]
                channel.data = np.concatenate(pieces) if pieces else channel.data
                speeds[name] = _resampled(channel, rate)
                continue
            if unit == "rpm":
                speeds[name] = _resampled(channel, rate)
            elif unit in ("V", "mV", "edges", ""):
                if meta.get("teeth") is None:
                    warnings.append(
                        f"{log.source}: channel {name!r} ({unit or 'no unit'}) has no teeth per "
                        "revolution in the manifest or sensor metadata; no speed computed"
                    )
                    continue
                options = _pulse_options(log, name, meta, engine, speeds)
                if source:
                    # larger than memory: edges from one chunk at a time
                    result = stream_speed(
                        _whole_start(iter_channel_chunks(source, _in_log(name, meta))),
                        int(meta["teeth"]),
                        out_rate_hz=rate,
                        **options,
                    )
                else:
                    result = channel_to_speed(channel, out_rate_hz=rate, **options)
                warnings += [f"{log.source}: channel {name!r}: {w}" for w in result.warnings]
                if result.diagnostics is not None:
                    result.diagnostics.channel = name
                speeds[name] = result
            elif name.lower() in PEDAL_CHANNELS and unit.strip() == "%":
                pass  # read as the pedal: ingest.runs.sampled_pedal
            elif unit.strip() in KNOWN_UNITS and others is not None:
                others[name] = unit.strip()
            else:
                warnings.append(
                    f"{log.source}: channel {name!r} is in {unit!r}, not a speed (rpm) or pulse "
                    "(V, mV, edges) channel; not used for runs"
                )
        except IngestError as exc:
            warnings.append(f"{log.source}: channel {name!r}: no speed: {exc}")
    return speeds


def _pulse_options(log, name: str, meta: dict, engine, speeds: dict) -> dict[str, Any]:
    """The pulse-to-speed options of channel ``name`` from its sensor metadata: kept orders,
    compensation and its window, measured tooth spacing, the shaft's ratio to the engine, the
    missing teeth, the index pulse's edges."""
    options = {k: meta[k] for k in ("keep_orders", "compensate") if k in meta}
    if "calibration_s" in meta:
        options["calibration_s"] = tuple(meta["calibration_s"])
    if meta.get("tooth_spacing") is not None:
        options["tooth_spacing"] = np.asarray(meta["tooth_spacing"], dtype=float)
    options.update(_shaft_options(name, meta, engine, speeds))
    if meta.get("missing"):
        options["missing"] = int(meta["missing"])
    if meta.get("index") is not None:
        options["index_times_s"] = _index_edges(log, str(meta["index"]), name)
    return options


def _in_log(name: str, meta: dict) -> str:
    """A channel's name in its file (a manifest may have renamed it: ``meta["log_channel"]``)."""
    return str(meta.get("log_channel", name))


def _whole_start(pieces):
    """Pieces of a pulse channel with the first one at least ``INIT_SAMPLES`` long.

    The envelope-following edge detector takes its centre, amplitude and tooth period from the
    first ``INIT_SAMPLES`` samples; fed a shorter first piece (an MCAP written in small messages)
    it starts elsewhere than on the whole channel, and the streamed speed then differed from the
    in-memory one by up to 8 rpm (issue 15). Later pieces pass unchanged: the detector carries
    its state across them exactly.
    """
    from .speed import INIT_SAMPLES
    from .types import SampledChannel

    head: list = []
    count = 0
    for piece in pieces:
        if count >= INIT_SAMPLES:
            yield piece
            continue
        head.append(piece)
        count += len(piece.data)
        if count >= INIT_SAMPLES:
            yield _joined(head, SampledChannel)
    if head and count < INIT_SAMPLES:
        yield _joined(head, SampledChannel)


def _joined(pieces: list, kind):
    first = pieces[0]
    if len(pieces) == 1:
        return first
    data = np.concatenate([p.data for p in pieces])
    return kind(
        name=first.name,
        unit=first.unit,
        start_s=first.start_s,
        rate_hz=first.rate_hz,
        data=data,
        meta=first.meta,
    )


ENGINE_PLACES = ("flywheel", "engine", "engine_speed")


def _engine_channel(channels: dict[str, Any], manifest: Manifest) -> str | None:
    """The channel that turns at engine speed (the flywheel, or an engine-speed signal)."""
    for place in ENGINE_PLACES:
        for name, channel in channels.items():
            meta = {**getattr(channel, "meta", {}), **manifest.sensors.get(name, {})}
            if name == place or meta.get("location") == place:
                return name
    return None


def _index_edges(log, index: str, user: str) -> np.ndarray:
    """Edge times of the once-per-revolution index channel ``index`` named by sensor ``user``."""
    from .speed import detect_edges

    channel = log.channels.get(index) or log.edges.get(index)
    if channel is None:
        raise IngestError(
            f"sensor {user!r}: its index channel {index!r} is not in the log (channels: "
            f"{', '.join([*log.channels, *log.edges])})"
        )
    if hasattr(channel, "edge_times_s"):
        return np.asarray(channel.edge_times_s, dtype=np.float64)
    return detect_edges(channel.data, channel.rate_hz, start_s=channel.start_s, threshold="fixed")


def _shaft_options(name: str, meta: dict, engine: str | None, speeds: dict) -> dict[str, Any]:
    """How a pulse sensor's shaft relates to the engine, for the tooth-spacing estimate.

    The manifest's ``shaft_ratio`` (shaft speed / engine speed) if given; 1 for the engine's own
    channel; else the engine speed computed before, from which the ratio is measured.
    """
    if "shaft_ratio" in meta:
        return {"shaft_ratio": float(meta["shaft_ratio"])}
    if name == engine:
        return {"shaft_ratio": 1.0}
    if engine is not None and engine in speeds:
        reference = speeds[engine]
        return {"engine_speed": (reference.time_s, reference.speed_rpm)}
    return {}


class _Resampled:
    """A sampled speed channel on the campaign's grid (``rate_hz``); ``source_rate_hz`` the
    logger's own rate, which bounds the orders it carries when below the grid's."""

    def __init__(self, time_s, speed_rpm, rate_hz, source_rate_hz=None):
        self.time_s, self.speed_rpm, self.rate_hz = time_s, speed_rpm, rate_hz
        self.source_rate_hz = source_rate_hz


def _resampled(channel, rate: float) -> _Resampled:
    """A speed channel [rpm] on the grid of integer multiples of 1/rate."""
    t = channel.time_s
    i0, i1 = int(np.ceil(t[0] * rate - 1e-9)), int(np.floor(t[-1] * rate + 1e-9))
    grid = np.arange(i0, i1 + 1) / rate
    own = float(getattr(channel, "rate_hz", 0.0) or 0.0)
    return _Resampled(
        grid, np.interp(grid, t, channel.data.astype(np.float64)), rate, own if own > 0 else None
    )


def _unique_files(files: list) -> tuple[list, list[str]]:
    """The manifest's files with each file once, whatever path names it (``g.mcap``,
    ``./g.mcap``, a symlink or a hard link: the same device and inode); a warning per repeat."""
    seen: dict[tuple[int, int], Path] = {}
    unique, warnings = [], []
    for entry in files:
        try:
            st = entry.path.stat()
        except OSError:
            unique.append(entry)  # missing: the reader names it
            continue
        first = seen.setdefault((st.st_dev, st.st_ino), entry.path)
        if first is entry.path:
            unique.append(entry)
        else:
            warnings.append(f"{entry.path}: the same file as {first}, given twice; ingested once")
    return unique, warnings


def ingest_batch(
    manifest: Manifest,
    out_dir: str | Path,
    *,
    dbc: str | Path | None = None,
    strict: bool = False,
    progress: bool = True,
    chunk_frames: int | None = None,
) -> dict[str, Any]:
    """Ingest every file of ``manifest`` into ``out_dir``; returns the summary (also written).

    The folder is a unit of work (:func:`torsion.fileio.results_stage`): a second ingest into it
    is refused while one runs, and a crash leaves it marked incomplete until a re-run.

    CAN frame logs (candump, BLF, ASC, TRC, CAN CSV) are streamed: read, decoded and written to
    ``signals.parquet`` ``chunk_frames`` frames at a time (default
    :data:`ingest.canlogs.DEFAULT_CHUNK_FRAMES`), so memory stays bounded by a chunk plus run
    detection's 50 Hz grid: of the signals it reads (``ingest.spill.RUN_SPNS``) the states are
    kept as their changes, the speeds and the pedal spilled to temporary files
    (``ingest.spill.SPILLED_SPNS``).
    """
    from torsion.fileio import results_stage

    from .canlogs import DEFAULT_CHUNK_FRAMES

    out_dir = Path(out_dir)
    _check_outputs(manifest, out_dir)
    _check_dbcs(manifest, dbc)
    chunk = DEFAULT_CHUNK_FRAMES if chunk_frames is None else int(chunk_frames)
    if chunk < 1:
        raise IngestError(f"chunk_frames = {chunk_frames}: expected a positive number of frames")
    # a unit of work: locked, journaled, stale runs of an earlier ingest removed, index last
    with results_stage(out_dir, "ingest"):
        return _ingest_into(manifest, out_dir, dbc, strict, progress, chunk)


def _read_file(entry, manifest, dbc, strict, chunk_frames, sink):
    """Read and decode one file into ``sink``: its log (frames not kept), frame count, warnings."""
    from . import j1939
    from .readers import is_can_frame_log, read, read_chunks
    from .types import TestLog

    streamed = (
        entry.path.suffix.lower() == ".mcap"
        and entry.path.stat().st_size > manifest.stream_above_mb * 1e6
    )
    if not streamed and is_can_frame_log(entry.path):
        chunks = read_chunks(entry.path, strict=strict, chunk_frames=chunk_frames)
        decoder = j1939.StreamDecoder(entry.dbc or dbc, source=str(entry.path))
        for frames in chunks:
            signals = decoder.decode(frames)
            del frames  # freed before the signals are converted and written
            sink.add(signals)
            del signals
        warnings = list(chunks.warnings) + decoder.finish() + sink.run_row_warnings()
        warnings += _dbc_coverage(decoder, entry, entry.dbc or dbc)
        sink.largest_chunk_bytes += chunks.largest_chunk_bytes
        sink.chunks = chunks.chunks
        log = TestLog(source=str(entry.path), metadata=dict(chunks.metadata), warnings=warnings)
        return log, chunks.frames, warnings
    if streamed:
        from .testlog import read_testlog

        log = read_testlog(entry.path, samples=False)
    else:
        log = read(entry.path, strict=strict, channel_names=entry.channels)
    warnings = list(log.warnings)
    frames = 0 if log.can_frames is None else len(log.can_frames)
    if frames:
        decoder = j1939.StreamDecoder(entry.dbc or dbc, source=str(entry.path))
        sink.add(decoder.decode(log.can_frames))  # what j1939.decode does, its decoder kept
        warnings += decoder.finish()
        warnings += _dbc_coverage(decoder, entry, entry.dbc or dbc)
    log.can_frames = None  # decoded: the frames are not needed any more
    return log, frames, warnings


def _dbc_coverage(decoder, entry, dbc) -> list[str]:
    """A user DBC's gaps on this log (:meth:`ingest.j1939.StreamDecoder.coverage_warnings`);
    none for the workbench's own DBC."""
    from . import j1939

    if dbc is None or Path(dbc).resolve() == j1939.workbench_dbc_path().resolve():
        return []
    return decoder.coverage_warnings(str(entry.path), dbc)


def _check_dbcs(manifest: Manifest, dbc) -> None:
    """Parse every DBC the batch uses once, before any file: an unreadable one fails the
    batch up front (naming the DBC and cantools' reason), not each log file."""
    from . import j1939

    for path in dict.fromkeys([dbc or manifest.dbc, *(e.dbc for e in manifest.files)]):
        if path is not None:
            j1939.load_dbc(path)


@dataclass(frozen=True)
class _Job:
    """What every file of one batch is ingested with."""

    manifest: Manifest
    out_dir: Path
    dbc: str | Path | None
    strict: bool
    chunk_frames: int


def _ingest_file(job: _Job, entry, number: int, used_prefixes: set[str], sink: SignalSink):
    """One file of the batch: read and decode it into ``sink``, find its runs and write their
    speeds; returns its ``summary.json`` record, its runs, its channels' order reach and its
    signals' part file (None without signals)."""
    from .orders import log_reach, reach_warning
    from .runs import LogFacts, apply_overrides, find_runs, gear_shifts, sampled_pedal

    manifest, out_dir = job.manifest, job.out_dir
    log, frame_count, warnings = _read_file(
        entry, manifest, job.dbc, job.strict, job.chunk_frames, sink
    )
    from .manifest import select_channels
    from .places import choose_places

    warnings += select_channels(log, entry)
    others: dict[str, str] = {}
    measured = _speeds(log, manifest, warnings, others)
    metas = {n: {**_sensor_meta(log, n), **manifest.sensors.get(n, {})} for n in measured}
    diagnostics = {n: s.diagnostics for n, s in measured.items() if getattr(s, "diagnostics", None)}
    speeds, places = choose_places(measured, metas)  # one channel per place (issue 24)
    alternates = {n: s for n, s in measured.items() if n not in speeds}
    prefix = _safe_name(entry.path.stem)
    while prefix in used_prefixes:
        prefix += f"_{number}"
    used_prefixes.add(prefix)
    run_signals = sink.run_signals()
    facts = LogFacts(
        file=str(entry.path),
        name_prefix=prefix,
        gear=entry.gear,
        load=entry.load or log.metadata.get("load"),
        throttle=entry.throttle or log.metadata.get("throttle"),
        gear_ratios=manifest.gear_ratios,
    )
    runs = find_runs(
        run_signals,
        speeds,
        facts,
        pedal=sampled_pedal(log.channels),  # when the bus has no pedal
    )
    apply_overrides(runs, manifest.overrides)
    _write_runs(out_dir, runs, manifest, log, (diagnostics, places, alternates))
    shifts = gear_shifts(run_signals)
    # which channels carry which engine orders (issue 14: say it per file)
    try:
        reach = log_reach(log, speeds, run_signals, manifest.sensors, manifest.speed_rate_hz)
    except (ValueError, TypeError, KeyError, AttributeError) as exc:
        # a note about the channels, never a reason to lose the file
        reach = []
        warnings.append(f"{entry.path}: order reach of its channels unknown: {exc}")
    note = reach_warning(str(entry.path), reach)
    if note:
        warnings.append(note)
    del run_signals
    sink.drop_run_rows()
    part = sink.close()
    record = {
        "file": str(entry.path),
        "frames": frame_count,
        "channels": sorted(log.channels),
        "edge_channels": sorted(log.edges),
        "speed_channels": sorted(speeds),
        "places": {p: c.to_dict() for p, c in places.items()},
        "sensor_diagnostics": {n: d.to_dict() for n, d in diagnostics.items()},
        "other_channels": others,
        "signal_rows": sink.rows,
        "runs": [run.name for run in runs],
        "gear_shifts": shifts.to_dict(orient="records"),
        "ranges": sink.ranges(),
        "order_reach": [r.to_dict() for r in reach],
        "metadata": log.metadata,
        "chunks": {"count": sink.chunks, "largest_bytes": sink.largest_chunk_bytes},
        "warnings": warnings,
    }
    return record, runs, reach, part


def _ingest_into(
    manifest: Manifest,
    out_dir: Path,
    dbc: str | Path | None,
    strict: bool,
    progress: bool,
    chunk_frames: int,
) -> dict[str, Any]:
    from . import j1939
    from .runs import runs_table

    (out_dir / "runs").mkdir(exist_ok=True)
    dbc = dbc or manifest.dbc
    job = _Job(manifest, out_dir, dbc, strict, chunk_frames)
    summary: dict[str, Any] = {
        "manifest": str(manifest.source) if manifest.source else None,
        "campaign": manifest.campaign,
        "dbc": str(dbc) if dbc else str(j1939.workbench_dbc_path()),
        "files": [],
        "failures": [],
        "warnings": [],
    }
    schema = signals_schema()
    parts: list[Path] = []
    all_runs = []
    used_prefixes: set[str] = set()
    started = time.monotonic()
    files, summary["warnings"] = _unique_files(manifest.files)
    total = len(files)
    try:
        for number, entry in enumerate(files, start=1):
            if progress:
                print(f"[{number}/{total}] {entry.path.name} …", file=sys.stderr, flush=True)
            sink = SignalSink(out_dir, str(entry.path), schema)
            try:
                record, runs, reach, part = _ingest_file(job, entry, number, used_prefixes, sink)
                if part is not None:
                    parts.append(part)
                all_runs += runs
                warnings, others = record["warnings"], record["other_channels"]
                summary["files"].append(record)
                summary["warnings"] += warnings
                if progress:
                    done = f"[{number}/{total}] {entry.path.name}"
                    _print_file_done(done, entry.path.name, runs, warnings, reach, others, started)
            except BaseException as exc:  # one bad file never stops the batch
                sink.discard()
                if not isinstance(exc, Exception):
                    raise
                if strict and not isinstance(exc, (ValueError, OSError)):
                    raise
                _record_failure(summary, entry.path, exc)
                if progress:
                    print(f"[{number}/{total}] {entry.path.name}: FAILED: {exc}", file=sys.stderr)

        _atomic_write(out_dir / "signals.parquet", lambda p: join_parts(p, parts, schema))
    finally:
        import contextlib

        for part in parts:
            with contextlib.suppress(OSError):
                part.unlink()
    table = runs_table(all_runs)
    _atomic_write(out_dir / "runs.csv", lambda p: table.to_csv(p, index=False))
    summary["runs"] = len(all_runs)
    summary["outputs"] = {
        "signals": str(out_dir / "signals.parquet"),
        "runs": str(out_dir / "runs.csv"),
        "run_channels": str(out_dir / "runs"),
    }

    def write_summary(p: str) -> None:
        with open(p, "w", encoding="utf-8") as handle:
            json.dump(summary, handle, indent=2, default=_json_default)

    _atomic_write(out_dir / "summary.json", write_summary)
    return summary


def _count(n: int, noun: str) -> str:
    return f"{n} {noun}" + ("" if n == 1 else "s")


def _print_file_done(head: str, name: str, runs, warnings, reach, others, started) -> None:
    """One ingested file's progress lines: runs, warnings, time so far, order reach, the
    channels kept but not used."""
    from .orders import reach_summary

    print(
        f"{head}: {_count(len(runs), 'run')}, {_count(len(warnings), 'warning')} "
        f"({time.monotonic() - started:.1f} s since the start)",
        file=sys.stderr,
        flush=True,
    )
    print("      " + reach_summary(name, reach), file=sys.stderr)
    if others:
        listed = ", ".join(f"{k} [{v}]" for k, v in sorted(others.items()))
        print(
            f"      {name}: other channels (in the log, not used for runs): {listed}",
            file=sys.stderr,
        )


def _record_failure(summary: dict, path: Path, exc: Exception) -> None:
    """A file that could not be ingested: its error in ``failures``, a warning naming it."""
    summary["failures"].append({"file": str(path), "error": f"{type(exc).__name__}: {exc}"})
    reason = str(exc).removeprefix(f"{path}: ")  # (the error names the file)
    summary["warnings"].append(f"{path}: not ingested: {reason}")


def _write_runs(out_dir: Path, runs: list, manifest: Manifest, log, sensors=({}, {}, {})) -> None:
    """Each run's speeds, its sensors sidecar (teeth, diagnostics, places: ``sensors`` =
    (channel diagnostics, place choices, alternate speeds)) and its places' alternates."""
    from .folder import IngestFolder, write_sensors, write_speed_csv

    folder = IngestFolder(out_dir)
    for run in runs:
        columns = {f"{name} [rpm]": values for name, values in run.speeds_rpm.items()}
        n = len(next(iter(run.speeds_rpm.values())))
        # integer sample indices over the rate: exact multiples of the period
        grid = (round(run.start_s * run.rate_hz) + np.arange(n)) / run.rate_hz
        write_speed_csv(folder.run_csv(run.name), grid, columns)
        if sensors[2]:  # a place's other channels (ingest.places): on the run's grid, apart
            from .places import write_alternates

            write_alternates(out_dir / "runs" / "alternates" / f"{run.name}.csv", grid, sensors[2])
        # the pulse sensors' teeth travel with the run: tracking refuses orders above
        # teeth/2 of a channel's own shaft
        teeth = {
            name: int(meta["teeth"])
            for name in run.speeds_rpm
            if (meta := {**_sensor_meta(log, name), **manifest.sensors.get(name, {})})
            and meta.get("teeth")
        }
        # and each channel's source rate (a CAN signal's message rate, a sampled channel's
        # logger rate): tracking refuses orders above 45 % of it, whatever the run's grid
        source_rates = run.metadata.get("source_rate_hz") or {}
        if teeth or source_rates:
            from .diagnostics import run_sensors

            content = run_sensors(run, teeth, *sensors[:2])
            if source_rates:
                content["source_rate_hz"] = dict(source_rates)
            write_sensors(folder.sensors_json(run.name), teeth, content)


def _json_default(value: Any) -> Any:
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    return str(value)
