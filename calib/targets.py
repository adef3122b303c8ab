"""Calibration targets: what the truck really does, per gear, load case and throttle.

Targets come from a targets TOML (a user with a list of frequencies per gear) or from tracked
runs of a campaign folder (``torsion ingest --out DIR``). Either way they become one
:class:`TargetSet`: the :class:`Case` list (one gear, vehicle mass and throttle each) and the
:class:`Observation` list (one measured number each, with its uncertainty ``sigma``).

Targets TOML::

    [[target]]
    gear = 10
    load = "full"                  # or load_kg = 30000 ("empty", "full", "30 t" …)
    mode = "clutch"                # or "shuffle"
    frequency_hz = 40.0
    sigma_hz = 0.25                # optional (default: the tracking resolution, below)
    throttle = "wot"               # optional: "wot" (1.0, default), "pot" (0.5) or 0-1
    location = "gearbox_input"     # amplitude targets: place, order and 3rd-order peak
    order = 3
    peak_amplitude_rpm = 69.3
    sigma_amplitude_rpm = 2.0      # optional
    critical_rpm = 800             # optional: critical engine speed of the order (sigma_rpm)
    clutch_relative_rms_rpm = 42.3 # optional: RMS of the clutch relative speed (sigma_rms_rpm)

Default uncertainties (used when a sigma is not given) follow the tracking resolution of the
study ("the resolution is 5 rpm or 0.25 Hz", section "Parametric effects"): one rpm increment of
the tracking for a critical speed (5 rpm), the order frequency of one increment for a
resonance frequency (3 × 5 / 60 = 0.25 Hz for the 3rd order), 0.1 Hz for a shuffle frequency
(read from a few cycles at the run start, the study reports it to 0.1 Hz), 3 % for peak
amplitudes and RMS values (the amplitude accuracy of a windowed order cut), at least 0.5 rpm.
From tracked runs the uncertainty of a case is sqrt(resolution² + s²/n) with s the standard
deviation of its n repeated runs.
"""

from __future__ import annotations

import difflib
import math
import re
import tomllib
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from torsion.vocabulary import PLACES, THROTTLES

from .errors import TargetError

TRACKING_RPM_STEP = 5.0  # rpm increment of the study's tracking
DEFAULT_ORDER = 3.0  # the firing order of the six-cylinder four-stroke engine
SHUFFLE_SIGMA_HZ = 0.1
RELATIVE_AMPLITUDE_SIGMA = 0.03
MIN_AMPLITUDE_SIGMA_RPM = 0.5
DEFAULT_LINEARIZATION_RPM = 1000.0  # as `torsion modes`
MODES = ("clutch", "shuffle")
QUANTITIES = ("frequency", "critical_speed", "amplitude", "clutch_rms", "damping")

TARGET_FIELDS = {
    "gear",
    "load",
    "load_kg",
    "mode",
    "frequency_hz",
    "sigma_hz",
    "throttle",
    "location",
    "order",
    "peak_amplitude_rpm",
    "sigma_amplitude_rpm",
    "critical_rpm",
    "sigma_rpm",
    "clutch_relative_rms_rpm",
    "sigma_rms_rpm",
    "rpm",
    "start_rpm",
    "end_rpm",
    "ramp_s",
    "name",
}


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


def _number(entry: dict, key: str, where: str, positive: bool = True) -> float | None:
    if key not in entry:
        return None
    raw = entry[key]
    if isinstance(raw, bool) or not isinstance(raw, int | float):
        raise TargetError(f"{where}: field {key!r}: expected a number, found {raw!r}")
    value = float(raw)
    if not math.isfinite(value) or (positive and value <= 0):
        raise TargetError(f"{where}: field {key!r}: expected a positive number, found {raw!r}")
    return value


