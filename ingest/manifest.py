"""Campaign manifests (TOML): which files, which sensors, and per-run overrides.

Example (paths relative to the manifest)::

    [campaign]
    name = "6x4 truck, acceleration runs"
    vehicle = "6x4 heavy-duty truck"
    load = "full"            # default load case
    throttle = "wot"         # default when the log has no pedal
    speed_rate_hz = 4096     # rate of the speed channels [Hz]
    dbc = "truck.dbc"        # optional, else the workbench's J1939 DBC

    [campaign.gear_ratios]   # engine / gearbox-output speed per gear, when ETC2 is absent
    1 = 12.1
    2 = 9.4

    [[sensors]]
    channel = "flywheel"
    location = "flywheel"
    teeth = 120

    [[files]]
    path = "day1/run_empty.mcap"
    load = "empty"

    [[runs]]                 # overrides, by run name as in runs.csv
    run = "run_empty_r02"
    gear = 3
    throttle = "pot"
"""

from __future__ import annotations

import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from .errors import ManifestError

THROTTLES = ("wot", "pot")


@dataclass
class FileEntry:
    path: Path
    gear: int | None = None
    load: str | None = None
    throttle: str | None = None
    dbc: Path | None = None
    channels: list[str] | None = None


@dataclass
class Manifest:
    source: Path | None
    files: list[FileEntry]
    sensors: dict[str, dict[str, Any]] = field(default_factory=dict)
    overrides: dict[str, dict[str, Any]] = field(default_factory=dict)
    campaign: dict[str, Any] = field(default_factory=dict)
    dbc: Path | None = None
    speed_rate_hz: float = 4096.0
    gear_ratios: dict[int, float] | None = None
    # MCAP test logs larger than this are read one channel chunk at a time (memory: one chunk)
    stream_above_mb: float = 512.0


def _check_throttle(value: Any, where: str) -> str | None:
    if value is None:
        return None
    text = str(value).lower()
    if text not in THROTTLES:
        raise ManifestError(f"{where}: throttle must be one of {THROTTLES}, found {value!r}")
    return text


