"""What the model says for each target, at three fidelities.

- ``modal``: natural frequencies of the linear model linearized at the case's operating point
  (engine speed ``case.rpm``, mean torque = throttle × full load). The clutch mode is the mode
  with the largest share of its strain energy in the clutch damper, the shuffle the lowest
  flexible mode (:mod:`model.modal`: by energy, never by index). A critical speed is the
  order's crossing with the clutch mode, ``60 f / order``. Amplitudes cannot be predicted.
- ``response``: the steady-state order response (:func:`model.response.order_response`): the
  frequency, critical speed and peak amplitude of the order's resonance at each place, as the
  tracking reads them from a measured run-up. The shuffle frequency stays modal (no engine
  order reaches 3 Hz in the speed range).
- ``nonlinear``: like for like. Each case is simulated under its measured run's conditions
  (gear, load, throttle; a run-up repeats the measured pedal rise — steady at the speed before
  it, the measured ramp — and is cut the measured lead after its onset, up to the measured end
  speed or where the measured peaks' resonance fits end (``Case.fit_end_rpm``), whichever comes
  first, so that the charge and hence the excitation grow along the run as they did; without a
  pedal history, a run-up from below the measured start speed cut at the measured start and end
  speeds; a tip-in with the measured creep speed, pedal ramp and hold), brought to the
  measured run's sample rate by anti-alias decimation (:func:`scipy.signal.resample_poly` from a
  simulation rate of at least four times it), and tracked with exactly the
  :class:`~torsion.ingest.tracking.settings.TrackingSettings` that tracked the measurement
  (stored in the :class:`~calib.targets.Case`, with the frames the measurement resolved), and
  every peak estimated by the same resonance-curve fit, also where the predicted cut falls just
  short of the 3 dB rule that the measured one passed; a tip-in goes through the same shuffle
  estimator (:func:`torsion.ingest.shuffle.shuffle_estimate`) as the measured one.
- ``corrected`` (the default of ``torsion calibrate``): the linear model (modal frequencies and
  damping, order-response amplitudes) plus a per-target correction, the difference between the
  like-for-like nonlinear prediction and the linear one at the last outer iterate
  (:mod:`calib.campaign` iterates: fit the corrected surrogate, re-simulate, update, until the
  parameters stop moving). Fast like the linear model, unbiased like the nonlinear one.

A prediction that cannot be made (no such mode, a diverged simulation) is ``nan``; the objective
turns it into a large residual.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .targets import Case, Observation

FIDELITIES = ("modal", "response", "nonlinear", "corrected")
RESPONSE_RPM_STEP = 5.0  # rpm lattice of the order response (the tracking's increment)
RESPONSE_WINDOW = (0.75, 1.15)  # around the modal crossing; widened when the peak is at an edge
ENGINE_RPM_RANGE = (500.0, 2400.0)
SIMULATION_RATE_HZ = 1024.0  # output rate of simulated runs (order 3 at 2000 rpm is 100 Hz)
MAX_SIMULATED_RPM = 2000.0

SUPPORTED = {
    "modal": {"frequency", "critical_speed", "damping"},
    "response": {"frequency", "critical_speed", "amplitude", "damping"},
    "nonlinear": {"frequency", "critical_speed", "amplitude", "clutch_rms", "damping"},
    "corrected": {"frequency", "critical_speed", "amplitude", "damping"},
}
MIN_SIMULATION_FACTOR = 4.0  # simulate at >= 4x the measured rate, then decimate (anti-alias)
RUN_UP_LEAD_RPM = 40.0  # without a pedal history: the run-up starts this far below the start
PRE_ROLL_S = 0.5  # with one: steady at the onset speed this long before the pedal rise
TIP_IN_AT_S = 0.5  # the simulated tip-in starts here (steady creep before)


# Amplitudes the corrected surrogate uses: the crankshaft-speed shafts. Behind the gearbox the
# engine orders are not whole orders of the slow pickup wheels, whose pitch-error compensation
# in ingest (not simulated) changes them: a like-for-like prediction there needs the sensor chain.
CORRECTED_AMPLITUDE_PLACES = ("flywheel", "gearbox_input")


def supports(fidelity: str, obs: Observation) -> bool:
    if (
        fidelity == "corrected"
        and obs.quantity == "amplitude"
        and (obs.location or "gearbox_input") not in CORRECTED_AMPLITUDE_PLACES
    ):
        return False
    return obs.quantity in SUPPORTED[fidelity]


@dataclass
class CaseModel:
    """How to predict one case's observations (picklable: sent to worker processes)."""

    case: Case
    observations: list[Observation]
    fidelity: str
    tracking: str = "map"
    end_rpm: float = 0.0  # nonlinear: end of the simulated run-up (set by ``prepare``)
    orders: tuple[float, ...] = field(default=(3.0,))
    corrections: np.ndarray | None = None  # corrected: nonlinear − linear, per observation
    # one-sd effects of the unfreed (nuisance) parameters on each observation (observations ×
    # nuisance parameters, the same columns in every case; calib.nuisance), or None
    noise: np.ndarray | None = None

    def prepare(self, params) -> None:
        """Fix the simulated run-up's end: the measured run's end (like for like), or where the
        measured peaks' resonance fits end (``Case.fit_end_rpm``) when no RMS over the run is a
        target; without a measured end, 40 % past the modal crossing."""
        self.orders = tuple(sorted({o.order for o in self.observations})) or (3.0,)
        if self.fidelity not in ("nonlinear", "corrected"):
            return
        if self.case.end_rpm > self.case.start_rpm or self.case.kind == "tip_in":
            self.end_rpm = float(self.case.end_rpm)  # like for like: the measured run's end
            if 0 < self.case.fit_end_rpm < self.end_rpm and not any(
                o.quantity == "clutch_rms" for o in self.observations
            ):
                # its peaks need the run only up to where their resonance fits end (beyond,
                # the cut takes no part in them): the rest is not simulated
                self.end_rpm = float(self.case.fit_end_rpm)
            return
        if any(o.quantity == "clutch_rms" for o in self.observations):
            self.end_rpm = self.case.end_rpm or MAX_SIMULATED_RPM
            return
        crossing = max(60.0 * modal_frequencies(params, self.case)[0] / o for o in self.orders)
        targets = [o.value for o in self.observations if o.quantity == "critical_speed"]
        top = max([crossing, *targets]) if math.isfinite(crossing) else MAX_SIMULATED_RPM
        end = min(MAX_SIMULATED_RPM, max(1.4 * top, top + 250.0, self.case.start_rpm + 400.0))
        if self.case.end_rpm > self.case.start_rpm:
            end = min(end, self.case.end_rpm)  # never beyond the measured run
        self.end_rpm = float(end)