def read_targets_toml(path: str | Path, params) -> TargetSet:
    """Read a targets TOML (module doc) against ``params`` (for gears and load masses)."""
    from torsion.model.errors import ParameterError
    from torsion.model.params import load_mass_kg

    path = Path(path)
    try:
        text = path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise TargetError(f"targets file {path} does not exist") from None
    except UnicodeDecodeError as exc:
        raise TargetError(f"{path}: not UTF-8 text ({exc})") from None
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise TargetError(f"{path}: malformed TOML: {exc}") from None
    unknown_top = set(data) - {"target"}
    if unknown_top:
        raise TargetError(
            f"{path}: unknown table(s) {sorted(unknown_top)}; expected [[target]] entries"
        )
    entries = data.get("target")
    if not isinstance(entries, list) or not entries:
        raise TargetError(f"{path}: no [[target]] entries")
    cases: dict[str, Case] = {}
    observations: list[Observation] = []
    for n, entry in enumerate(entries, start=1):
        where = f"{path}: target #{n}"
        if not isinstance(entry, dict):
            raise TargetError(f"{where}: expected a table of fields")
        unknown = set(entry) - TARGET_FIELDS
        if unknown:
            hints = []
            for u in sorted(unknown):
                close = difflib.get_close_matches(u, TARGET_FIELDS, n=1)
                hints.append(f"{u!r}" + (f" (did you mean {close[0]!r}?)" if close else ""))
            raise TargetError(
                f"{where}: unknown field(s) {', '.join(hints)}; allowed: "
                f"{', '.join(sorted(TARGET_FIELDS))}"
            )
        if "gear" not in entry:
            raise TargetError(f"{where}: field 'gear' is missing")
        gear = entry["gear"]
        if isinstance(gear, bool) or not isinstance(gear, int):
            raise TargetError(f"{where}: field 'gear': expected a whole number, found {gear!r}")
        if not 1 <= gear <= params.gear_count:
            raise TargetError(
                f"{where}: field 'gear': {gear} is out of range (gears 1-{params.gear_count})"
            )
        if ("load" in entry) == ("load_kg" in entry):
            raise TargetError(
                f"{where}: give exactly one of 'load' (\"empty\", \"full\" or a mass) and 'load_kg'"
            )
        if "load_kg" in entry:
            load_kg = _number(entry, "load_kg", where)
            load = f"{load_kg:.0f} kg"
        else:
            load = entry["load"]
            if not isinstance(load, str | int | float) or isinstance(load, bool):
                raise TargetError(f"{where}: field 'load': expected text like \"full\"")
            load = str(load)
            try:
                load_kg = load_mass_kg(params, load)
            except ParameterError as exc:
                raise TargetError(f"{where}: field 'load': {exc}") from None
        throttle = parse_throttle(entry.get("throttle", "wot"), where)
        mode = entry.get("mode")
        if mode is not None and mode not in MODES:
            raise TargetError(
                f"{where}: field 'mode': expected 'clutch' or 'shuffle', found {mode!r}"
            )
        order = _number(entry, "order", where) or DEFAULT_ORDER
        rpm = _number(entry, "rpm", where) or DEFAULT_LINEARIZATION_RPM
        start_rpm = _number(entry, "start_rpm", where) or 650.0
        end_rpm = _number(entry, "end_rpm", where) or 0.0
        ramp_s = _number(entry, "ramp_s", where) or 0.0  # 0: the default pedal ramp
        name = case_name(gear, load, load_kg, throttle)
        if "name" in entry:
            name = str(entry["name"])
            if not re.fullmatch(r"[A-Za-z0-9_.-]+", name):
                raise TargetError(f"{where}: field 'name' {name!r}: use letters, digits, _ . -")
        case = Case(name, gear, load, load_kg, throttle, rpm, start_rpm, end_rpm, ramp_s=ramp_s)
        if name in cases and cases[name] != case:
            old = cases[name]
            if (old.gear, round(old.load_kg), old.throttle) != (gear, round(load_kg), throttle):
                raise TargetError(f"{where}: case name {name!r} is used for another case")
            case = replace(old, rpm=old.rpm, end_rpm=max(old.end_rpm, end_rpm))
        cases[name] = case
        found = 0
        source = f"{path.name} target #{n}"
        frequency = _number(entry, "frequency_hz", where)
        if frequency is not None:
            if mode is None:
                raise TargetError(
                    f"{where}: field 'mode' is missing: say which mode frequency_hz is "
                    "('clutch' or 'shuffle')"
                )
            default = SHUFFLE_SIGMA_HZ if mode == "shuffle" else frequency_resolution_hz(order)
            sigma = _number(entry, "sigma_hz", where) or default
            observations.append(
                Observation(name, "frequency", frequency, sigma, mode, order=order, source=source)
            )
            found += 1
        elif "sigma_hz" in entry:
            raise TargetError(f"{where}: 'sigma_hz' given without 'frequency_hz'")
        critical = _number(entry, "critical_rpm", where)
        if critical is not None:
            sigma = _number(entry, "sigma_rpm", where) or TRACKING_RPM_STEP
            # with the clutch frequency of the same resonance it is the same measurement
            # (60 f / order): shown after the fit, not counted a second time
            derived = frequency is not None and mode == "clutch"
            observations.append(
                Observation(
                    name,
                    "critical_speed",
                    critical,
                    sigma,
                    "clutch",
                    order=order,
                    source=source,
                    derived=derived,
                )
            )
            found += 1
        amplitude = _number(entry, "peak_amplitude_rpm", where)
        if amplitude is not None:
            location = entry.get("location")
            if location is None:
                raise TargetError(
                    f"{where}: 'peak_amplitude_rpm' needs 'location' (one of {', '.join(PLACES)})"
                )
            if location not in PLACES:
                raise TargetError(
                    f"{where}: field 'location' {location!r}: expected one of {', '.join(PLACES)}"
                )
            sigma = _number(entry, "sigma_amplitude_rpm", where) or amplitude_sigma(amplitude)
            observations.append(
                Observation(name, "amplitude", amplitude, sigma, "clutch", location, order, source)
            )
            found += 1
        elif "location" in entry:
            raise TargetError(f"{where}: 'location' given without 'peak_amplitude_rpm'")
        rms = _number(entry, "clutch_relative_rms_rpm", where)
        if rms is not None:
            sigma = _number(entry, "sigma_rms_rpm", where) or amplitude_sigma(rms)
            observations.append(Observation(name, "clutch_rms", rms, sigma, "", source=source))
            found += 1
        if not found:
            raise TargetError(
                f"{where}: no target value; give frequency_hz (with mode), critical_rpm, "
                "peak_amplitude_rpm (with location) or clutch_relative_rms_rpm"
            )
    return TargetSet(list(cases.values()), [_with_floor(o) for o in observations], str(path))


