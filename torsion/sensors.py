"""The one sensor schema: a pulse wheel and its pickup, as a manifest and a simulation give it.

A campaign manifest's ``[[sensors]]`` tables (``ingest.manifest``) and the file of
``torsion simulate --pulses --sensors FILE.toml`` are the same tables, read by
:func:`parse_sensor`: what ingest needs to turn pulses into a speed (teeth, missing teeth, an
index channel, the tooth-spacing options) and what a simulation needs to write the pulses a truck's
sensor would give (pitch error, noise, dropouts, amplitude, run-out). Both layers read this one
definition (``ingest`` and ``model`` never import each other; this module sits below both).

Keys of a ``[[sensors]]`` table (all but ``channel`` optional):

==================  ==========================================================================
``channel``         the log's channel name
``location``        the place it measures (``flywheel``, ``gearbox_input`` …; default: channel)
``teeth``           tooth positions per revolution, the missing ones included (60 on a 60−2)
``missing``         teeth left out of the wheel, in one gap (2 on a 60−2; 0 … teeth − 2)
``index``           the channel of a once-per-revolution index pulse for this wheel
``compensate``      estimate and remove tooth-spacing errors (true/false)
``keep_orders``     shaft orders left out of that compensation (list)
``calibration_s``   [start, end] s of the segment the tooth spacing is estimated from
``shaft_ratio``     this shaft's speed / the engine's (for the spacing estimate)
``tooth_spacing``   the wheel's measured pitch of each tooth (any unit: it is taken relative
                    to its mean), from the reference (the first tooth after a gap, or the
                    index pulse): ``teeth`` values, or ``teeth - missing`` on a missing-tooth
                    wheel (the gap as one pitch); a list, or a text file of numbers (a path
                    relative to the TOML file). It replaces the estimate from the run (which
                    cannot tell a pitch error from vibration at an engine order)
``alternate``       true: this channel is the alternate of its place (another one is used)
``pitch_error_deg`` simulation: RMS error of each tooth's angular position [deg]
``noise_v``         simulation: RMS additive noise [V] (at 1 V amplitude at 1000 rpm)
``dropouts_s``      simulation: times [s] at which one pulse is missing (list)
``amplitude_v``     simulation: pickup amplitude at 1000 rpm [V] (default 1)
``runout``          simulation: relative air-gap run-out, 1 + runout cos(shaft angle)
``seed``            simulation: seed of the pitch errors and the noise (whole number)
==================  ==========================================================================
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from torsion.errors import InputError


class SensorError(InputError):
    """A ``[[sensors]]`` table that is not valid."""


@dataclass(frozen=True)
class Sensor:
    """One pulse wheel and its pickup (see the module doc for each field and its unit)."""

    channel: str
    location: str
    teeth: int | None = None
    missing: int = 0
    index: str | None = None
    compensate: bool | None = None
    keep_orders: tuple[float, ...] | None = None
    calibration_s: tuple[float, float] | None = None
    shaft_ratio: float | None = None
    tooth_spacing: tuple[float, ...] | None = None
    alternate: bool = False
    pitch_error_deg: float = 0.0
    noise_v: float = 0.0
    dropouts_s: tuple[float, ...] = ()
    amplitude_v: float = 1.0
    runout: float = 0.0
    seed: int = 0

    @property
    def wheel(self) -> str:
        """The wheel as engineers write it: ``60-2``, ``132``."""
        if self.teeth is None:
            return "unknown"
        return f"{self.teeth}-{self.missing}" if self.missing else f"{self.teeth}"

    def meta(self) -> dict[str, Any]:
        """The ingest-side keys that are set, as a channel's sensor metadata (lists as lists)."""
        out: dict[str, Any] = {"location": self.location}
        for key in INGEST_KEYS:
            value = getattr(self, key)
            if key == "missing" and not value:
                continue
            if key == "alternate" and not value:
                continue
            if value is not None:
                out[key] = list(value) if isinstance(value, tuple) else value
        return out


INGEST_KEYS = (
    "teeth",
    "missing",
    "index",
    "compensate",
    "keep_orders",
    "calibration_s",
    "shaft_ratio",
    "tooth_spacing",
    "alternate",
)
SIMULATION_KEYS = ("pitch_error_deg", "noise_v", "dropouts_s", "amplitude_v", "runout", "seed")
KEYS = ("channel", "location", *INGEST_KEYS, *SIMULATION_KEYS)

