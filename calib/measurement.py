"""What a target's sigma is made of: the measurement's own uncertainty and a model floor.

Every target of a calibration is one number the measurement gives, with one standard deviation
``sigma`` that adds, in quadrature, the parts below (each is kept with the target as
``Observation.sigma_parts``, in the target's unit, and written to ``calibration.json``):

- ``resolution`` — what the tracking can resolve: a resonance fit on a grid of ``rpm_step``
  increments is read to the standard deviation of a uniform quantisation, ``step / sqrt(12)``
  (1.44 rpm for the study's 5 rpm, 0.072 Hz of the 3rd order); a peak amplitude to the amplitude
  accuracy of a windowed order cut (``AMPLITUDE_ACCURACY``, 2 %).
- ``estimator`` — the estimator's own scatter on this cut: the jackknife standard deviation of
  the resonance fit (:func:`jackknife_resonance`: the cut's samples inside the fit dropped one at
  a time); a shuffle estimate's own sigma from the matrix-pencil fit.
- ``repeats`` — the scatter of repeated runs of one case, ``s / sqrt(n)``.
- ``model floor`` — the model discrepancy the calibration allows for: what no parameter of the
  model can explain (the model's structure: lumped inertias, the engine's mean cycle, the
  damper's smoothed stages), stated in ``MODEL_FLOOR`` as a fraction of the value.

A resonance's frequency and its critical speed are one measurement (the critical speed is
``60 f / order``): the critical speed is kept as a *derived* target (shown, not counted in χ² or
its degrees of freedom).
"""

from __future__ import annotations

import math

import numpy as np

# model discrepancy (relative): clutch-mode frequency, peak amplitude, shuffle frequency and
# shuffle damping ratio. A clutch-mode frequency of the 16-DOF model against a finer or a
# cylinder-resolved one moves by about 0.1-0.3 % (step, gas-torque spread); amplitudes by a
# few per cent; the shuffle estimate from a tip-in by about 1 % in frequency and 10 % in damping.
MODEL_FLOOR = {
    ("frequency", "clutch"): 0.003,
    ("critical_speed", "clutch"): 0.003,
    ("amplitude", "clutch"): 0.03,
    ("frequency", "shuffle"): 0.01,
    ("damping", "shuffle"): 0.10,
    ("clutch_rms", ""): 0.05,
}
AMPLITUDE_ACCURACY = 0.02  # amplitude accuracy of a windowed order cut (relative)
MIN_AMPLITUDE_SIGMA_RPM = 0.5  # an amplitude is never known better than this
QUANTISATION = 1.0 / math.sqrt(12.0)  # sd of a uniform quantisation, in increments


def model_floor(quantity: str, mode: str, value: float) -> float:
    """The model-discrepancy floor of a target, in its unit."""
    share = MODEL_FLOOR.get((quantity, mode if quantity != "clutch_rms" else ""), 0.0)
    return share * abs(value)


def combine(parts: dict[str, float]) -> tuple[float, tuple]:
    """``(sigma, parts)``: the parts added in quadrature, and the parts as a tuple of pairs
    (non-finite parts count as zero and are left out)."""
    kept = tuple((k, float(v)) for k, v in parts.items() if v is not None and math.isfinite(v))
    return math.sqrt(sum(v * v for _, v in kept)), kept


def jackknife_resonance(track, estimate) -> tuple[float, float]:
    """The jackknife standard deviations ``(critical rpm, peak amplitude)`` of a resonance fit
    on one order cut: the fit repeated with each sample above the fit's floor left out once,
    ``sd² = (n − 1) / n · Σ (θ_i − θ̄)²``. ``estimate(keep)`` returns the resonance
    ``(critical rpm, peak)`` of the cut's samples ``keep`` (a mask), read as the target was.
    (nan, nan) when fewer than five samples enter the fit."""
    from torsion.ingest.tracking.resonance import FIT_FLOOR

    rpm = np.asarray(track.rpm, dtype=float)
    amp = np.asarray(track.amplitude_rpm, dtype=float)
    ok = np.isfinite(rpm) & np.isfinite(amp)
    if np.count_nonzero(ok) < 5:
        return math.nan, math.nan
    top = float(np.max(amp[ok]))
    inside = np.flatnonzero(ok & (amp > FIT_FLOOR * top))
    if len(inside) < 5:
        return math.nan, math.nan
    values = []
    for i in inside:
        keep = np.ones(len(rpm), dtype=bool)
        keep[i] = False
        crit, peak = estimate(keep)
        if math.isfinite(crit) and math.isfinite(peak):
            values.append((crit, peak))
    n = len(values)
    if n < 5:
        return math.nan, math.nan
    v = np.asarray(values)
    sd = np.sqrt((n - 1) / n * np.sum((v - v.mean(axis=0)) ** 2, axis=0))
    return float(sd[0]), float(sd[1])


def resonance_sigmas(
    value_hz: float,
    peak_rpm: float,
    order: float,
    rpm_step: float,
    estimator: tuple[float, float],
) -> dict[str, dict[str, float]]:
    """The measurement parts of one resonance's targets, in their units: ``frequency`` (Hz)
    and ``amplitude`` (rpm), each ``{"resolution", "estimator"}``."""
    sd_rpm, sd_peak = estimator
    return {
        "frequency": {
            "resolution": order * rpm_step * QUANTISATION / 60.0,
            "estimator": order * sd_rpm / 60.0 if math.isfinite(sd_rpm) else math.nan,
        },
        "critical_speed": {
            "resolution": rpm_step * QUANTISATION,
            "estimator": sd_rpm,
        },
        "amplitude": {
            "resolution": max(MIN_AMPLITUDE_SIGMA_RPM, AMPLITUDE_ACCURACY * abs(peak_rpm)),
            "estimator": sd_peak,
        },
    }