def _with_floor(o: Observation) -> Observation:
    """A typed target's sigma (the measurement's, as given or by default) with the model floor
    added in quadrature (calib.measurement)."""
    from .measurement import combine, model_floor

    sigma, parts = combine(
        {"measurement": o.sigma, "model floor": model_floor(o.quantity, o.mode, o.value)}
    )
    return replace(o, sigma=sigma, sigma_parts=parts)


# ---- targets from tracked runs ----------------------------------------------------------------
def shuffle_frequency(
    time_s,
    speeds_rpm: dict,
    band_hz: tuple[float, float] = (1.5, 8.0),
    window_s: float = 3.0,
    places: tuple[str, ...] = ("gearbox_output", "middle_axle", "rear_axle", "gearbox_input"),
    prominence: float = 4.0,
) -> tuple[float, float] | None:
    """Shuffle frequency [Hz] at the start of a run-up, and its uncertainty, or None.

    The shuffle shows as a low-frequency oscillation of the driveline behind the clutch at the
    beginning of an acceleration (study, Figures 8 and 14: 3.4 Hz measured). The first
    ``window_s`` of the first channel of ``places`` present, less a quadratic trend (the
    run-up), Hann-windowed and zero-padded 16×: the largest line in ``band_hz``, refined by a
    parabola through the log-magnitudes of its neighbours. Present when that line stands
    ``prominence`` times above the band's median; uncertainty 1/(4 T) Hz over a window of T s
    (a quarter of the line spacing, the accuracy of an interpolated peak on a clean tone).
    """
    import numpy as np

    time_s = np.asarray(time_s, dtype=float)
    place = next((p for p in places if p in speeds_rpm), None)
    if place is None or len(time_s) < 16:
        return None
    rate = (len(time_s) - 1) / (time_s[-1] - time_s[0])
    n = min(len(time_s), max(16, round(window_s * rate)))
    t = time_s[:n] - time_s[0]
    y = np.asarray(speeds_rpm[place], dtype=float)[:n]
    y = y - np.polyval(np.polyfit(t, y, 2), t)
    duration = n / rate
    if duration * band_hz[0] < 2.0:
        return None  # fewer than two cycles of the lowest frequency: nothing to read
    w = np.hanning(n)
    pad = 16 * int(2 ** math.ceil(math.log2(n)))
    spectrum = np.abs(np.fft.rfft(y * w, pad))
    freqs = np.fft.rfftfreq(pad, 1.0 / rate)
    inside = np.flatnonzero((freqs >= band_hz[0]) & (freqs <= band_hz[1]))
    if len(inside) < 3:
        return None
    i = inside[int(np.argmax(spectrum[inside]))]
    coarse = np.abs(np.fft.rfft(y * w))[
        (np.fft.rfftfreq(n, 1.0 / rate) >= band_hz[0])
        & (np.fft.rfftfreq(n, 1.0 / rate) <= band_hz[1])
    ]
    floor = float(np.median(coarse)) if len(coarse) else 0.0
    if i in (inside[0], inside[-1]) or spectrum[i] < prominence * max(floor, 1e-12):
        return None
    a, b, c = np.log(np.maximum(spectrum[i - 1 : i + 2], 1e-300))
    denom = a - 2 * b + c
    shift = 0.5 * (a - c) / denom if denom < 0 else 0.0
    frequency = float(freqs[i] + shift * (freqs[1] - freqs[0]))
    return frequency, 1.0 / (4.0 * duration)


def _campaign_paths(folder: Path) -> tuple[Path, Path]:
    for candidate in (folder, folder / "ingest"):
        if (candidate / "runs.csv").is_file():
            return candidate / "runs.csv", candidate / "runs"
    raise TargetError(
        f"{folder}: not a campaign folder: expected runs.csv and runs/<run>.csv as written by "
        "'torsion ingest --out DIR' (or a results folder holding ingest/)"
    )