def load_manifest(path: str | Path) -> Manifest:
    """Read and check a campaign manifest; errors name the file and the key."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ManifestError(f"{path}: not valid TOML: {exc}") from exc
    except OSError as exc:
        raise ManifestError(f"{path}: cannot read the manifest: {exc}") from exc
    base = path.parent
    campaign = data.get("campaign", {})
    if not isinstance(campaign, dict):
        raise ManifestError(f"{path}: [campaign] must be a table")
    # [tracking] and [calibration] are read by the workflow layer (torsion run)
    known = {"campaign", "sensors", "files", "runs", "tracking", "calibration"}
    unknown = sorted(set(data) - known)
    if unknown:
        raise ManifestError(f"{path}: unknown sections {unknown} (known: {sorted(known)})")
    sensors: dict[str, dict[str, Any]] = {}
    for number, sensor in enumerate(data.get("sensors", []), start=1):
        where = f"{path}: sensors[{number}]"
        if "channel" not in sensor:
            raise ManifestError(f"{where}: missing key 'channel'")
        teeth = sensor.get("teeth")
        if teeth is not None and (not isinstance(teeth, int) or teeth < 1):
            raise ManifestError(f"{where}: teeth must be a positive integer, found {teeth!r}")
        keep = sensor.get("keep_orders")
        if keep is not None and (
            not isinstance(keep, list)
            or not all(
                isinstance(o, int | float) and not isinstance(o, bool) and o > 0 for o in keep
            )
        ):
            raise ManifestError(
                f"{where}: keep_orders must be a list of positive shaft orders, found {keep!r}"
            )
        missing = sensor.get("missing")
        if missing is not None and (
            not isinstance(missing, int)
            or isinstance(missing, bool)
            or missing < 0
            or (teeth is not None and missing >= teeth - 1)
        ):
            raise ManifestError(
                f"{where}: missing must be the number of missing teeth (0 … teeth - 2; "
                f"2 for a 60-2 wheel), found {missing!r}"
            )
        index = sensor.get("index")
        if index is not None and not (isinstance(index, str) and index.strip()):
            raise ManifestError(
                f"{where}: index must name the once-per-revolution channel, found {index!r}"
            )
        ratio = sensor.get("shaft_ratio")
        if ratio is not None and (
            not isinstance(ratio, int | float) or isinstance(ratio, bool) or not ratio > 0
        ):
            raise ManifestError(
                f"{where}: shaft_ratio must be a positive number (shaft speed / engine speed), "
                f"found {ratio!r}"
            )
        window = sensor.get("calibration_s")
        if window is not None and (
            not isinstance(window, list) or len(window) != 2 or not window[0] < window[1]
        ):
            raise ManifestError(
                f"{where}: calibration_s must be [start, end] in s, found {window!r}"
            )
        meta = {k: v for k, v in sensor.items() if k != "channel"}
        meta.setdefault("location", sensor["channel"])
        sensors[str(sensor["channel"])] = meta
    files = []
    entries = data.get("files", [])
    if not entries:
        raise ManifestError(f"{path}: no [[files]] entries")
    for number, entry in enumerate(entries, start=1):
        where = f"{path}: files[{number}]"
        if "path" not in entry:
            raise ManifestError(f"{where}: missing key 'path'")
        gear = entry.get("gear", campaign.get("gear"))
        files.append(
            FileEntry(
                path=(base / entry["path"]).resolve(),
                gear=int(gear) if gear is not None else None,
                load=str(entry["load"]) if "load" in entry else campaign.get("load"),
                throttle=_check_throttle(entry.get("throttle", campaign.get("throttle")), where),
                dbc=(base / entry["dbc"]).resolve() if "dbc" in entry else None,
                channels=entry.get("channels"),
            )
        )
    overrides = {}
    for number, run in enumerate(data.get("runs", []), start=1):
        where = f"{path}: runs[{number}]"
        if "run" not in run:
            raise ManifestError(f"{where}: missing key 'run' (the run name as in runs.csv)")
        values = {k: v for k, v in run.items() if k != "run"}
        bad = sorted(set(values) - {"gear", "load", "throttle"})
        if bad:
            raise ManifestError(f"{where}: unknown keys {bad} (known: gear, load, throttle)")
        if "throttle" in values:
            values["throttle"] = _check_throttle(values["throttle"], where)
        overrides[str(run["run"])] = values
    ratios = campaign.get("gear_ratios")
    try:
        gear_ratios = {int(k): float(v) for k, v in ratios.items()} if ratios else None
    except (TypeError, ValueError) as exc:
        raise ManifestError(f"{path}: campaign.gear_ratios must map gear to ratio: {exc}") from exc
    rate = campaign.get("speed_rate_hz", 4096.0)
    if not isinstance(rate, int | float) or rate <= 0:
        raise ManifestError(f"{path}: campaign.speed_rate_hz must be a positive number [Hz]")
    stream = campaign.get("stream_above_mb", 512.0)
    if isinstance(stream, bool) or not isinstance(stream, int | float) or stream < 0:
        raise ManifestError(f"{path}: campaign.stream_above_mb must be a size in MB (>= 0)")
    return Manifest(
        stream_above_mb=float(stream),
        source=path,
        files=files,
        sensors=sensors,
        overrides=overrides,
        campaign={k: v for k, v in campaign.items() if k != "gear_ratios"},
        dbc=(base / campaign["dbc"]).resolve() if "dbc" in campaign else None,
        speed_rate_hz=float(rate),
        gear_ratios=gear_ratios,
    )


def manifest_from_files(paths: list[str | Path]) -> Manifest:
    """A manifest for plain files given on the command line (no sensors, no overrides)."""
    return Manifest(source=None, files=[FileEntry(path=Path(p).resolve()) for p in paths])