_NETWORKS: dict = {}
_EXCITATION: dict = {}


def powertrain(params):
    """A :class:`model.powertrain.Powertrain` with the network description parsed once."""
    from torsion.model.network import Network
    from torsion.model.powertrain import Powertrain

    ref = (params.meta.get("network"), params.origin)
    net = _NETWORKS.get(ref)
    if net is None:
        net = _NETWORKS[ref] = Network.for_parameters(params)
    return Powertrain(params, network=net)


def case_parameters(params, case: Case):
    load = case.load if case.load.lower() in ("empty", "full") else case.load_kg
    return params.with_load(load)


PAIRING_SHARE = 0.1  # damper share of a mode that can be paired with a clutch-mode target


def clutch_frequency(result, target_hz: float | None = None) -> float:
    """The clutch-mode frequency [Hz] of a :class:`model.modal.ModalResult`, by energy.

    The clutch mode is the flexible mode with the largest share of its strain energy in the
    clutch damper. In the top gears that share spreads over two modes (in 16th gear about 65 %
    in one, 24 % in a wheel mode; 18 % in 15th gear): a measured clutch-mode frequency
    ``target_hz`` is then paired with the nearest mode that holds at least ``PAIRING_SHARE`` of
    its energy in the damper (or is labelled clutch by the model), so a target is never
    compared with a mode of another kind because the energy ranking of two mixed modes
    swapped.
    """
    flexible = [i for i in range(len(result.frequencies_hz)) if not result.rigid[i]]
    if not flexible:
        return math.nan
    shares = {i: result.damper_share(i) for i in flexible}
    if not any(math.isfinite(v) for v in shares.values()):
        return math.nan
    best = max(flexible, key=lambda i: shares[i])
    if target_hz is None or not math.isfinite(target_hz):
        return float(result.frequencies_hz[best])
    candidates = [
        i for i in flexible if shares[i] >= PAIRING_SHARE or result.kinds[i] == "clutch"
    ] or [best]
    pick = min(candidates, key=lambda i: abs(result.frequencies_hz[i] - target_hz))
    return float(result.frequencies_hz[pick])