def read_runs_table(folder: str | Path) -> list[dict[str, str]]:
    import csv

    runs_csv, _ = _campaign_paths(Path(folder))
    with open(runs_csv, newline="", encoding="utf-8") as handle:
        rows = list(csv.DictReader(handle))
    needed = {"run", "gear", "load", "throttle"}
    if rows and not needed <= set(rows[0]):
        raise TargetError(
            f"{runs_csv}: columns {sorted(needed - set(rows[0]))} are missing "
            f"(found {', '.join(rows[0])})"
        )
    return rows


EDGE_STEPS = 3  # rpm increments from either end of a run within which a maximum is an edge
BROAD_STEPS = 20  # a maximum this many increments inside the run needs only its upper -3 dB point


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


def tip_in_targets(path: str, row: dict) -> dict:
    """The shuffle of one tip-in run CSV (:func:`torsion.ingest.shuffle.shuffle_estimate`)."""
    from torsion.ingest.shuffle import shuffle_estimate
    from torsion.ingest.tracking import read_speed_csv

    run = read_speed_csv(path)
    ramp = float(row.get("ramp_s") or 0.0)
    warnings: list[str] = []
    t = run.time_s
    try:
        onset = float(row.get("onset_s") or "nan")
    except ValueError:
        onset = math.nan
    # the ringing from the end of the pedal ramp (from its onset, when ingest found it)
    begin = onset + ramp if math.isfinite(onset) and t[0] - 0.1 <= onset <= t[-1] else t[0] + ramp
    est = shuffle_estimate(t, run.speeds_rpm, begin, t[-1], warnings=warnings, where=str(path))
    rate = (len(t) - 1) / (t[-1] - t[0])
    return {
        "shuffle": est,
        "warnings": warnings,
        "rate_hz": rate,
        "duration_s": t[-1] - t[0],
        "teeth": _teeth(path),
    }


def _teeth(path) -> tuple[tuple[str, int], ...]:
    """(place, teeth) from the run's sensors sidecar (``<run>.sensors.json``), if any."""
    import json

    side = Path(path).with_suffix(".sensors.json")
    try:
        data = json.loads(side.read_text(encoding="utf-8"))
        return tuple(sorted((str(k), int(v)) for k, v in (data.get("teeth") or {}).items()))
    except (OSError, ValueError, TypeError, AttributeError):
        return ()


def saved_tracking(saved: str | Path | None, settings):
    """The :class:`TrackingResult` saved at ``saved`` if it was tracked with ``settings``
    (track once: a result is reused only for the very settings it was made with), else None."""
    if saved is None or not Path(saved).is_file():
        return None
    from torsion.ingest.tracking.result import TrackingResult

    try:
        result = TrackingResult.load(saved)
    except (OSError, ValueError, KeyError, TypeError):
        return None
    return result if result.tracking == settings else None


FIT_FLOOR = 0.6  # the resonance fit's lowest sample (ingest.tracking.resonance.FIT_FLOOR)


def _needed_rpm(rpm, amplitude, r) -> float:
    """How far a prediction must run for this resonance: where the cut falls below the fit's
    floor above the peak, plus a margin for a peak that moves with the parameters (15 % of the
    critical speed, at least 150 rpm); ``inf`` when it never falls that low in the run."""
    import numpy as np

    x = np.asarray(rpm, dtype=float)
    a = np.asarray(amplitude, dtype=float)
    above = np.flatnonzero((x > r.critical_rpm) & (a < FIT_FLOOR * r.peak_amplitude_rpm))
    if not len(above):
        return math.inf
    return float(x[above[0]]) + max(150.0, 0.15 * r.critical_rpm)


