"""The result of tracking a run, saved and loaded with the settings that made it.

:class:`TrackingResult` holds per channel the maps and per order the cut, the resonance and (with
``method="vkf"``) the envelope and waveform. :meth:`TrackingResult.save` writes it as two files
beside each other:

* ``NAME.json`` — the ``torsion track`` JSON layout (:meth:`TrackingResult.to_json_dict`) plus
  ``"tracking"``: the :class:`~.settings.TrackingSettings` that tracked the run, and
  ``"arrays"``: the name of the array file;
* ``NAME.npz`` — every array (time base, reference speed, maps, cuts, envelopes, waveforms),
  keyed ``channel|order|field``.

:meth:`TrackingResult.load` reads both back into an equal result (arrays bit for bit), so a run
is tracked once and every later reader (calibration, report, recording) loads it; it tracks
again only when asked to with different settings (compare ``result.tracking``).
"""

from __future__ import annotations

import io
import json
import math
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np

from .errors import TrackingError
from .maps import TrackedMap
from .resonance import Resonance
from .settings import TrackingSettings

FORMAT = "torsion-tracking-result/1"


def order_key(order: float) -> str:
    """The JSON key of an order: ``3`` for 3.0, ``3.5`` for 3.5."""
    return f"{float(order):g}"


@dataclass
class OrderTrack:
    """One order of one channel: the cut against rpm and its resonance.

    ``amplitude_rpm`` is in the format ``amplitude`` (peak, rms or pp) at ``rpm`` (the rpm
    increments; ``time_s`` the instants they were reached). With ``method="vkf"`` also the
    phase against ``order × reference angle`` at those points (``phase_deg``), and on the full
    time base the envelope (``envelope_rpm``, same format) and the order waveform
    (``waveform_rpm``, instantaneous rpm).
    """

    channel: str
    order: float
    method: str
    amplitude: str
    rpm: np.ndarray
    time_s: np.ndarray
    amplitude_rpm: np.ndarray
    resonance: Resonance
    source: str  # "order_map", "frequency_map" or "vkf"
    band: str = ""
    bandwidth_hz: float = math.nan
    phase_deg: np.ndarray | None = None
    envelope_rpm: np.ndarray | None = None
    waveform_rpm: np.ndarray | None = None
    joint_orders: tuple[float, ...] = ()

    def to_json_dict(self) -> dict:
        d: dict[str, Any] = {
            **self.resonance.to_json_dict(),
            "amplitude": self.amplitude,
            "method": self.method,
            "cut": {"rpm": self.rpm.tolist(), "amplitude_rpm": self.amplitude_rpm.tolist()},
        }
        if self.phase_deg is not None:
            d["cut"]["phase_deg"] = self.phase_deg.tolist()
        if self.method == "vkf":
            d["bandwidth_hz"] = self.bandwidth_hz
            d["joint_orders"] = list(self.joint_orders)
        else:
            d["band"] = self.band
        return d


@dataclass
class ChannelTracking:
    """Tracking of one channel: maps, overall level, order tracks."""

    name: str
    fluctuation_rms_rpm: float
    frequency_map: TrackedMap | None
    order_map: TrackedMap | None
    overall_rpm: np.ndarray
    overall_rms_rpm: np.ndarray
    orders: dict[float, OrderTrack] = field(default_factory=dict)