def modal_result(params, case: Case, train=None):
    """The linear model's modes for ``case`` (``params`` carry the load; ``train``: their
    :func:`powertrain`, when the caller has built it)."""
    from torsion.model.linear import RPM

    train = train if train is not None else powertrain(params)
    return train.modes(case.gear, train.operating_point(case.rpm * RPM, case.throttle))


def modal_frequencies(params, case: Case) -> tuple[float, float]:
    """(clutch-mode, shuffle) natural frequencies [Hz] of ``case``; ``params`` carry the load.
    The clutch mode by the largest damper share, the shuffle the lowest flexible mode."""
    result = modal_result(params, case)
    return clutch_frequency(result), result.frequency_of("shuffle")


# engine keys the order torques do not depend on: the crank's own inertias and stiffnesses (the
# driveline's part), the creep speed and the charge lag (operating point, nonlinear only)
NOT_EXCITATION = frozenset(
    {
        "engine.front_inertia",
        "engine.rear_inertia",
        "engine.crank_stiffness_front",
        "engine.crank_stiffness_rear",
        "engine.creep_speed",
        "engine.charge_time_constant",
    }
)


def _cached_excitation(train, params, throttle: float):
    """The engine's order torques, memoized per engine parameter set, throttle, speed and order:
    the engine cycle costs ~3 ms per speed and does not change with driveline parameters."""
    from torsion.model.response import engine_excitation

    engine_values = tuple(
        (k, tuple(np.atleast_1d(params.value(k)).tolist()))
        for k in params.keys()
        if k.startswith("engine.") and k not in NOT_EXCITATION
    )
    key = (hash(engine_values), throttle)
    memo = _EXCITATION.get(key)
    if memo is None:
        if len(_EXCITATION) > 64:
            _EXCITATION.clear()
        memo = _EXCITATION[key] = {}
    compute = engine_excitation(train, throttle)

    def excite(speed: float, order: float):
        k = (round(speed, 9), order)
        value = memo.get(k)
        if value is None:
            value = memo[k] = compute(speed, order)
        return value

    return excite


def response_peaks(params, case: Case, orders, modes=None) -> tuple[dict, float, float]:
    """Order-response resonances {(order, place): (critical rpm, frequency Hz, peak rpm)} on a
    5 rpm lattice around the modal crossing, and the modal (clutch, shuffle) frequencies.
    ``modes``: :func:`modal_result` of the same ``params`` and ``case`` when the caller has it
    (a surrogate evaluation needs both; the modal solve is a third of its time)."""
    from torsion.model.response import order_response

    train = powertrain(params)
    if modes is None:
        modes = modal_result(params, case, train)
    f_clutch, f_shuffle = clutch_frequency(modes), modes.frequency_of("shuffle")
    if not math.isfinite(f_clutch):
        return {}, f_clutch, f_shuffle
    excite = _cached_excitation(train, params, case.throttle)
    out = {}
    for order in orders:
        crossing = 60.0 * f_clutch / order
        lo, hi = RESPONSE_WINDOW[0] * crossing, RESPONSE_WINDOW[1] * crossing
        for _ in range(4):
            lo = max(ENGINE_RPM_RANGE[0], math.floor(lo / RESPONSE_RPM_STEP) * RESPONSE_RPM_STEP)
            hi = min(ENGINE_RPM_RANGE[1], math.ceil(hi / RESPONSE_RPM_STEP) * RESPONSE_RPM_STEP)
            grid = np.arange(lo, hi + 1e-9, RESPONSE_RPM_STEP)
            result = order_response(train, case.gear, (order,), grid, case.throttle, excite)
            amp = result.amplitude(order, "gearbox_input")
            i = int(np.argmax(amp))
            if 0 < i < len(grid) - 1 or (i == 0 and lo <= ENGINE_RPM_RANGE[0]):
                break
            if i == len(grid) - 1 and hi >= ENGINE_RPM_RANGE[1]:
                break
            span = hi - lo
            lo, hi = (lo - 0.5 * span, hi) if i == 0 else (lo, hi + 0.5 * span)
        for p in result.peaks:
            out[(order, p["place"])] = (
                p["critical_rpm"],
                p["frequency_hz"],
                p["peak_amplitude_rpm"],
            )
    return out, f_clutch, f_shuffle