def track_run_targets(
    path: str, order, method: str, settings=None, saved: str | Path | None = None
) -> dict:
    """Track one run CSV (or load its result saved at ``saved``, when it was tracked with the
    same settings): per engine order (``order``: one or several), the clutch-mode resonance
    and the peaks per place; the clutch RMS. ``peaks``/``not_resonant`` are the first order's,
    ``by_order`` holds every order's."""
    from torsion.ingest.tracking import read_speed_csv, track_run

    orders = as_orders(order)
    settings = settings or campaign_tracking(orders, method)
    run = read_speed_csv(path)
    result = saved_tracking(saved, settings) or track_run(run, **settings.kwargs())
    warnings = list(result.warnings)
    t = run.time_s
    rate = (len(t) - 1) / (t[-1] - t[0]) if len(t) > 1 else 0.0
    by_order, needed = {}, []
    for o in orders:
        peaks, edge_places = {}, []
        for place in run.speeds_rpm:
            if place not in PLACES:
                continue
            found = _order_peak(result.order(place, o), place, o, path, warnings)
            if found is None:
                edge_places.append(place)
                continue
            peaks[place], need = found
            needed.append(need)
        by_order[o] = {"peaks": peaks, "not_resonant": edge_places}
    first = by_order[orders[0]]
    return {
        "teeth": _teeth(path),
        "peaks": first["peaks"],
        "not_resonant": first["not_resonant"],
        "by_order": by_order,
        "needed_rpm": max(needed) if needed and all(math.isfinite(v) for v in needed) else 0.0,
        "clutch_relative_rms_rpm": result.clutch_relative_rms_rpm,
        "channels": sorted(run.speeds_rpm),
        "rpm_range": result.settings.get("rpm_range"),
        "resolved": {
            k: result.settings[k]
            for k in ("frame_s", "frame_revolutions")
            if result.settings.get(k) is not None
        },
        "rate_hz": rate,
        "rpm_step": float(settings.rpm_step),
        "duration_s": float(t[-1] - t[0]) if len(t) > 1 else 0.0,
        "warnings": warnings,
    }


def fitted_resonance(track, order: float):
    """The resonance fit of one order cut without the 3 dB rise-and-fall rule (the tracker's
    estimator, :func:`torsion.ingest.tracking.resonance.find_resonance`): how a cut just short
    of the rule is estimated, alike in the measurement and in its predictions."""
    from torsion.ingest.tracking.resonance import find_resonance

    return find_resonance(
        track.rpm,
        track.amplitude_rpm,
        order,
        track.amplitude,
        time_s=track.time_s,
        settle_s=track.resonance.settle_s,
        require_rise_fall=False,
    )


def _order_peak(track, place: str, order: float, path, warnings: list[str]):
    """((critical rpm, frequency Hz, peak rpm), rpm the prediction must reach) of one order's
    cut at ``place``, or None (with a warning) when its maximum is not a resonance the order
    crossed inside the run."""
    r = track.resonance
    if place == "gearbox_input" and not r.is_resonance and len(track.rpm):
        # the clutch mode, heavily damped, near the run's start: its cut need not fall
        # 3 dB towards the start. Estimated by the same resonance fit the predictions
        # use; the rule below (upper -3 dB point and a maximum well inside) decides.
        r = fitted_resonance(track, order)
    rpm = [float(x) for x in track.rpm] if len(track.rpm) else []
    # a maximum at either end of the swept range, or one that does not fall by 3 dB on
    # both sides inside the run, is where the run starts or stops, not a resonance the
    # order crossed: no target from it
    at_edge = bool(rpm) and min(abs(r.critical_rpm - rpm[0]), abs(r.critical_rpm - rpm[-1])) <= (
        EDGE_STEPS * TRACKING_RPM_STEP
    )
    margin = EDGE_STEPS * TRACKING_RPM_STEP
    lower, upper = (r.lower_3db_rpm or math.nan), (r.upper_3db_rpm or math.nan)
    lo_rpm, hi_rpm = (min(rpm[0], rpm[-1]), max(rpm[0], rpm[-1])) if rpm else (0, 0)
    below = math.isfinite(lower) and lower > lo_rpm + margin
    above = math.isfinite(upper) and upper < hi_rpm - margin
    # both half-power points inside the run; or, for a heavily damped resonance near
    # the run's start, the upper one and a maximum well inside (BROAD_STEPS from the
    # start): a local maximum the prediction, tracked alike, is compared with
    inside = min(r.critical_rpm - lo_rpm, hi_rpm - r.critical_rpm) >= (
        BROAD_STEPS * TRACKING_RPM_STEP
    )
    resolved = bool(rpm) and ((below and above) or (above and inside))
    if at_edge or not resolved:
        if place != "gearbox_input":
            # no peak target there (listed in ``not_resonant``): the clutch mode's own place
            # is the gearbox input, elsewhere a cut without a resonance is common physics
            return None
        at = r.critical_rpm if math.isfinite(r.critical_rpm) else r.max_at_rpm
        span = f"{rpm[0]:.0f}-{rpm[-1]:.0f} rpm" if rpm else "no speeds tracked"
        warnings.append(
            f"{path}: {place} order {order:g} maximum at {at:.0f} rpm is not a resonance inside "
            f"the run ({span}; {'at its edge' if at_edge else 'no -3 dB point on both sides'})"
            ": no target"
        )
        return None
    peak = (r.critical_rpm, r.frequency_hz, r.peak_amplitude_rpm, *_scatter(track, order))
    return peak, _needed_rpm(rpm, track.amplitude_rpm, r)


