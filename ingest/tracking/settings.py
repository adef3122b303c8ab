"""The settings that track a run: one frozen object, stored with every tracking result.

A measured run and every prediction compared with it are tracked with the same
:class:`TrackingSettings` (the calibration's like-for-like rule): the object is saved beside the
result (``TrackingResult.to_json_dict()["settings"]``) and loaded wherever the run is tracked
again. Fields are the keyword options of :func:`~torsion.ingest.tracking.track.track_run`; their
meanings and defaults are documented here, on the class, and ``torsion track``'s options take
their defaults from it (:data:`DEFAULTS`). The default method is ``"map"``: it needs no
compiled kernel (``torsion track`` starts without numba) and calibration reads its targets from
the maps. ``torsion run`` starts its ``[tracking]`` from the same defaults
(``torsion.workflow.campaign.DEFAULT_TRACKING``); the sample manifest states ``method = "vkf"``:
its simulated run-ups cross each clutch-mode resonance fast, and the Vold-Kalman filter finds
every one, which the demo's test holds it to.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields, replace
from typing import Any

from .errors import TrackingError


@dataclass(frozen=True)
class TrackingSettings:
    """How a run is tracked (:func:`~torsion.ingest.tracking.track.track_run`).

    orders : float or sequence of float
        Orders of the reference shaft to cut (3 = the firing order of a six-cylinder
        four-stroke engine).
    method : {"map", "vkf"}
        Order cuts from the maps (RMS band sum) or by the Vold-Kalman filter (all orders
        jointly; also phase and waveform).
    rpm_step : float
        rpm increment of the tracked spectra and of the cuts (default 5 rpm, as the study).
    amplitude : {"peak", "rms", "pp"}
        Amplitude format of cuts, resonances and the displayed maps (peak = sqrt 2 RMS).
    channels : sequence of str, optional
        Channels to track (default: all speed channels of the run, the reference included).
    reference : str, optional
        Reference channel (default ``run.reference``).
    window, correction : str
        Window (``hann`` default, ``flattop``, ``uniform``) and the correction the maps are
        displayed with (``amplitude`` default, or ``energy``). Cuts always sum energy-corrected
        lines.
    db, db_reference_rpm : bool, float
        Display maps in dB re ``db_reference_rpm`` (cuts stay linear).
    frame_s, resolution_hz : float, optional
        Frequency-map frame (seconds) or its resolution Δf = 1 / frame. Default: the frame over
        which the reference moves by ``frame_span_rpm`` at the run's sweep rate.
    frame_revolutions : float, optional
        Order-map block (revolutions; Δorder = 1 / revolutions). Default from
        ``frame_span_rpm`` at the lowest rpm, 2–32 revolutions.
    frame_span_rpm : float
        How far the reference may move within one map frame (40 rpm).
    cut_from : {"order", "frequency"}
        Map the ``map`` cuts come from (order map by default: constant order resolution and no
        smear of the order across the frame).
    band_orders, band_hz : float, optional
        Full width of the cut band, as an order width or in Hz; default two lines either side
        plus the order's smear over the frame.
    bandwidth_hz, bandwidth_fraction : float, optional
        Vold-Kalman full −3 dB band in Hz, or as a fraction of the order frequency. Default:
        set from the run per sample (``4 / τ`` of the resonance passage along the run, wider at
        a fast peak with the neighbours held stiff there, see ``vkf_plan.vkf_auto_bandwidth``).
    filter_order : int
        Vold-Kalman structural order ``s`` (1–3; 2 by default).
    joint_neighbours : bool
        Track the engine half orders next to each requested order (``o ± 0.5`` engine orders)
        jointly with it when the sweep leaves them distinguishable (default ``True``); they are
        named in ``settings["vkf"]["joint_orders"]`` and not returned.
    direction : {"auto", "up", "down"}
        Run-up or run-down (auto: from the first and last reference speed).
    trend_cutoff_hz : float
        Cutoff of the slow trend removed from every speed (2 Hz).
    max_map_order : float, optional
        Top of the order map (default ``max(12, 1.5 × highest order)``).
    maps : bool
        Compute the colormaps (needed for ``method="map"``).
    keep_waveforms : bool
        Keep the Vold-Kalman envelopes and waveforms on the full time base.
    """

    orders: tuple[float, ...] = (3.0,)
    method: str = "map"
    rpm_step: float = 5.0
    amplitude: str = "peak"
    channels: tuple[str, ...] | None = None
    reference: str | None = None
    window: str = "hann"
    correction: str = "amplitude"
    db: bool = False
    db_reference_rpm: float = 1.0
    frame_s: float | None = None
    resolution_hz: float | None = None
    frame_revolutions: float | None = None
    frame_span_rpm: float = 40.0
    cut_from: str = "order"
    band_orders: float | None = None
    band_hz: float | None = None
    bandwidth_hz: float | None = None
    bandwidth_fraction: float | None = None
    filter_order: int = 2
    joint_neighbours: bool = True
    direction: str = "auto"
    trend_cutoff_hz: float = 2.0
    max_map_order: float | None = None
    maps: bool = True
    keep_waveforms: bool = True

    def __post_init__(self) -> None:
        orders = self.orders
        if isinstance(orders, int | float):
            orders = (orders,)
        object.__setattr__(self, "orders", tuple(float(o) for o in orders))
        if self.channels is not None:
            object.__setattr__(self, "channels", tuple(str(c) for c in self.channels))

    def kwargs(self) -> dict[str, Any]:
        """The keyword arguments of ``track_run`` these settings stand for."""
        return {f.name: getattr(self, f.name) for f in fields(self)}

    def with_(self, **changes: Any) -> TrackingSettings:
        """A copy with ``changes`` (unknown names are an error naming them)."""
        unknown = sorted(set(changes) - {f.name for f in fields(self)})
        if unknown:
            raise TrackingError(f"unknown tracking setting(s): {', '.join(unknown)}")
        return replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        out = asdict(self)
        out["orders"] = list(self.orders)
        if self.channels is not None:
            out["channels"] = list(self.channels)
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> TrackingSettings:
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise TrackingError(f"unknown tracking setting(s): {', '.join(unknown)}")
        return cls(**data)

    @classmethod
    def from_table(
        cls, table: dict[str, Any], where: str = "[tracking]", base: TrackingSettings | None = None
    ) -> TrackingSettings:
        """Settings from a TOML table (a manifest's or a targets file's ``[tracking]``) over
        ``base`` (default: the defaults). Every key is a field name; an unknown key, or a value
        of the wrong kind, is a :class:`TrackingError` naming ``where`` and the key."""
        if not isinstance(table, dict):
            raise TrackingError(f"{where}: expected a table of tracking settings")
        base = base or cls()
        known = {f.name: f for f in fields(cls)}
        unknown = sorted(set(table) - set(known))
        if unknown:
            raise TrackingError(
                f"{where}: unknown tracking setting(s): {', '.join(unknown)} (known: "
                + ", ".join(known)
                + ")"
            )
        for key, value in table.items():
            default = getattr(DEFAULTS, key)
            if isinstance(default, bool) and not isinstance(value, bool):
                raise TrackingError(f"{where}: {key}: expected true or false, found {value!r}")
            if isinstance(default, str) and not isinstance(value, str):
                raise TrackingError(f"{where}: {key}: expected text, found {value!r}")
            if key in ("orders", "channels") and isinstance(value, str):
                raise TrackingError(f"{where}: {key}: expected a list, found {value!r}")
        try:
            return replace(base, **table)
        except (TypeError, ValueError) as exc:
            raise TrackingError(f"{where}: {exc}") from None

    def to_table(self) -> dict[str, Any]:
        """The settings as a TOML table: the fields that differ from the defaults (``None``
        has no TOML form; :meth:`from_table` of it gives these settings back)."""
        out = {}
        for f in fields(self):
            value = getattr(self, f.name)
            if value != getattr(DEFAULTS, f.name):
                out[f.name] = list(value) if isinstance(value, tuple) else value
        return out


DEFAULTS = TrackingSettings()  # every field's default (the command line's defaults come from it)