def tracking_settings(case: Case, orders, tracking: str = "map"):
    """The settings that tracked the case's measured runs (stored with the case), or the
    campaign default (``orders``, ``tracking`` method, 5 rpm) for typed targets."""
    from torsion.ingest.tracking.settings import TrackingSettings

    if case.tracking is not None:
        return case.tracking
    return TrackingSettings(orders=tuple(orders), method=tracking, rpm_step=5.0)


def decimate_to(time_s, speeds: dict, rate_hz: float) -> tuple[np.ndarray, dict]:
    """``speeds`` (uniform, at the rate of ``time_s``) at ``rate_hz`` by polyphase resampling
    with its anti-alias FIR (:func:`scipy.signal.resample_poly`), never by plain subsampling."""
    from fractions import Fraction

    from scipy.signal import resample_poly

    time_s = np.asarray(time_s, dtype=float)
    rate = (len(time_s) - 1) / (time_s[-1] - time_s[0])
    ratio = Fraction(rate_hz / rate).limit_denominator(4000)
    if ratio == 1:
        return time_s, {k: np.asarray(v, float) for k, v in speeds.items()}
    up, down = ratio.numerator, ratio.denominator
    out = {
        k: resample_poly(np.asarray(v, float), up, down, padtype="line") for k, v in speeds.items()
    }
    n = len(next(iter(out.values())))
    return time_s[0] + np.arange(n) * down / (up * rate), out


def pickup_speed(time_s, speed_rpm, teeth: int) -> np.ndarray:
    """What a pulse sensor of ``teeth`` teeth reads from ``speed_rpm(t)``: the edge times of an
    ideal wheel turned to a speed by ingest's own pulse-to-speed (:func:`ingest.speed.
    edges_to_speed`, without pitch compensation: the simulated wheel has no pitch error), so a
    prediction carries exactly the tooth averaging and interpolation the measurement carries."""
    from torsion.ingest.speed import edges_to_speed

    t = np.asarray(time_s, dtype=float)
    w = np.asarray(speed_rpm, dtype=float) / 60.0  # rev/s
    angle = np.concatenate(([0.0], np.cumsum(0.5 * (w[1:] + w[:-1]) * np.diff(t))))  # rev
    if not np.all(np.diff(angle) > 0):
        return np.asarray(speed_rpm, dtype=float)
    pitch = 1.0 / teeth
    edges = np.arange(0.0, angle[-1], pitch)
    times = t[0] + np.interp(edges, angle, t - t[0])
    if len(times) < 16:
        return np.asarray(speed_rpm, dtype=float)
    rate = (len(t) - 1) / (t[-1] - t[0])
    try:
        read = edges_to_speed(times, teeth, out_rate_hz=rate, compensate=False)
    except ValueError:
        return np.asarray(speed_rpm, dtype=float)
    good = np.isfinite(read.speed_rpm)
    if good.sum() < 2:
        return np.asarray(speed_rpm, dtype=float)
    return np.interp(t, read.time_s[good], read.speed_rpm[good])