def _scatter(track, order: float) -> tuple[float, float]:
    """The resonance fit's own scatter on this cut (jackknife, calib.measurement)."""
    import numpy as np
    from torsion.ingest.tracking.resonance import find_resonance

    from .measurement import jackknife_resonance

    time_s = None if track.time_s is None else np.asarray(track.time_s, dtype=float)
    rpm = np.asarray(track.rpm, dtype=float)
    amp = np.asarray(track.amplitude_rpm, dtype=float)

    def estimate(keep):
        r = find_resonance(
            rpm[keep],
            amp[keep],
            order,
            track.amplitude,
            time_s=None if time_s is None else time_s[keep],
            settle_s=track.resonance.settle_s,
            require_rise_fall=False,
        )
        return r.critical_rpm, r.peak_amplitude_rpm

    return jackknife_resonance(track, estimate)


def targets_from_campaign(
    folder: str | Path,
    params,
    order=DEFAULT_ORDER,
    method: str = "map",
    mapper=map,
    progress=None,
    tracked: str | Path | None = None,
    only=None,
) -> TargetSet:
    """Targets from the tracked runs of a campaign folder, grouped per gear, load, throttle.

    Every run is tracked with the workbench's tracking (``method`` map or vkf, 5 rpm
    increments); the clutch mode is the order's resonance at the gearbox input (``order``: one
    engine order or several, e.g. ``(1.5, 3)``: targets from each). Runs without
    gear, load or throttle are skipped with a warning. ``mapper`` maps the tracking over runs
    (an executor's map for parallel tracking). ``tracked``: a folder of saved tracking results
    (``<run>.json``, e.g. ``torsion run``'s ``tracking/``), reused for every run tracked there
    with the campaign's settings (track once). ``only``: a predicate on run names; other runs
    are neither tracked nor used.
    """
    import numpy as np
    from torsion.model.errors import ParameterError
    from torsion.model.params import load_mass_kg

    from .measurement import combine as add_sigma
    from .measurement import model_floor

    folder = Path(folder)
    runs_csv, runs_dir = _campaign_paths(folder)
    rows = read_runs_table(folder)
    warnings: list[str] = []
    usable = []
    for line, row in enumerate(rows, start=2):
        where = f"{runs_csv}, line {line} (run {row.get('run')!r})"
        try:
            gear = int(float(row["gear"]))
        except (TypeError, ValueError):
            warnings.append(f"{where}: no gear; run skipped")
            continue
        if not 1 <= gear <= params.gear_count:
            warnings.append(f"{where}: gear {gear} out of range; run skipped")
            continue
        load = (row.get("load") or "").strip()
        if not load:
            warnings.append(f"{where}: no load; run skipped")
            continue
        try:
            load_kg = load_mass_kg(params, load)
        except ParameterError as exc:
            warnings.append(f"{where}: {exc}; run skipped")
            continue
        try:
            throttle = run_throttle(row, where)
        except TargetError as exc:
            warnings.append(f"{exc}; run skipped")
            continue
        if only is not None and not only(str(row.get("run"))):
            continue
        csv_path = runs_dir / f"{row['run']}.csv"
        if not csv_path.is_file():
            warnings.append(f"{where}: {csv_path} does not exist; run skipped")
            continue
        usable.append((row, gear, load, load_kg, throttle, str(csv_path)))
    if not usable:
        raise TargetError(f"{runs_csv}: no run with gear, load and throttle to calibrate against")
    orders = as_orders(order)
    settings = campaign_tracking(orders, method)

    def saved(row):
        return str(Path(tracked) / f"{row['run']}.json") if tracked is not None else None

    jobs = [
        (u[5], orders, method, settings, dict(u[0]), saved(u[0]))
        if (u[0].get("kind") or "run_up") != "tip_in"
        else (u[5], None, None, None, dict(u[0]), None)
        for u in usable
    ]
    tracked = list(mapper(_track_job, jobs))
    groups: dict[str, list] = {}
    tip_groups: dict[str, list] = {}
    for (row, gear, load, load_kg, throttle, _), result in zip(usable, tracked, strict=True):
        if "error" in result:
            warnings.append(f"run {row['run']}: not tracked, no target: {result['error']}")
            continue
        name = case_name(gear, load, load_kg, throttle)
        if (row.get("kind") or "run_up") == "tip_in":
            name = f"{name}_tipin"
            tip_groups.setdefault(name, []).append((row, gear, load, load_kg, throttle, result))
            warnings += [f"run {row['run']}: {w}" for w in result["warnings"]]
            if progress:
                progress(f"shuffle of tip-in {row['run']} -> case {name}")
            continue
        groups.setdefault(name, []).append((row, gear, load, load_kg, throttle, result))
        warnings += [f"run {row['run']}: {w}" for w in result["warnings"]]
        if progress:
            progress(f"tracked run {row['run']} -> case {name}")
    cases, observations = [], []
    for name, members in groups.items():
        _, gear, load, load_kg, throttle, _ = members[0]
        results = [m[5] for m in members]
        runs = tuple(m[0]["run"] for m in members)
        starts = [float(m[0].get("start_rpm") or "nan") for m in members]
        ends = [float(m[0].get("end_rpm") or "nan") for m in members]
        start = float(np.nanmedian(starts)) if np.isfinite(starts).any() else 650.0
        end = float(np.nanmedian(ends)) if np.isfinite(ends).any() else 0.0
        onset = _onset_of([m[0] for m in members])
        needed = [r.get("needed_rpm", 0.0) for r in results]
        fit_end = max(needed) if needed and all(v > 0 for v in needed) else 0.0
        source = f"runs {', '.join(runs)}"

        def combine(values, resolution):
            values = [v for v in values if v is not None and math.isfinite(v)]
            if not values:
                return None
            spread = (
                float(np.std(values, ddof=1)) / math.sqrt(len(values)) if len(values) > 1 else 0
            )
            return float(np.mean(values)), math.hypot(resolution, spread)

        for o in orders:
            observations += _order_observations(name, o, results, source, combine, warnings)
        rms = combine([r["clutch_relative_rms_rpm"] for r in results], 0.0)
        if rms:
            sigma, parts = add_sigma(
                {
                    "resolution": amplitude_sigma(rms[0]),
                    "repeats": rms[1],
                    "model floor": model_floor("clutch_rms", "", rms[0]),
                }
            )
            observations.append(
                Observation(name, "clutch_rms", rms[0], sigma, "", source=source, sigma_parts=parts)
            )
        cases.append(
            Case(
                name,
                gear,
                load,
                load_kg,
                throttle,
                start_rpm=start,
                end_rpm=end,
                runs=runs,
                rate_hz=float(np.median([r["rate_hz"] for r in results])),
                duration_s=float(np.median([r["duration_s"] for r in results])),
                # the measurement's settings with the frames it resolved: a prediction is
                # tracked with the same frames, not ones re-derived from its own sweep rate
                tracking=settings.with_(**results[0].get("resolved", {})),
                teeth=results[0].get("teeth", ()),
                fit_end_rpm=fit_end,
                **onset,
            )
        )
    for name, members in tip_groups.items():
        _, gear, load, load_kg, throttle, _ = members[0]
        results = [m[5] for m in members]
        runs = tuple(m[0]["run"] for m in members)
        source = f"tip-ins {', '.join(runs)}"
        good = [r["shuffle"] for r in results if r["shuffle"] is not None]
        if not good:
            warnings.append(f"case {name}: no trustworthy shuffle estimate; no shuffle target")
            continue
        freq = [e.frequency_hz for e in good]
        zeta = [e.damping_ratio for e in good]
        spread_f = float(np.std(freq, ddof=1)) / math.sqrt(len(freq)) if len(freq) > 1 else 0.0
        spread_z = float(np.std(zeta, ddof=1)) / math.sqrt(len(zeta)) if len(zeta) > 1 else 0.0
        for quantity, values, own, spread in (
            ("frequency", freq, [e.sigma_hz for e in good], spread_f),
            ("damping", zeta, [e.sigma_zeta for e in good], spread_z),
        ):
            mean = float(np.mean(values))
            sigma, parts = add_sigma(
                {
                    "estimator": float(np.mean(own)) / math.sqrt(len(good)),
                    "repeats": spread,
                    "model floor": model_floor(quantity, "shuffle", mean),
                }
            )
            observations.append(
                Observation(
                    name, quantity, mean, sigma, "shuffle", source=source, sigma_parts=parts
                )
            )
        rows = [m[0] for m in members]
        onset = _onset_of(rows)
        # the creep speed: the mean before the pedal rise (the run's first sample carries the
        # engine-order fluctuation), else the first sample
        start = onset.get("onset_rpm") or float(
            np.median([float(r.get("start_rpm") or 0.0) for r in rows])
        )
        ramp = onset.get("ramp_s") or float(
            np.median([float(r.get("ramp_s") or 0.0) for r in rows])
        )
        cases.append(
            Case(
                name,
                gear,
                load,
                load_kg,
                throttle,
                rpm=start,
                start_rpm=start,
                end_rpm=0.0,
                runs=runs,
                kind="tip_in",
                rate_hz=float(np.median([r["rate_hz"] for r in results])),
                duration_s=float(np.median([r["duration_s"] for r in results])),
                ramp_s=ramp,
                tracking=None,
                teeth=results[0].get("teeth", ()),
            )
        )
    failed = [w for w in warnings if ": not tracked, no target: " in w]
    if not cases and failed:
        raise TargetError(
            f"{runs_csv}: no run could be tracked for order "
            f"{', '.join(f'{o:g}' for o in orders)} targets: "
            + "; ".join(failed[:5])
            + (f"; … {len(failed) - 5} more" if len(failed) > 5 else "")
            + ". Order tracking needs speeds sampled well above the order's frequency: pickup or "
            "encoder channels (a CAN engine speed at 100 Hz carries order 3 only below 900 rpm)"
        )
    return TargetSet(cases, observations, str(folder), warnings)


