"""Campaign manifests (TOML): which files, which sensors, and per-run overrides.

Example (paths relative to the manifest)::

    [campaign]
    name = "6x4 truck, acceleration runs"
    vehicle = "6x4 heavy-duty truck"
    load = "full"            # default load case
    throttle = "wot"         # default when the log has no pedal (wot, pot, 0.7 or "70 %")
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

from torsion.sensors import Sensor, parse_sensors
from torsion.vocabulary import LOADS as LOAD_WORDS
from torsion.vocabulary import THROTTLES as _THROTTLE_FRACTIONS

from .errors import ManifestError

THROTTLES = tuple(_THROTTLE_FRACTIONS)
DEFAULT_GEARS = (1, 16)  # the preset truck's gearbox; a campaign may give its own `gears`

CAMPAIGN_KEYS = {
    "name",
    "vehicle",
    "description",
    "load",
    "throttle",
    "gear",
    "gears",
    "speed_rate_hz",
    "dbc",
    "gear_ratios",
    "stream_above_mb",
}
FILE_KEYS = {"path", "gear", "load", "throttle", "dbc", "channels", "drop", "rename"}
RUN_KEYS = {"run", "gear", "load", "throttle"}


def _unknown_keys(table: dict, known: set[str], where: str) -> None:
    import difflib

    for key in table:
        if key in known:
            continue
        close = difflib.get_close_matches(str(key), sorted(known), n=1, cutoff=0.6)
        hint = f"; did you mean {close[0]!r}?" if close else f" (known: {', '.join(sorted(known))})"
        raise ManifestError(f"{where}: unknown key {key!r}{hint}")


def _table(value: Any, where: str) -> dict:
    if not isinstance(value, dict):
        raise ManifestError(f"{where}: must be a table, found {type(value).__name__} {value!r}")
    return value


def _tables(data: dict, key: str, where: str) -> list[dict]:
    value = data.get(key, [])
    if not isinstance(value, list):
        raise ManifestError(
            f"{where}: [[{key}]] must be an array of tables, found a {type(value).__name__}"
        )
    for number, item in enumerate(value, start=1):
        _table(item, f"{where}: {key}[{number}]")
    return value


def _string(value: Any, where: str, key: str) -> str:
    if not isinstance(value, str) or not value.strip():
        raise ManifestError(f"{where}: {key} must be a text, found {value!r}")
    return value


def _gear_range(campaign: dict, where: str) -> tuple[int, int]:
    gears = campaign.get("gears")
    if gears is None:
        return DEFAULT_GEARS
    if (
        not isinstance(gears, list)
        or len(gears) != 2
        or not all(isinstance(g, int) and not isinstance(g, bool) for g in gears)
        or not 1 <= gears[0] <= gears[1]
    ):
        raise ManifestError(f"{where}: campaign.gears must be [first, last] gear, found {gears!r}")
    return gears[0], gears[1]


def _check_gear(value: Any, where: str, gears: tuple[int, int]) -> int | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int):
        raise ManifestError(f"{where}: gear must be a whole number, found {value!r}")
    if not gears[0] <= value <= gears[1]:
        raise ManifestError(
            f"{where}: gear {value} does not exist (gears {gears[0]}-{gears[1]}; a campaign of "
            "another vehicle gives its range as campaign.gears = [first, last])"
        )
    return value


def check_load(value: Any, where: str) -> str | None:
    """``empty``, ``full``, or a mass: a number [kg] or a text such as ``"30 t"``/``"30000 kg"``."""
    if value is None:
        return None
    if isinstance(value, bool):
        raise ManifestError(f"{where}: load must be empty, full or a mass, found {value!r}")
    if isinstance(value, int | float):
        mass = float(value)
    else:
        if not isinstance(value, str):
            raise ManifestError(f"{where}: load must be empty, full or a mass, found {value!r}")
        text = value.strip().lower()
        if text in LOAD_WORDS:
            return text
        number, _, unit = text.partition(" ")
        scale = {"": 1.0, "kg": 1.0, "t": 1000.0}.get(unit.strip())
        try:
            mass = float(number) * (scale if scale is not None else float("nan"))
        except ValueError:
            mass = float("nan")
        if scale is None or not mass == mass:
            raise ManifestError(
                f"{where}: load {value!r} is not a known load (empty, full, or a mass such as "
                "30000 or '30 t')"
            )
    import math

    if not math.isfinite(mass) or mass <= 0:
        raise ManifestError(f"{where}: load mass must be positive and finite, found {value!r}")
    if mass > MAX_VEHICLE_MASS_KG:
        raise ManifestError(
            f"{where}: load {value!r}: a vehicle mass of {mass:.4g} kg is outside its physical "
            f"range (0, {MAX_VEHICLE_MASS_KG:g}] kg"
        )
    return str(value)


# the parameter layer's range of vehicle.mass (model/ranges.py; ingest does not import model)
MAX_VEHICLE_MASS_KG = 1e7


def _check_throttle(value: Any, where: str) -> str | None:
    """``wot``/``pot``, or the pedal as a fraction (0, 1] or a percentage (``"70 %"``): the
    word, or the fraction written plainly (``"0.7"``), as runs.csv stores it."""
    if value is None:
        return None
    if isinstance(value, str) and value.strip().lower() in THROTTLES:
        return value.strip().lower()
    fraction = None
    if isinstance(value, int | float) and not isinstance(value, bool):
        fraction = float(value)
    elif isinstance(value, str):
        from torsion.vocabulary import throttle_fraction

        try:
            fraction = throttle_fraction(value.replace(" ", ""))
        except ValueError:
            fraction = None
    if fraction is None or not 0.0 < fraction <= 1.0:
        raise ManifestError(
            f"{where}: throttle must be one of {THROTTLES}, a fraction in (0, 1] or a "
            f'percentage such as "70 %", found {value!r}'
        )
    return f"{fraction:g}"


def _number(value: Any, where: str, key: str) -> float:
    import math

    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ManifestError(f"{where}: {key} must be a number, found {value!r}")
    return float(value)


@dataclass
class FileEntry:
    path: Path
    gear: int | None = None
    load: str | None = None
    throttle: str | None = None
    dbc: Path | None = None
    channels: list[str] | None = None  # keep only these channels (by their name in the log)
    drop: list[str] = field(default_factory=list)  # leave these out
    rename: dict[str, str] = field(default_factory=dict)  # log name -> name in the workbench


@dataclass
class Manifest:
    source: Path | None
    files: list[FileEntry]
    sensors: dict[str, dict[str, Any]] = field(default_factory=dict)  # channel -> sensor meta
    sensor_specs: dict[str, Sensor] = field(default_factory=dict)  # the same, typed
    overrides: dict[str, dict[str, Any]] = field(default_factory=dict)
    campaign: dict[str, Any] = field(default_factory=dict)
    dbc: Path | None = None
    speed_rate_hz: float = 4096.0
    gear_ratios: dict[int, float] | None = None
    # MCAP test logs larger than this are read one channel chunk at a time (memory: one chunk)
    stream_above_mb: float = 512.0


def _names(value: Any, where: str, key: str) -> list[str] | None:
    if value is None:
        return None
    if not isinstance(value, list) or not all(isinstance(c, str) and c for c in value):
        raise ManifestError(f"{where}: {key} must be a list of channel names, found {value!r}")
    return list(value)


def _renames(value: Any, where: str) -> dict[str, str]:
    if value is None:
        return {}
    if not isinstance(value, dict) or not all(
        isinstance(v, str) and v.strip() for v in value.values()
    ):
        raise ManifestError(
            f"{where}: rename must be a table of log name = new name, found {value!r}"
        )
    targets = list(value.values())
    twice = sorted({t for t in targets if targets.count(t) > 1})
    if twice:
        raise ManifestError(f"{where}: rename gives the name {twice[0]!r} to two channels")
    return {str(k): str(v) for k, v in value.items()}


def _file_entry(entry: dict, where: str, base: Path, campaign: dict, gears) -> FileEntry:
    """One ``[[files]]`` table checked; campaign defaults filled in."""
    _unknown_keys(entry, FILE_KEYS, where)
    if "path" not in entry:
        raise ManifestError(f"{where}: missing key 'path'")
    _string(entry["path"], where, "path")
    if "dbc" in entry:
        _string(entry["dbc"], where, "dbc")
    return FileEntry(
        path=base / entry["path"],  # as given (symlinks kept): issue 14 item 8
        gear=_check_gear(entry.get("gear", campaign.get("gear")), where, gears),
        load=check_load(entry.get("load", campaign.get("load")), where),
        throttle=_check_throttle(entry.get("throttle", campaign.get("throttle")), where),
        dbc=base / entry["dbc"] if "dbc" in entry else None,
        channels=_names(entry.get("channels"), where, "channels"),
        drop=_names(entry.get("drop"), where, "drop") or [],
        rename=_renames(entry.get("rename"), where),
    )


def select_channels(log, entry: FileEntry) -> list[str]:
    """Keep, drop and rename ``log``'s sampled and edge channels as ``entry`` says (in place),
    whatever the format the log came from; returns what was done, as notes for the summary.

    A renamed channel keeps its name in the log as ``meta["log_channel"]`` (a streamed MCAP
    channel is read from the file by that name). A name the log does not hold is a note, not an
    error: one manifest serves logs of several recorders."""
    notes: list[str] = []
    groups = (log.channels, log.edges)
    present = {name for group in groups for name in group}
    for key, names in (
        ("channels", entry.channels or []),
        ("drop", entry.drop),
        ("rename", entry.rename),
    ):
        absent = sorted(set(names) - present)
        if absent:
            notes.append(f"{entry.path}: [[files]] {key} names {', '.join(absent)}: not in the log")
    left_out = []
    for group in groups:
        for name in list(group):
            if (entry.channels is not None and name not in entry.channels) or name in entry.drop:
                del group[name]
                left_out.append(name)
    if left_out:
        notes.append(f"{entry.path}: channels left out (manifest): {', '.join(sorted(left_out))}")
    for group in groups:
        for old, new in entry.rename.items():
            if old in group:
                channel = group.pop(old)
                channel.name = new
                channel.meta = {**channel.meta, "log_channel": channel.meta.get("log_channel", old)}
                group[new] = channel
                notes.append(f"{entry.path}: channel {old!r} read as {new!r} (manifest)")
    return notes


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
    # [tracking] and [calibration] are read by the workflow layer (torsion run)
    known = {"campaign", "sensors", "files", "runs", "tracking", "calibration"}
    _unknown_keys(data, known, f"{path}: section")
    campaign = _table(data.get("campaign", {}), f"{path}: [campaign]")
    _unknown_keys(campaign, CAMPAIGN_KEYS, f"{path}: [campaign]")
    gears = _gear_range(campaign, str(path))
    _check_gear(campaign.get("gear"), f"{path}: [campaign]", gears)
    check_load(campaign.get("load"), f"{path}: [campaign]")
    _check_throttle(campaign.get("throttle"), f"{path}: [campaign]")
    for key in ("name", "vehicle", "description", "dbc"):
        if key in campaign:
            _string(campaign[key], f"{path}: [campaign]", key)
    specs = parse_sensors(
        _tables(data, "sensors", str(path)), str(path), ManifestError, base=path.parent
    )
    sensors = {name: spec.meta() for name, spec in specs.items()}
    entries = _tables(data, "files", str(path))
    if not entries:
        raise ManifestError(f"{path}: no [[files]] entries")
    files = [
        _file_entry(entry, f"{path}: files[{number}]", base, campaign, gears)
        for number, entry in enumerate(entries, start=1)
    ]
    overrides = {}
    for number, run in enumerate(_tables(data, "runs", str(path)), start=1):
        where = f"{path}: runs[{number}]"
        _unknown_keys(run, RUN_KEYS, where)
        if "run" not in run:
            raise ManifestError(f"{where}: missing key 'run' (the run name as in runs.csv)")
        _string(run["run"], where, "run")
        values = {k: v for k, v in run.items() if k != "run"}
        if "throttle" in values:
            values["throttle"] = _check_throttle(values["throttle"], where)
        if "gear" in values:
            values["gear"] = _check_gear(values["gear"], where, gears)
        if "load" in values:
            values["load"] = check_load(values["load"], where)
        overrides[str(run["run"])] = values
    ratios = campaign.get("gear_ratios")
    if ratios is not None:
        _table(ratios, f"{path}: campaign.gear_ratios")
    try:
        gear_ratios = {int(k): float(v) for k, v in ratios.items()} if ratios else None
    except (TypeError, ValueError) as exc:
        raise ManifestError(f"{path}: campaign.gear_ratios must map gear to ratio: {exc}") from exc
    for gear, ratio in (gear_ratios or {}).items():
        if not ratio > 0 or ratio == float("inf"):
            raise ManifestError(f"{path}: campaign.gear_ratios.{gear} must be positive, {ratio}")
    rate = campaign.get("speed_rate_hz", 4096.0)
    if _number(rate, f"{path}: [campaign]", "speed_rate_hz") <= 0:
        raise ManifestError(f"{path}: campaign.speed_rate_hz must be a positive number [Hz]")
    stream = campaign.get("stream_above_mb", 512.0)
    if isinstance(stream, bool) or not isinstance(stream, int | float) or stream < 0:
        raise ManifestError(f"{path}: campaign.stream_above_mb must be a size in MB (>= 0)")
    return Manifest(
        stream_above_mb=float(stream),
        source=path,
        files=files,
        sensors=sensors,
        sensor_specs=specs,
        overrides=overrides,
        campaign={k: v for k, v in campaign.items() if k != "gear_ratios"},
        dbc=base / campaign["dbc"] if "dbc" in campaign else None,
        speed_rate_hz=float(rate),
        gear_ratios=gear_ratios,
    )


def manifest_from_files(paths: list[str | Path]) -> Manifest:
    """A manifest for plain files given on the command line (no sensors, no overrides)."""
    return Manifest(source=None, files=[FileEntry(path=Path(p)) for p in paths])