def _simulate(params, case: Case, scenario):
    """Simulate ``scenario``; the output at the case's measured rate (anti-aliased), each place
    read through its pickup (the case's ``teeth``) like the measurement."""
    from torsion.model.nonlinear import Simulator

    sim = Simulator(params, case.gear)
    rate = case.rate_hz or SIMULATION_RATE_HZ
    step_rate = 1.0 / sim.step_s
    keep = max(1, int(step_rate // (MIN_SIMULATION_FACTOR * rate)))
    result = sim.run(scenario, rate_hz=step_rate / keep)
    speeds = result.place_speeds()
    teeth = dict(case.teeth or ())
    speeds = {
        k: pickup_speed(result.time_s, v, teeth[k]) if teeth.get(k) else v
        for k, v in speeds.items()
    }
    t, speeds = decimate_to(result.time_s, speeds, rate)
    return result, t, speeds


def simulate_tip_in(params, case: Case) -> dict:
    """A tip-in like the measured one: creep at the measured speed, the pedal ramp and hold of
    the measurement; the shuffle by the same estimator."""
    from torsion.ingest.shuffle import shuffle_estimate
    from torsion.model.nonlinear import Scenario

    hold = max(case.duration_s, 1.0)
    ramp = max(case.ramp_s, 0.02)
    scenario = Scenario(
        kind="tip_in_out",
        throttle=case.throttle,
        start_rpm=case.start_rpm,
        end_time_s=TIP_IN_AT_S + hold + 0.05,
        ramp_s=ramp,
        tip_in_s=TIP_IN_AT_S,
        tip_out_s=TIP_IN_AT_S + hold,
    )
    _, t, speeds = _simulate(params, case, scenario)
    warnings: list[str] = []
    est = shuffle_estimate(
        t, speeds, TIP_IN_AT_S + ramp, TIP_IN_AT_S + hold, warnings=warnings, where=case.name
    )
    return {"shuffle": est, "warnings": warnings}


TYPED_DELAY_S = 0.2  # a typed target's run-up: steady creep this long before the pedal
TYPED_RAMP_S = 1.5  # … and this pedal ramp (``ramp_s`` in the targets TOML), as torsion simulate


def run_up_scenario(case: Case, end_rpm: float):
    """The run-up a nonlinear prediction of ``case`` simulates, and whether it repeats the
    measured pedal history (module doc)."""
    from torsion.model.nonlinear import Scenario

    measured_end = case.end_rpm > case.start_rpm
    top = end_rpm if end_rpm > case.start_rpm else MAX_SIMULATED_RPM
    repeat_pedal = (
        case.onset_rpm > 0
        and case.onset_lead_s > 0
        and case.ramp_s > 0
        and case.onset_rpm + 50.0 < top  # a run-up from there to the end must be possible
    )
    if repeat_pedal:
        # what the driver did: steady at the speed before the pedal rise, the measured ramp;
        # the run starts the measured lead after the rise's onset (the charge, hence the
        # excitation along the run, then grows as it did in the measurement)
        return Scenario(
            kind="run_up",
            throttle=case.throttle,
            start_rpm=case.onset_rpm,
            end_rpm=top + (5.0 if measured_end else 0.0),
            end_time_s=PRE_ROLL_S + case.onset_lead_s + max(30.0, 3.0 * case.duration_s + 5.0),
            ramp_s=case.ramp_s,
            delay_s=PRE_ROLL_S,
        ), True
    return Scenario(
        kind="run_up",
        throttle=case.throttle,
        start_rpm=max(300.0, case.start_rpm - RUN_UP_LEAD_RPM),
        end_rpm=top + (5.0 if measured_end else 0.0),
        end_time_s=max(30.0, 3.0 * case.duration_s + 5.0),
        ramp_s=case.ramp_s if case.ramp_s > 0 else TYPED_RAMP_S,
        delay_s=TYPED_DELAY_S,
    ), False


def case_conditions(model: CaseModel) -> dict:
    """What the case's after-fit values refer to: the simulated run-up (or tip-in) of a
    nonlinear prediction, or the linearisation of a modal one, with the ``torsion simulate`` /
    ``torsion modes`` command that repeats it."""
    case = model.case
    load = case.load if case.load.lower() in ("empty", "full") else f"{case.load_kg:.0f}"
    common = f"--gear {case.gear} --load {load} --throttle {case.throttle:g}"
    if model.fidelity in ("modal",) or (model.fidelity == "response" and case.kind != "tip_in"):
        what = "modal frequencies" if model.fidelity == "modal" else "steady order response"
        return {
            "kind": "linear",
            "text": f"{what} linearised at {case.rpm:.0f} rpm, mean torque {case.throttle:g} x "
            "full load",
            "repeat": f"torsion modes {common} --rpm {case.rpm:.0f}",
        }
    if case.kind == "tip_in":
        return {
            "kind": "tip_in",
            "text": f"tip-in from {case.start_rpm:.0f} rpm, pedal ramp {case.ramp_s:.4g} s",
            "repeat": f"torsion simulate {common} --scenario tip_in_out "
            f"--start-rpm {case.start_rpm:.0f} --ramp {case.ramp_s:.4g}",
        }
    scenario, measured = run_up_scenario(case, model.end_rpm)
    pedal = "the measured pedal history" if measured else "a typed target's default pedal"
    return {
        "kind": "run_up",
        "start_rpm": scenario.start_rpm,
        "end_rpm": scenario.end_rpm,
        "ramp_s": scenario.ramp_s,
        "delay_s": scenario.delay_s,
        "text": f"run-up from {scenario.start_rpm:.0f} rpm ({pedal}: steady "
        f"{scenario.delay_s:.4g} s, ramp {scenario.ramp_s:.4g} s), tracked from "
        f"{case.start_rpm:.0f} rpm to {scenario.end_rpm:.0f} rpm",
        "repeat": f"torsion simulate {common} --start-rpm {scenario.start_rpm:.0f} "
        f"--end-rpm {scenario.end_rpm:.0f} --ramp {scenario.ramp_s:.4g} "
        f"--delay {scenario.delay_s:.4g}",
    }


def simulate_case(params, case: Case, end_rpm: float, orders, tracking: str = "map") -> dict:
    """A nonlinear run-up of ``case`` like its measured run (module doc): peaks per place, RMS."""
    from torsion.ingest.tracking import track_speeds

    from .targets import fitted_resonance

    settings = tracking_settings(case, orders, tracking)
    measured_end = case.end_rpm > case.start_rpm
    scenario, repeat_pedal = run_up_scenario(case, end_rpm)
    run, t, speeds = _simulate(params, case, scenario)
    # cut like the measurement: from the measured start (the lead after the pedal onset, or the
    # measured start speed) to the measured end speed
    reference = speeds["flywheel"]
    from scipy.ndimage import uniform_filter1d

    rate = (len(t) - 1) / (t[-1] - t[0])
    smooth = uniform_filter1d(reference, max(1, round(0.05 * rate)))
    if repeat_pedal:
        i0 = min(int(np.searchsorted(t, t[0] + PRE_ROLL_S + case.onset_lead_s)), len(t) - 2)
    else:
        above = np.flatnonzero(smooth >= case.start_rpm)
        i0 = int(above[0]) if len(above) else 0
    i1 = len(t) - 1
    if measured_end:
        past = np.flatnonzero(smooth[i0:] >= case.end_rpm)
        if len(past):
            i1 = i0 + int(past[0])
    cut = slice(i0, i1 + 1)
    kwargs = settings.kwargs()
    reference_name = kwargs.pop("reference", None) or "flywheel"
    tracked = track_speeds(
        t[cut], {k: v[cut] for k, v in speeds.items()}, reference=reference_name, **kwargs
    )
    peaks = {}
    for place in speeds:
        for order in orders:
            try:
                track = tracked.order(place, order)
            except Exception:
                continue
            # estimated like the measured resonance it is compared with: the tracker's own
            # estimate, or, where this cut falls short of the 3 dB rule that the measured one
            # passed, the same resonance fit on its cut (near the rule's edge it stays smooth)
            r = track.resonance
            if not r.is_resonance:
                r = fitted_resonance(track, order)
            if math.isfinite(r.critical_rpm):
                peaks[(order, place)] = (r.critical_rpm, r.frequency_hz, r.peak_amplitude_rpm)
    duration = float(t[i1] - t[i0])
    return {
        "peaks": peaks,
        "clutch_relative_rms_rpm": tracked.clutch_relative_rms_rpm,
        "sweep_rpm_s": (smooth[i1] - smooth[i0]) / duration if duration > 0 else math.nan,
        "simulation": run,  # the model.nonlinear.SimulationResult (damper twist, clutch state)
    }


def linear_predictions(params, model: CaseModel) -> np.ndarray:
    """The linear model's values for ``model.observations`` (``params`` carry the load):
    modal frequencies and shuffle damping ratio, order-response peak amplitudes."""
    case, obs = model.case, model.observations
    out = np.full(len(obs), np.nan)
    result = modal_result(params, case)
    shuffle_i = result.index_of("shuffle")
    peaks = {}
    if any(o.quantity == "amplitude" for o in obs):
        peaks = response_peaks(params, case, model.orders, modes=result)[0]
    for i, o in enumerate(obs):
        if o.quantity == "frequency":
            if o.mode == "shuffle":
                out[i] = result.frequency_of("shuffle")
            else:
                out[i] = clutch_frequency(result, o.value)
        elif o.quantity == "damping":
            out[i] = float(result.damping_ratios[shuffle_i]) if shuffle_i is not None else math.nan
        elif o.quantity == "critical_speed":
            out[i] = 60.0 * clutch_frequency(result, o.value * o.order / 60.0) / o.order
        elif o.quantity == "amplitude":
            place = o.location or "gearbox_input"
            out[i] = peaks.get((o.order, place), (math.nan,) * 3)[2]
    return out


def nonlinear_predictions(params, model: CaseModel) -> np.ndarray:
    """Like-for-like nonlinear values for ``model.observations`` (``params`` carry the load)."""
    from torsion.model.errors import ParameterError
    from torsion.model.nonlinear import SimulationError

    obs = model.observations
    out = np.full(len(obs), np.nan)
    try:
        if model.case.kind == "tip_in":
            est = simulate_tip_in(params, model.case)["shuffle"]
            for i, o in enumerate(obs):
                if est is None:
                    continue
                if o.quantity == "frequency":
                    out[i] = est.frequency_hz
                elif o.quantity == "damping":
                    out[i] = est.damping_ratio
            return out
        sim = simulate_case(params, model.case, model.end_rpm, model.orders, model.tracking)
    except (SimulationError, ParameterError):
        # a diverged run, or one the case's conditions cannot make: no prediction (the fit
        # sees a large residual; the case is listed as failed)
        return out
    peaks = sim["peaks"]
    for i, o in enumerate(obs):
        place = o.location or "gearbox_input"
        peak = peaks.get((o.order, place), (math.nan,) * 3)
        if o.quantity == "frequency":
            out[i] = modal_frequencies(params, model.case)[1] if o.mode == "shuffle" else peak[1]
        elif o.quantity == "critical_speed":
            out[i] = peak[0]
        elif o.quantity == "amplitude":
            out[i] = peak[2]
        elif o.quantity == "clutch_rms":
            rms = sim["clutch_relative_rms_rpm"]
            out[i] = rms if rms is not None else math.nan
        elif o.quantity == "damping":
            result = modal_result(params, model.case)
            k = result.index_of("shuffle")
            out[i] = float(result.damping_ratios[k]) if k is not None else math.nan
    return out


def predict(params, model: CaseModel) -> np.ndarray:
    """Predictions for ``model.observations`` (``params`` without the case's load applied)."""
    params = case_parameters(params, model.case)
    obs = model.observations
    try:
        if model.fidelity == "modal":
            out = linear_predictions(params, model)
            amplitude = np.array([o.quantity == "amplitude" for o in obs], bool)
            out[amplitude] = np.nan
            return out
        if model.fidelity == "response":
            peaks, _, _ = response_peaks(params, model.case, model.orders)
            out = linear_predictions(params, model)
            for i, o in enumerate(obs):
                place = o.location or "gearbox_input"
                peak = peaks.get((o.order, place), (math.nan,) * 3)
                if o.quantity == "frequency" and o.mode != "shuffle":
                    out[i] = peak[1]
                elif o.quantity == "critical_speed":
                    out[i] = peak[0]
            return out
        if model.fidelity == "corrected":
            out = linear_predictions(params, model)
            if model.corrections is not None:
                out = out + np.nan_to_num(model.corrections, nan=0.0)
            return out
        return nonlinear_predictions(params, model)
    except (ValueError, np.linalg.LinAlgError, FloatingPointError):
        # a parameter combination the model refuses (e.g. a negative stiffness): no prediction
        return np.full(len(obs), np.nan)


def correction_task(task) -> tuple[np.ndarray, np.ndarray]:
    """Worker entry of the corrected surrogate: ``(base, free, values, case model)`` ->
    (nonlinear, linear) predictions at ``values`` (one task per case)."""
    from .free import apply

    base, free, values, model = task
    params = case_parameters(apply(base, free, values), model.case)
    try:
        nl = nonlinear_predictions(params, model)
    except (ValueError, np.linalg.LinAlgError, FloatingPointError):
        nl = np.full(len(model.observations), np.nan)
    try:
        lin = linear_predictions(params, model)
    except (ValueError, np.linalg.LinAlgError, FloatingPointError):
        lin = np.full(len(model.observations), np.nan)
    return nl, lin


def evaluate_task(task) -> np.ndarray:
    """Worker entry: ``(base params, free parameters, values, case model)`` -> predictions."""
    from .free import apply

    base, free, values, model = task
    return predict(apply(base, free, values), model)