def _order_observations(name, order, results, source, combine, warnings) -> list:
    """One case's observations of one engine order: the clutch mode's frequency (its critical
    speed as a derived target: one measurement) from the gearbox-input resonance, the peak
    amplitude per place; each sigma from the measurement plus the model floor
    (:mod:`calib.measurement`)."""
    observations = []
    tracked = [r["by_order"][order] for r in results]
    step = results[0].get("rpm_step", TRACKING_RPM_STEP) if results else TRACKING_RPM_STEP
    gbi = [t["peaks"].get("gearbox_input") for t in tracked]
    gbi = [p for p in gbi if p is not None]
    if not gbi:
        present = any("gearbox_input" in r.get("channels", ()) for r in results)
        if present:
            warnings.append(
                f"case {name}: the gearbox_input order {order:g} maximum is not a resonance "
                "inside the run (at its edge, or no -3 dB point on both sides); no order "
                f"{order:g} clutch-mode target"
            )
        else:
            warnings.append(f"case {name}: no gearbox_input channel; no clutch-mode target")
    else:
        for quantity, k in (("frequency", 1), ("critical_speed", 0)):
            mean = combine([p[k] for p in gbi], 0.0)
            if not mean:
                continue
            sigma, parts = _measured_sigma(quantity, "clutch", mean, gbi, order, step)
            observations.append(
                Observation(
                    name,
                    quantity,
                    mean[0],
                    sigma,
                    "clutch",
                    order=order,
                    source=source,
                    derived=quantity == "critical_speed",
                    sigma_parts=parts,
                )
            )
    for place in PLACES:
        found = [t["peaks"][place] for t in tracked if place in t["peaks"]]
        mean = combine([p[2] for p in found], 0.0)
        if mean:
            sigma, parts = _measured_sigma("amplitude", "clutch", mean, found, order, step)
            observations.append(
                Observation(
                    name,
                    "amplitude",
                    mean[0],
                    sigma,
                    "clutch",
                    place,
                    order,
                    source,
                    sigma_parts=parts,
                )
            )
    return observations