# The test truck's pickup wheels (the default of `simulate --pulses` and of the sample data):
# the flywheel ring gear and trigger wheels on the shafts. The highest valid order is teeth / 2
# and every vibration above it aliases: the shafts behind the gearbox carry the gear-mesh orders
# (about 60 of their own speed: 20 teeth x ratio 3, 59-tooth transfer unit), so their wheels
# have 128 teeth; the gearbox input sees mesh order 20, below 60/2.
TRUCK_TEETH = {
    "flywheel": 132,
    "gearbox_input": 60,
    "gearbox_output": 128,
    "middle_axle": 128,
    "rear_axle": 128,
}
TRUCK_SENSORS = tuple(Sensor(channel=p, location=p, teeth=n) for p, n in TRUCK_TEETH.items())


def _whole(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _real(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool) and math.isfinite(value)


def _text(table: dict, key: str, where: str, error: type[Exception]) -> str | None:
    value = table.get(key)
    if value is None:
        return None
    if not isinstance(value, str) or not value.strip():
        raise error(f"{where}: {key} must be a text, found {value!r}")
    return value


def _wheel(table: dict, where: str, error: type[Exception]) -> tuple[int | None, int]:
    teeth = table.get("teeth")
    if teeth is not None and (not _whole(teeth) or teeth < 1):
        raise error(f"{where}: teeth must be a positive integer, found {teeth!r}")
    missing = table.get("missing", 0)
    if not _whole(missing) or missing < 0 or (teeth is not None and missing > teeth - 2):
        raise error(
            f"{where}: missing must be the number of missing teeth (0 … teeth - 2; 2 for a 60-2 "
            f"wheel), found {missing!r}"
        )
    return teeth, missing


def _tooth_options(table: dict, where: str, error: type[Exception]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key in ("compensate", "alternate"):
        if key in table:
            if not isinstance(table[key], bool):
                raise error(f"{where}: {key} must be true or false, found {table[key]!r}")
            out[key] = table[key]
    keep = table.get("keep_orders")
    if keep is not None:
        if not isinstance(keep, list) or not all(_real(o) and o > 0 for o in keep):
            raise error(
                f"{where}: keep_orders must be a list of positive shaft orders, found {keep!r}"
            )
        out["keep_orders"] = tuple(float(o) for o in keep)
    window = table.get("calibration_s")
    if window is not None:
        if (
            not isinstance(window, list)
            or len(window) != 2
            or not all(_real(w) for w in window)
            or not window[0] < window[1]
        ):
            raise error(f"{where}: calibration_s must be [start, end] in s, found {window!r}")
        out["calibration_s"] = (float(window[0]), float(window[1]))
    ratio = table.get("shaft_ratio")
    if ratio is not None:
        if not _real(ratio) or not ratio > 0:
            raise error(
                f"{where}: shaft_ratio must be a positive number (shaft speed / engine speed), "
                f"found {ratio!r}"
            )
        out["shaft_ratio"] = float(ratio)
    return out


def _spacing_values(text: str, source: str, error: type[Exception]) -> list[float]:
    """Numbers of a tooth-spacing file: separated by commas, spaces or lines; ``#`` comments."""
    values: list[float] = []
    for number, line in enumerate(text.splitlines(), start=1):
        for item in line.split("#", 1)[0].replace(",", " ").split():
            try:
                values.append(float(item))
            except ValueError:
                raise error(f"{source}, line {number}: expected a number, found {item!r}") from None
    return values


def _tooth_spacing(
    table: dict, teeth: int | None, missing: int, where: str, base: Path | None, error
) -> tuple[float, ...] | None:
    """The measured pitches of ``tooth_spacing``, checked: ``teeth`` (or ``teeth - missing``)
    positive numbers."""
    value = table.get("tooth_spacing")
    if value is None:
        return None
    source = where
    if isinstance(value, str):
        path = Path(value)
        if not path.is_absolute() and base is not None:
            path = base / path
        try:
            text = path.read_text(encoding="utf-8")
        except (OSError, UnicodeDecodeError) as exc:
            raise error(f"{where}: tooth_spacing: cannot read {path}: {exc}") from exc
        source = str(path)
        value = _spacing_values(text, source, error)
    if not isinstance(value, list) or not all(_real(v) and v > 0 for v in value):
        raise error(f"{source}: tooth_spacing must be positive numbers, one per tooth pitch")
    if teeth is None:
        return tuple(float(v) for v in value)  # the log's teeth: checked by ingest
    allowed = {teeth, teeth - missing} if missing else {teeth}
    if len(value) not in allowed:
        counts = " or ".join(str(n) for n in sorted(allowed, reverse=True))
        raise error(
            f"{source}: tooth_spacing holds {len(value)} pitches; the {teeth}"
            f"{f'-{missing}' if missing else ''} wheel has {counts}"
        )
    return tuple(float(v) for v in value)


def _simulation_options(table: dict, where: str, error: type[Exception]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, unit in (("pitch_error_deg", "deg"), ("noise_v", "V"), ("runout", "")):
        if key in table:
            if not _real(table[key]) or table[key] < 0:
                raise error(f"{where}: {key} must be a number >= 0 {unit}, found {table[key]!r}")
            out[key] = float(table[key])
    if "amplitude_v" in table:
        if not _real(table["amplitude_v"]) or not table["amplitude_v"] > 0:
            raise error(f"{where}: amplitude_v must be a positive number [V]")
        out["amplitude_v"] = float(table["amplitude_v"])
    if "seed" in table:
        if not _whole(table["seed"]) or table["seed"] < 0:
            raise error(f"{where}: seed must be a whole number >= 0, found {table['seed']!r}")
        out["seed"] = int(table["seed"])
    drops = table.get("dropouts_s")
    if drops is not None:
        if not isinstance(drops, list) or not all(_real(t) and t >= 0 for t in drops):
            raise error(f"{where}: dropouts_s must be a list of times [s], found {drops!r}")
        out["dropouts_s"] = tuple(float(t) for t in drops)
    return out


def parse_sensor(
    table: Any, where: str, error: type[Exception] = SensorError, base: Path | None = None
) -> Sensor:
    """One ``[[sensors]]`` table checked and read; ``error`` (a class) is raised with a message
    naming ``where`` (file and table) and the key; ``base`` is the folder file paths in the
    table are relative to."""
    import difflib

    if not isinstance(table, dict):
        raise error(f"{where}: must be a table, found {type(table).__name__} {table!r}")
    for key in table:
        if key not in KEYS:
            close = difflib.get_close_matches(str(key), KEYS, n=1, cutoff=0.6)
            hint = f"; did you mean {close[0]!r}?" if close else f" (known: {', '.join(KEYS)})"
            raise error(f"{where}: unknown key {key!r}{hint}")
    channel = _text(table, "channel", where, error)
    if channel is None:
        raise error(f"{where}: missing key 'channel'")
    location = _text(table, "location", where, error) or channel
    index = _text(table, "index", where, error)
    teeth, missing = _wheel(table, where, error)
    return Sensor(
        channel=channel,
        location=location,
        teeth=teeth,
        missing=missing,
        index=index,
        tooth_spacing=_tooth_spacing(table, teeth, missing, where, base, error),
        **_tooth_options(table, where, error),
        **_simulation_options(table, where, error),
    )


def parse_sensors(
    tables: Any, where: str, error: type[Exception] = SensorError, base: Path | None = None
) -> dict[str, Sensor]:
    """A list of ``[[sensors]]`` tables, by channel (a channel given twice is an error)."""
    if not isinstance(tables, list):
        raise error(f"{where}: [[sensors]] must be an array of tables, found {tables!r}")
    out: dict[str, Sensor] = {}
    for number, table in enumerate(tables, start=1):
        sensor = parse_sensor(table, f"{where}: sensors[{number}]", error, base)
        if sensor.channel in out:
            raise error(f"{where}: sensors[{number}]: channel {sensor.channel!r} given twice")
        out[sensor.channel] = sensor
    return out


def load_sensors(path: str | Path) -> dict[str, Sensor]:
    """The ``[[sensors]]`` tables of a TOML file (a manifest or a sensors file), by channel."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise SensorError(f"{path}: not valid TOML: {exc}") from exc
    except OSError as exc:
        raise SensorError(f"{path}: cannot read the sensors file: {exc}") from exc
    if "sensors" not in data:
        raise SensorError(f"{path}: no [[sensors]] tables")
    return parse_sensors(data["sensors"], str(path), base=path.parent)
