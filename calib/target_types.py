"""The calibration's target types: a :class:`Case` (one gear, load and throttle, with the
measured runs' conditions), an :class:`Observation` (one measured number with its sigma) and a
:class:`TargetSet` of them; the campaign's one :class:`TrackingSettings`; case names and
throttle words."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any

from torsion.vocabulary import THROTTLES

from .errors import TargetError

TRACKING_RPM_STEP = 5.0  # rpm increment of the study's tracking
DEFAULT_ORDER = 3.0  # the firing order of the six-cylinder four-stroke engine
SHUFFLE_SIGMA_HZ = 0.1
RELATIVE_AMPLITUDE_SIGMA = 0.03
MIN_AMPLITUDE_SIGMA_RPM = 0.5
DEFAULT_LINEARIZATION_RPM = 1000.0  # as `torsion modes`
MODES = ("clutch", "shuffle")
QUANTITIES = ("frequency", "critical_speed", "amplitude", "clutch_rms", "damping")


def frequency_resolution_hz(order: float = DEFAULT_ORDER, rpm_step: float = TRACKING_RPM_STEP):
    """Frequency of one tracking increment of ``order``: ``order × rpm_step / 60`` Hz."""
    return order * rpm_step / 60.0


def amplitude_sigma(value: float) -> float:
    return max(MIN_AMPLITUDE_SIGMA_RPM, RELATIVE_AMPLITUDE_SIGMA * abs(value))


@dataclass(frozen=True)
class Case:
    """One operating case: gear, vehicle mass and throttle (a set of runs or typed targets).

    ``rpm`` is the engine speed of the linearization for modal predictions; ``start_rpm`` and
    ``end_rpm`` the run-up a nonlinear prediction simulates (``end_rpm`` 0: chosen from the
    resonance).
    """

    name: str
    gear: int
    load: str
    load_kg: float
    throttle: float
    rpm: float = DEFAULT_LINEARIZATION_RPM
    start_rpm: float = 650.0
    end_rpm: float = 0.0
    runs: tuple[str, ...] = ()
    kind: str = "run_up"  # or "tip_in": a tip-in test (shuffle targets)
    rate_hz: float = 0.0  # sample rate of the measured runs (0: the simulation default)
    duration_s: float = 0.0  # run-up: measured duration; tip-in: pedal hold
    ramp_s: float = 0.0  # tip-in / run-up: the pedal ramp's duration
    onset_rpm: float = 0.0  # run-up: speed before the pedal rise leading into it (0: unknown)
    onset_lead_s: float = 0.0  # run-up: from that rise's onset to the run's start
    fit_end_rpm: float = 0.0  # run-up: a prediction of its peaks needs the run to here (0: all)
    tracking: Any = None  # the TrackingSettings that tracked the measured runs
    teeth: tuple[tuple[str, int], ...] = ()  # (place, teeth) of the runs' pulse sensors

    def label(self) -> str:
        thr = {1.0: "WOT", 0.5: "POT"}.get(self.throttle, f"throttle {self.throttle:g}")
        return f"gear {self.gear}, {self.load} ({self.load_kg:.0f} kg), {thr}"


@dataclass(frozen=True)
class Observation:
    """One measured number of one case.

    ``quantity``: ``frequency`` (Hz; ``mode`` clutch or shuffle), ``critical_speed`` (rpm, the
    critical engine speed of ``order``), ``amplitude`` (rpm, peak of ``order`` at ``location``),
    ``clutch_rms`` (rpm, RMS of the clutch relative speed fluctuation over the run).
    """

    case: str
    quantity: str
    value: float
    sigma: float
    mode: str = "clutch"
    location: str = ""
    order: float = DEFAULT_ORDER
    source: str = ""
    # the same measurement as another observation of its case (a resonance's critical speed is
    # 60 × its frequency / order): predicted and shown, not counted in chi2 or its dof
    derived: bool = False
    # what sigma is made of: ((part, value), ...) in the observation's unit, added in quadrature
    sigma_parts: tuple = ()
    # the sensor the target was read from is suspect (ingest's channel diagnostics): why
    sensor_note: str = ""

    @property
    def unit(self) -> str:
        if self.quantity == "damping":
            return "1"
        return "Hz" if self.quantity == "frequency" else "rpm"

    def label(self) -> str:
        if self.quantity == "damping":
            return f"{self.mode} damping ratio"
        if self.quantity == "frequency":
            return f"{self.mode} frequency"
        if self.quantity == "critical_speed":
            return f"order {self.order:g} critical speed"
        if self.quantity == "amplitude":
            return f"order {self.order:g} peak at {self.location}"
        return "clutch relative RMS"


@dataclass
class TargetSet:
    cases: list[Case]
    observations: list[Observation]
    source: str
    warnings: list[str] = field(default_factory=list)

    def case(self, name: str) -> Case:
        for c in self.cases:
            if c.name == name:
                return c
        raise KeyError(name)

    def of_case(self, name: str) -> list[Observation]:
        return [o for o in self.observations if o.case == name]

    def select(self, keep) -> TargetSet:
        """Only the observations ``keep(obs)`` accepts, and the cases that still have some."""
        obs = [o for o in self.observations if keep(o)]
        names = {o.case for o in obs}
        return TargetSet(
            [c for c in self.cases if c.name in names], obs, self.source, list(self.warnings)
        )


def case_name(gear: int, load: str, load_kg: float, throttle: float) -> str:
    text = load.lower() if load.lower() in ("empty", "full") else f"{load_kg:.0f}kg"
    thr = {1.0: "wot", 0.5: "pot"}.get(throttle, f"thr{throttle:g}")
    return f"g{gear:02d}_{text}_{thr}"


def parse_throttle(raw: Any, where: str) -> float:
    if isinstance(raw, str):
        key = raw.strip().lower()
        if key in THROTTLES:
            return THROTTLES[key]
        try:
            raw = float(key)
        except ValueError:
            raise TargetError(
                f"{where}: throttle {raw!r}: expected 'wot', 'pot' or a number 0-1"
            ) from None
    if isinstance(raw, bool) or not isinstance(raw, int | float):
        raise TargetError(f"{where}: throttle: expected 'wot', 'pot' or a number 0-1")
    value = float(raw)
    if not 0.0 < value <= 1.0:
        raise TargetError(f"{where}: throttle {raw!r}: expected a value in (0, 1]")
    return value


PEDAL_STEP = 0.05  # a part-throttle run's pedal, as the throttle of its case, to 5 %


def run_throttle(row: dict, where: str) -> float:
    """The throttle of one runs.csv row: WOT 1; a number as written; a part-throttle run
    (``pot``) at the pedal its driver held (``pedal_held_pct``, to 5 %), which the simulations
    of its case repeat; ``pot`` without a pedal record: 0.5."""
    raw = (row.get("throttle") or "wot").strip()
    value = parse_throttle(raw, where)
    if raw.lower() == "pot":
        try:  # folders ingested before the held pedal was recorded: the run's mean pedal
            pedal = row.get("pedal_held_pct") or row.get("pedal_mean_pct") or "nan"
            held = float(pedal) / 100.0
        except ValueError:
            held = math.nan
        if math.isfinite(held) and 0.0 < held <= 1.0:
            value = max(PEDAL_STEP, round(held / PEDAL_STEP) * PEDAL_STEP)
            value = round(value, 6)
    return value


def as_orders(order) -> tuple[float, ...]:
    """One engine order or several (a number, a sequence, or a text like ``"1.5,3"``), as a
    tuple of distinct positive floats in the given order."""
    if isinstance(order, str):
        parts = [p for p in order.replace(" ", "").split(",") if p]
    elif isinstance(order, int | float):
        parts = [order]
    else:
        parts = list(order)
    try:
        orders = [float(o) for o in parts]
    except (TypeError, ValueError):
        raise TargetError(f"orders {order!r}: expected numbers such as 3 or 1.5,3") from None
    if not orders or any(not (math.isfinite(o) and 0 < o <= 100) for o in orders):
        raise TargetError(f"orders {order!r}: expected engine orders between 0 and 100")
    return tuple(dict.fromkeys(orders))


def campaign_tracking(order=DEFAULT_ORDER, method: str = "map"):
    """The one :class:`TrackingSettings` of a campaign's runs (stored with every case, reused
    for its predictions); ``order``: one engine order or several."""
    from torsion.ingest.tracking.settings import TrackingSettings

    return TrackingSettings(orders=as_orders(order), method=method, rpm_step=TRACKING_RPM_STEP)