@dataclass
class TrackingResult:
    """Everything :func:`track_run` found; ``to_json_dict`` gives the ``torsion track`` layout.

    ``settings`` describes what was used (the derived values too: rpm range, sweep rate, frame
    lengths, Vold-Kalman bands); ``tracking`` is the :class:`TrackingSettings` asked for, which
    tracks the same run again the same way.
    """

    reference: str
    run_name: str
    source: str
    rate_hz: float
    direction: str
    time_s: np.ndarray
    reference_rpm: np.ndarray  # slow trend of the reference, full time base
    channels: dict[str, ChannelTracking]
    clutch_relative_rms_rpm: float | None
    clutch_relative_speed_rpm: np.ndarray | None  # fluctuation, full time base
    settings: dict[str, Any]
    warnings: list[str] = field(default_factory=list)
    tracking: TrackingSettings | None = None

    def order(self, channel: str, order: float) -> OrderTrack:
        try:
            return self.channels[channel].orders[float(order)]
        except KeyError:
            raise TrackingError(
                f"no order {order_key(order)} of channel {channel!r} in this result "
                f"(channels: {', '.join(self.channels)})"
            ) from None

    def to_json_dict(self) -> dict:
        """``{"reference", "channels": {name: {"orders": {"3": {…}}}}, "clutch_relative_rms_rpm"}``.

        Non-finite numbers become ``null``. Also carries ``settings`` (with ``tracking``, the
        settings object as a table) and ``warnings``.
        """
        settings = dict(self.settings)
        if self.tracking is not None:
            settings["tracking"] = self.tracking.to_dict()
        d = {
            "reference": self.reference,
            "channels": {
                name: {
                    "orders": {
                        order_key(o): track.to_json_dict() for o, track in ch.orders.items()
                    },
                    "fluctuation_rms_rpm": ch.fluctuation_rms_rpm,
                }
                for name, ch in self.channels.items()
            },
            "clutch_relative_rms_rpm": self.clutch_relative_rms_rpm,
            "run": self.run_name,
            "settings": settings,
            "warnings": list(self.warnings),
        }
        return json_clean(d)

    def table(self) -> str:
        """A text table: channel, order, critical rpm, frequency, peak amplitude, −3 dB width.

        A cut that is no resonance shows ``-`` for the critical speed and frequency, its maximum
        as the amplitude and ``max at N rpm`` in the last column.
        """
        amp = self.settings.get("amplitude", "peak")
        header = (
            f"{'channel':<16} {'order':>5} {'critical [rpm]':>14} {'frequency [Hz]':>14} "
            f"{amp + ' [rpm]':>12} {'-3 dB width [rpm]':>17}  method"
        )
        lines = [header, "-" * len(header)]
        for name, ch in self.channels.items():
            for o, track in ch.orders.items():
                r = track.resonance
                note = "" if r.is_resonance else f", no resonance (max at {r.max_at_rpm:.0f} rpm)"
                lines.append(
                    f"{name:<16} {order_key(o):>5} {_fmt(r.critical_rpm, 1):>14} "
                    f"{_fmt(r.frequency_hz, 2):>14} {_fmt(r.peak_amplitude_rpm, 2):>12} "
                    f"{_fmt(r.width_3db_rpm, 0):>17}  {track.method}{note}"
                )
        if self.clutch_relative_rms_rpm is not None:
            lines.append(
                f"clutch relative speed (flywheel - gearbox_input): "
                f"RMS {self.clutch_relative_rms_rpm:.2f} rpm over the run"
            )
        return "\n".join(lines)

    # -- persistence ---------------------------------------------------------------------------

    def save(self, folder_or_path: str | Path) -> Path:
        """Write ``NAME.json`` and ``NAME.npz`` (see the module doc); returns the JSON path.

        A path ending in ``.json`` names the JSON file; otherwise it is a folder (created) and
        the files are named after the run.
        """
        target = Path(folder_or_path)
        if target.suffix.lower() != ".json":
            from torsion.fileio import safe_file_name

            target = target / f"{safe_file_name(self.run_name or 'run')}.json"
        target.parent.mkdir(parents=True, exist_ok=True)
        arrays_path = target.with_suffix(".npz")
        arrays, layout = self._arrays()
        payload = self.to_json_dict()
        payload["format"] = FORMAT
        payload["arrays"] = arrays_path.name
        payload["layout"] = json_clean(layout)
        from torsion.fileio import write_atomic, write_text_atomic

        buffer = io.BytesIO()
        np.savez(buffer, **arrays)
        write_atomic(arrays_path, buffer.getvalue())
        write_text_atomic(target, json.dumps(payload, indent=1, allow_nan=False) + "\n")
        return target

    @classmethod
    def load(cls, path: str | Path) -> TrackingResult:
        """Read a result written by :meth:`save` (the JSON path, or a folder holding one)."""
        path = Path(path)
        if path.is_dir():
            found = sorted(path.glob("*.json"))
            if len(found) != 1:
                raise TrackingError(
                    f"{path}: expected one saved tracking result (NAME.json + NAME.npz), "
                    f"found {len(found)} JSON files; name the file"
                )
            path = found[0]
        try:
            payload = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            raise TrackingError(f"{path}: cannot read the tracking result: {exc}") from None
        if payload.get("format") != FORMAT or "arrays" not in payload:
            raise TrackingError(
                f"{path}: not a saved tracking result (expected format {FORMAT!r}; a plain "
                f"'torsion track --json' file has no arrays)"
            )
        arrays_path = path.parent / payload["arrays"]
        try:
            with np.load(arrays_path, allow_pickle=False) as npz:
                arrays = {k: npz[k] for k in npz.files}
        except (OSError, ValueError) as exc:
            raise TrackingError(f"{arrays_path}: cannot read the tracking arrays: {exc}") from None
        return _from_saved(payload, arrays, str(path))

    def _arrays(self) -> tuple[dict[str, np.ndarray], dict]:
        arrays: dict[str, np.ndarray] = {
            "time_s": self.time_s,
            "reference_rpm": self.reference_rpm,
        }
        if self.clutch_relative_speed_rpm is not None:
            arrays["clutch_relative_speed_rpm"] = self.clutch_relative_speed_rpm
        layout: dict[str, Any] = {
            "rate_hz": self.rate_hz,
            "source": self.source,
            "direction": self.direction,
            "channels": {},
        }
        for name, ch in self.channels.items():
            arrays[f"{name}|overall_rpm"] = ch.overall_rpm
            arrays[f"{name}|overall_rms_rpm"] = ch.overall_rms_rpm
            entry: dict[str, Any] = {
                "fluctuation_rms_rpm": ch.fluctuation_rms_rpm,
                "maps": {},
                "orders": {},
            }
            for kind, tmap in (("frequency_map", ch.frequency_map), ("order_map", ch.order_map)):
                if tmap is None:
                    continue
                scalars = {}
                for f in fields(TrackedMap):
                    value = getattr(tmap, f.name)
                    if isinstance(value, np.ndarray):
                        arrays[f"{name}|{kind}|{f.name}"] = value
                    else:
                        scalars[f.name] = value
                entry["maps"][kind] = scalars
            for o, track in ch.orders.items():
                key = order_key(o)
                for fname in ("rpm", "time_s", "amplitude_rpm"):
                    arrays[f"{name}|{key}|{fname}"] = getattr(track, fname)
                for fname in ("phase_deg", "envelope_rpm", "waveform_rpm"):
                    value = getattr(track, fname)
                    if value is not None:
                        arrays[f"{name}|{key}|{fname}"] = value
                entry["orders"][key] = {
                    "order": track.order,
                    "method": track.method,
                    "amplitude": track.amplitude,
                    "source": track.source,
                    "band": track.band,
                    "bandwidth_hz": track.bandwidth_hz,
                    "joint_orders": list(track.joint_orders),
                    "resonance": track.resonance.to_json_dict()
                    | {"settle_s": track.resonance.settle_s},
                }
            layout["channels"][name] = entry
        return arrays, layout


