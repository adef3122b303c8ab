"""What a clutch design is judged by: the simulated WOT run-up, tracked as a measurement is.

One design (values of the design variables) is simulated in every design case (gear, load,
throttle) for every truck (the nominal one, or a fleet drawn from the priors:
:mod:`calib.design_fleet`), each run through :func:`calib.predict.simulate_case` — the
calibration's like-for-like path: a run-up from 40 rpm below the start speed with the typed
targets' pedal, tracked with the campaign's tracking settings, the peak by the tracker's
resonance estimate. Per run it gives:

- ``peak``: the gearbox-input 3rd-order peak [rpm], ``frequency`` [Hz] and ``critical`` [rpm];
- ``rms``: the clutch relative speed fluctuation's RMS over the run [rpm];
- ``twist``: the damper's largest drive twist [deg];
- constraint margins, feasible when <= 0:
  ``stop`` = largest twist / drive stop angle − 1 (stop contact),
  ``slip`` = the time share the clutch slips, or, where it never slips, the largest clutch
  torque / static capacity − 1 (so the margin is continuous up to the first slip),
  ``capacity`` = the design rule on the damper's end-stop torque (pre stage + main stage up to
  the drive stop angle): engine maximum torque / end-stop torque − 1, or end-stop torque /
  clutch static capacity − 1, whichever is larger (closed form, no run needed).

Over trucks a case's peak and RMS are the fleet statistic (``mean`` or ``p90``, the 90th
percentile), over cases the ``worst`` or the ``weighted`` mean; a margin is the worst of all.
"""

from __future__ import annotations

import math

import numpy as np

from .free import apply
from .predict import case_parameters, simulate_case
from .targets import Case

PLACE = "gearbox_input"
ORDER = 3.0
METRICS = ("peak", "rms", "twist", "frequency", "critical", "stop", "slip")


def end_stop_torque(params) -> float:
    """Damper torque [N m] at the drive stop angle: pre stage to its angle, main stage beyond."""
    pre_k = float(params.value("damper.pre_stiffness"))
    main_k = float(params.value("damper.main_stiffness"))
    pre = float(params.value("damper.drive_pre_angle"))
    stop = float(params.value("damper.drive_stop_angle"))
    return pre_k * pre + main_k * max(stop - pre, 0.0)


def capacity_margin(params) -> float:
    """``capacity`` (module doc): <= 0 when engine max torque <= end-stop torque <= capacity."""
    stop_torque = end_stop_torque(params)
    engine = float(np.max(params.value("engine.full_load_torque")))
    clutch = float(params.value("clutch.static_capacity"))
    if stop_torque <= 0:
        return math.inf
    return max(engine / stop_torque - 1.0, stop_torque / clutch - 1.0)


def run_metrics(params, case: Case, end_rpm: float) -> dict:
    """One tracked nonlinear run-up of ``case`` (``params`` without the load): module doc."""
    from torsion.model.errors import ParameterError
    from torsion.model.nonlinear import SimulationError

    p = case_parameters(params, case)
    nan = dict.fromkeys(METRICS, math.nan)
    try:
        sim = simulate_case(p, case, end_rpm, (ORDER,))
    except (SimulationError, ParameterError, ValueError, FloatingPointError) as exc:
        return {**nan, "stop": math.inf, "slip": math.inf, "error": str(exc)}
    run = sim["simulation"]
    peak = sim["peaks"].get((ORDER, PLACE), (math.nan,) * 3)
    stop_deg = math.degrees(float(p.value("damper.drive_stop_angle")))
    twist = float(np.max(run.damper_twist_deg))
    slipping = float(np.mean(~run.clutch_stuck))
    capacity = float(p.value("clutch.static_capacity"))
    slip = slipping if slipping > 0 else float(np.max(np.abs(run.clutch_torque_nm))) / capacity - 1
    rms = sim["clutch_relative_rms_rpm"]
    return {
        "peak": float(peak[2]),
        "frequency": float(peak[1]),
        "critical": float(peak[0]),
        "rms": float(rms) if rms is not None else math.nan,
        "twist": twist,
        "stop": twist / stop_deg - 1.0,
        "slip": slip,
    }


def design_task(task) -> dict:
    """Worker entry: ``(base, free, values, truck factors, case, end_rpm)`` -> run metrics."""
    base, free, values, factors, case, end_rpm = task
    params = apply(base, free, values, "torsion optimize clutch")
    if factors:
        params = scaled(params, factors)
    return run_metrics(params, case, end_rpm)


def scaled(params, factors: dict):
    """``params`` with each key's value multiplied by its factor (a truck of the fleet)."""
    raw = {}
    for key, factor in factors.items():
        p = params.parameter(key)
        value = np.asarray(p.value, dtype=float) * factor
        unit = f" {p.si_unit}" if p.si_unit else ""
        if value.ndim:
            raw[key] = [f"{float(v)!r}{unit}" if unit else float(v) for v in value]
        else:
            raw[key] = f"{float(value)!r}{unit}" if unit else float(value)
    return params.with_values(raw, "fleet truck")


def aggregate(runs, n_trucks: int, weights, how: str, statistic: str, capacity: float) -> dict:
    """One design's figures from its runs (case-major: case 0's trucks, case 1's, …)."""
    runs = list(runs)
    per_case = [runs[i * n_trucks : (i + 1) * n_trucks] for i in range(len(weights))]

    def fleet(values):
        values = np.asarray(values, dtype=float)
        if not np.all(np.isfinite(values)):
            return math.nan
        return float(np.percentile(values, 90) if statistic == "p90" else np.mean(values))

    out = {}
    for name in ("peak", "rms"):
        values = np.array([fleet([r[name] for r in rs]) for rs in per_case])
        if how == "weighted":
            w = np.asarray(weights, dtype=float)
            out[name] = float(np.sum(w * values) / np.sum(w))
        else:
            out[name] = float(np.max(values))
    first = per_case[0]
    for name in ("frequency", "critical"):
        out[name] = fleet([r[name] for r in first])
    for name in ("twist", "stop", "slip"):
        values = [r[name] for r in runs]
        out[name] = float(np.max(values)) if np.all(np.isfinite(values)) else math.inf
    out["capacity"] = capacity
    out["fleet_peaks"] = [r["peak"] for r in first] if n_trucks > 1 else []
    return out


def violation(figures: dict, constraints) -> float:
    """Sum of the positive constraint margins (0 when feasible)."""
    total = 0.0
    for name in constraints:
        v = figures.get(name, math.inf)
        total += max(v, 0.0) if math.isfinite(v) else 1.0
    return total
