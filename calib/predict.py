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
- ``nonlinear``: a full run-up of the nonlinear model (:mod:`model.nonlinear`), tracked with the
  same tracking code as the measured runs (:func:`ingest.tracking.track_speeds`), the shuffle
  read from the simulated run's start like a measured one; the clutch relative RMS as well.

A prediction that cannot be made (no such mode, a diverged simulation) is ``nan``; the objective
turns it into a large residual.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from .targets import Case, Observation, shuffle_frequency

FIDELITIES = ("modal", "response", "nonlinear")
RESPONSE_RPM_STEP = 5.0  # rpm lattice of the order response (the tracking's increment)
RESPONSE_WINDOW = (0.75, 1.15)  # around the modal crossing; widened when the peak is at an edge
ENGINE_RPM_RANGE = (500.0, 2400.0)
SIMULATION_RATE_HZ = 1024.0  # output rate of simulated runs (order 3 at 2000 rpm is 100 Hz)
MAX_SIMULATED_RPM = 2000.0

SUPPORTED = {
    "modal": {"frequency", "critical_speed"},
    "response": {"frequency", "critical_speed", "amplitude"},
    "nonlinear": {"frequency", "critical_speed", "amplitude", "clutch_rms"},
}


def supports(fidelity: str, obs: Observation) -> bool:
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

    def prepare(self, params) -> None:
        """Fix the simulated run-up's end from the initial model: 40 % past the modal crossing
        (not beyond the measured run's end), or the measured run's end when an RMS over the run
        is a target."""
        self.orders = tuple(sorted({o.order for o in self.observations})) or (3.0,)
        if self.fidelity != "nonlinear":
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


def modal_result(params, case: Case):
    """The linear model's modes for ``case`` (``params`` carry the load)."""
    from torsion.model.linear import RPM

    train = powertrain(params)
    return train.modes(case.gear, train.operating_point(case.rpm * RPM, case.throttle))


def modal_frequencies(params, case: Case) -> tuple[float, float]:
    """(clutch-mode, shuffle) natural frequencies [Hz] of ``case``; ``params`` carry the load.
    The clutch mode by the largest damper share, the shuffle the lowest flexible mode."""
    result = modal_result(params, case)
    return clutch_frequency(result), result.frequency_of("shuffle")


def _cached_excitation(train, params, throttle: float):
    """The engine's order torques, memoized per engine parameter set, throttle, speed and order:
    the engine cycle costs ~3 ms per speed and does not change with driveline parameters."""
    from torsion.model.response import engine_excitation

    engine_values = tuple(
        (k, tuple(np.atleast_1d(params.value(k)).tolist()))
        for k in params.keys()
        if k.startswith("engine.")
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


def response_peaks(params, case: Case, orders) -> tuple[dict, float, float]:
    """Order-response resonances {(order, place): (critical rpm, frequency Hz, peak rpm)} on a
    5 rpm lattice around the modal crossing, and the modal (clutch, shuffle) frequencies."""
    from torsion.model.linear import RPM
    from torsion.model.response import order_response

    train = powertrain(params)
    modes = train.modes(case.gear, train.operating_point(case.rpm * RPM, case.throttle))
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


def simulate_case(params, case: Case, end_rpm: float, orders, tracking: str = "map") -> dict:
    """A nonlinear run-up of ``case`` tracked like a measured run: peaks per place, RMS, shuffle."""
    from torsion.ingest.tracking import track_speeds
    from torsion.model.nonlinear import Scenario, Simulator

    scenario = Scenario(
        kind="run_up",
        throttle=case.throttle,
        start_rpm=case.start_rpm,
        end_rpm=end_rpm,
        end_time_s=120.0,
    )
    result = Simulator(params, case.gear).run(scenario, rate_hz=SIMULATION_RATE_HZ)
    speeds = result.place_speeds()
    tracked = track_speeds(
        result.time_s, speeds, orders=tuple(orders), method=tracking, rpm_step=5.0
    )
    peaks = {}
    for place in speeds:
        for order in orders:
            r = tracked.order(place, order).resonance
            peaks[(order, place)] = (r.critical_rpm, r.frequency_hz, r.peak_amplitude_rpm)
    shuffle = shuffle_frequency(result.time_s, speeds)
    return {
        "peaks": peaks,
        "clutch_relative_rms_rpm": tracked.clutch_relative_rms_rpm,
        "shuffle_hz": shuffle[0] if shuffle else math.nan,
    }


def predict(params, model: CaseModel) -> np.ndarray:
    """Predictions for ``model.observations`` (``params`` without the case's load applied)."""
    params = case_parameters(params, model.case)
    obs = model.observations
    out = np.full(len(obs), np.nan)
    try:
        if model.fidelity == "modal":
            result = modal_result(params, model.case)
            shuffle = result.frequency_of("shuffle")
            for i, o in enumerate(obs):
                if o.quantity == "frequency":
                    out[i] = shuffle if o.mode == "shuffle" else clutch_frequency(result, o.value)
                elif o.quantity == "critical_speed":
                    out[i] = 60.0 * clutch_frequency(result, o.value * o.order / 60.0) / o.order
            return out
        if model.fidelity == "response":
            peaks, _, shuffle = response_peaks(params, model.case, model.orders)
            sim = None
        else:
            from torsion.model.nonlinear import SimulationError

            try:
                sim = simulate_case(params, model.case, model.end_rpm, model.orders, model.tracking)
            except SimulationError:
                return out
            peaks = sim["peaks"]
            shuffle = sim["shuffle_hz"]
            if not math.isfinite(shuffle) and any(o.mode == "shuffle" for o in obs):
                shuffle = modal_frequencies(params, model.case)[1]
        for i, o in enumerate(obs):
            place = o.location or "gearbox_input"
            peak = peaks.get((o.order, place), (math.nan,) * 3)
            if o.quantity == "frequency":
                out[i] = shuffle if o.mode == "shuffle" else peak[1]
            elif o.quantity == "critical_speed":
                out[i] = peak[0]
            elif o.quantity == "amplitude":
                out[i] = peak[2]
            elif o.quantity == "clutch_rms" and sim is not None:
                rms = sim["clutch_relative_rms_rpm"]
                out[i] = rms if rms is not None else math.nan
    except (ValueError, np.linalg.LinAlgError, FloatingPointError):
        # a parameter combination the model refuses (e.g. a negative stiffness): no prediction
        return np.full(len(obs), np.nan)
    return out


def evaluate_task(task) -> np.ndarray:
    """Worker entry: ``(base params, free parameters, values, case model)`` -> predictions."""
    from .free import apply

    base, free, values, model = task
    return predict(apply(base, free, values), model)