def _measured_sigma(quantity, mode, mean, peaks, order, step) -> tuple[float, tuple]:
    """sigma and its parts of a resonance target: tracking resolution, the fit's jackknife
    scatter (the runs' mean over sqrt(n)), the repeats' scatter, the model floor."""
    from .measurement import combine as add
    from .measurement import model_floor, resonance_sigmas

    n = len(peaks)
    estimator = []
    for p in peaks:
        parts = resonance_sigmas(p[1], p[2], order, step, (p[3], p[4]) if len(p) > 4 else (0, 0))
        estimator.append(parts[quantity]["estimator"])
        resolution = parts[quantity]["resolution"]
    finite = [e for e in estimator if math.isfinite(e)]
    est = (sum(finite) / len(finite)) / math.sqrt(n) if finite else math.nan
    return add(
        {
            "resolution": resolution / math.sqrt(n),
            "estimator": est,
            "repeats": mean[1],
            "model floor": model_floor(quantity, mode, mean[0]),
        }
    )


def _onset_of(rows: list[dict]) -> dict:
    """Case fields of the pedal rise leading into a case's run-ups (``ingest.runs``): median
    onset speed, ramp and lead from the onset to the run's start; none if a run lacks them."""
    import numpy as np

    values = []
    for row in rows:
        try:
            onset, start = float(row.get("onset_s") or "nan"), float(row.get("start_s") or "nan")
            rpm, ramp = float(row.get("onset_rpm") or "nan"), float(row.get("ramp_s") or "nan")
        except ValueError:
            return {}
        # a tip-in run starts at the grid step before its onset: up to 0.1 s is the same event
        if not all(math.isfinite(v) for v in (onset, start, rpm, ramp)) or start < onset - 0.1:
            return {}
        values.append((rpm, ramp, max(start - onset, 0.0)))
    if not values:
        return {}
    rpm, ramp, lead = (float(np.median(v)) for v in zip(*values, strict=True))
    return {"onset_rpm": rpm, "ramp_s": ramp, "onset_lead_s": lead}


def _track_job(job):
    from torsion.ingest.tracking.errors import TrackingError

    path, order, method, settings, row, saved = job
    try:
        if order is None:
            return tip_in_targets(path, row)
        return track_run_targets(path, order, method, settings, saved)
    except TrackingError as exc:  # this run cannot be tracked: the others still can
        return {"error": str(exc)}