def _from_saved(payload: dict, arrays: dict[str, np.ndarray], where: str) -> TrackingResult:
    layout = payload.get("layout") or {}
    settings = dict(payload.get("settings") or {})
    tracking_dict = settings.pop("tracking", None)
    tracking = TrackingSettings.from_dict(tracking_dict) if tracking_dict else None

    def number(value: Any) -> float:
        return math.nan if value is None else float(value)

    def array(key: str) -> np.ndarray:
        try:
            return arrays[key]
        except KeyError:
            raise TrackingError(f"{where}: the array file has no {key!r}") from None

    channels: dict[str, ChannelTracking] = {}
    for name, entry in (layout.get("channels") or {}).items():
        maps: dict[str, TrackedMap | None] = {"frequency_map": None, "order_map": None}
        for kind, scalars in (entry.get("maps") or {}).items():
            values = dict(scalars)
            for f in fields(TrackedMap):
                key = f"{name}|{kind}|{f.name}"
                if key in arrays:
                    values[f.name] = arrays[key]
            maps[kind] = TrackedMap(**values)
        ch = ChannelTracking(
            name=name,
            fluctuation_rms_rpm=number(entry.get("fluctuation_rms_rpm")),
            frequency_map=maps["frequency_map"],
            order_map=maps["order_map"],
            overall_rpm=array(f"{name}|overall_rpm"),
            overall_rms_rpm=array(f"{name}|overall_rms_rpm"),
        )
        for key, o in (entry.get("orders") or {}).items():
            res = Resonance.from_json_dict(o["order"], o["amplitude"], o["resonance"])
            res.settle_s = number(o["resonance"].get("settle_s"))
            ch.orders[float(o["order"])] = OrderTrack(
                channel=name,
                order=float(o["order"]),
                method=o["method"],
                amplitude=o["amplitude"],
                rpm=array(f"{name}|{key}|rpm"),
                time_s=array(f"{name}|{key}|time_s"),
                amplitude_rpm=array(f"{name}|{key}|amplitude_rpm"),
                resonance=res,
                source=o["source"],
                band=o.get("band", ""),
                bandwidth_hz=number(o.get("bandwidth_hz")),
                phase_deg=arrays.get(f"{name}|{key}|phase_deg"),
                envelope_rpm=arrays.get(f"{name}|{key}|envelope_rpm"),
                waveform_rpm=arrays.get(f"{name}|{key}|waveform_rpm"),
                joint_orders=tuple(float(j) for j in o.get("joint_orders") or ()),
            )
        channels[name] = ch
    rel = payload.get("clutch_relative_rms_rpm")
    return TrackingResult(
        reference=payload["reference"],
        run_name=payload.get("run", ""),
        source=layout.get("source", ""),
        rate_hz=float(layout.get("rate_hz", math.nan)),
        direction=layout.get("direction", ""),
        time_s=array("time_s"),
        reference_rpm=array("reference_rpm"),
        channels=channels,
        clutch_relative_rms_rpm=None if rel is None else float(rel),
        clutch_relative_speed_rpm=arrays.get("clutch_relative_speed_rpm"),
        settings=settings,
        warnings=list(payload.get("warnings") or []),
        tracking=tracking,
    )


def _fmt(value: float, digits: int) -> str:
    return "-" if value is None or not math.isfinite(value) else f"{value:.{digits}f}"


def json_clean(value: Any) -> Any:
    """``value`` with numpy types as Python ones and non-finite floats as ``None``."""
    if isinstance(value, dict):
        return {str(k): json_clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [json_clean(v) for v in value]
    if isinstance(value, np.ndarray):
        return json_clean(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value
