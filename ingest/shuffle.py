"""Shuffle frequency and damping from a tip-in: a damped oscillation fitted by matrix pencil.

The shuffle is the lowest flexible mode of the driveline: the engine and gearbox swing against
the vehicle on the half-shafts and tyres (study, Figures 8 and 14: 3.4 Hz in 10th gear). A
throttle step (tip-in) excites it; it then rings down while the torque is held. The ringing is
clearest in the speed difference across the driveline,

    d(t) = n_engine(t) − i · n_wheel_side(t),

with ``i`` the ratio of the two speeds, taken from the data (their median ratio over the
segment: ingest does not know the model's gear ratios). The engine side is low-passed (zero-phase
Butterworth, ``cutoff_hz``; every setting is a field of :class:`ShuffleSettings`), the wheel
side to its trend only (``trend_cutoff_hz``: its shaft turns slowly, so the once-per-revolution
pattern of its pickup wheel's pitch errors lies in the shuffle band), each less its straight
line (no edge transients). ``d`` is decimated to
``fit_rate_hz`` and, from ``settle_s`` after the throttle step ends, fitted by the matrix pencil
method (Hua & Sarkar, IEEE Trans. ASSP 38 (1990) 814) with ``model_order`` poles: the mean,
slow terms (the turbocharger's torque build-up, the vehicle's trend) and the oscillation. The
shuffle is the complex pole pair in ``band_hz`` (damping ratio in (0, ``max_zeta``)) with the
largest amplitude.

Quality: ``r2`` = 1 − residual energy / energy of the signal's oscillating part (the data less
the fitted non-oscillating terms), the number of cycles in the window, and the consistency of the
fit over the first three quarters of the window. An estimate with ``r2 < min_r2``, fewer than
``min_cycles`` cycles, no pole pair in the band, a damping ratio outside ``(0, max_zeta)``, or a
frequency (damping) that moves by more than ``max_drift`` (10 × it) on the shorter window is not
returned: :func:`shuffle_estimate` gives ``None`` and the reason
in ``warnings``. A slow shuffle that fails these rules in the default window (few cycles in it)
is fitted once more over five cycles of its first estimate, as far as the held pedal allows.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

WHEEL_SIDE = ("gearbox_output", "middle_axle", "rear_axle")
ENGINE_SIDE = ("flywheel", "engine_speed", "gearbox_input")


@dataclass(frozen=True)
class ShuffleEstimate:
    """``frequency_hz`` is the undamped natural frequency |s|/2π (what a modal analysis gives);
    ``damped_hz`` the ringing frequency seen in the data."""

    frequency_hz: float
    damped_hz: float
    damping_ratio: float
    amplitude_rpm: float
    r2: float
    cycles: float
    sigma_hz: float
    sigma_zeta: float
    channels: tuple[str, str]
    ratio: float


def damped_poles(x: np.ndarray, rate_hz: float, model_order: int, pencil: float = 0.4):
    """Matrix pencil: continuous-time poles ``s`` and complex amplitudes of ``x`` (uniform).

    ``x[k] ≈ Σ a_i exp(s_i k / rate)``; the pencil parameter ``L = pencil × N``; the model
    order ``model_order`` poles (the rank of the SVD truncation).
    """
    x = np.asarray(x, dtype=float)
    n = len(x)
    big_l = max(model_order + 1, int(pencil * n))
    big_l = min(big_l, n - model_order - 1)
    if big_l <= model_order:
        raise ValueError("too few samples for the matrix pencil")
    y = np.lib.stride_tricks.sliding_window_view(x, big_l + 1)  # (N-L, L+1)
    _, _, vh = np.linalg.svd(y, full_matrices=False)
    v = vh[:model_order].conj().T  # (L+1, M)
    v1, v2 = v[:-1], v[1:]
    z = np.linalg.eigvals(np.linalg.pinv(v1) @ v2)
    z = z[np.abs(z) > 1e-12]
    basis = z[None, :] ** np.arange(n)[:, None]
    amps, *_ = np.linalg.lstsq(basis, x.astype(complex), rcond=None)
    s = np.log(z) * rate_hz
    fit = (basis @ amps).real
    return s, amps, fit, basis


def fit_damped_oscillation(
    t: np.ndarray,
    x: np.ndarray,
    band_hz: tuple[float, float] = (1.5, 9.0),
    model_order: int = 8,
    max_zeta: float = 0.6,
) -> dict | None:
    """Frequency, damping ratio, amplitude and fit quality of the dominant damped oscillation
    of ``x(t)`` in ``band_hz`` (matrix pencil; see the module doc). ``None`` if there is none."""
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    if len(t) < 4 * model_order:
        return None
    rate = (len(t) - 1) / (t[-1] - t[0])
    s, amps, fit, basis = damped_poles(x, rate, model_order)
    freq = np.abs(s.imag) / (2 * math.pi)
    zeta_all = -s.real / np.maximum(np.abs(s), 1e-300)
    inside = np.flatnonzero(
        (freq >= band_hz[0])
        & (freq <= band_hz[1])
        & (s.imag > 0)
        & (zeta_all > 0.0)
        & (zeta_all < max_zeta)
    )
    if not len(inside):
        return None
    best = inside[int(np.argmax(np.abs(amps[inside])))]
    pole = s[best]
    omega_n = abs(pole)
    zeta = -pole.real / omega_n
    resid = x - fit
    # quality against the oscillating part of the signal: the data less the fitted
    # non-oscillating terms (real poles: the mean, the trend, the turbocharger's build-up)
    k_all = np.arange(len(x))
    real = np.abs(s.imag) < 2 * math.pi * 0.2
    slow = (basis[:, real] @ amps[real]).real if real.any() else np.zeros(len(x))
    wave = x - slow
    r2 = 1.0 - float(resid @ resid) / max(float(wave @ wave), 1e-300)
    # the oscillation alone against the residual: its share of the signal's variance
    z = np.exp(pole / rate)
    osc = 2.0 * (amps[best] * z**k_all).real
    return {
        "damped_hz": float(pole.imag / (2 * math.pi)),
        "frequency_hz": float(omega_n / (2 * math.pi)),
        "natural_hz": float(omega_n / (2 * math.pi)),
        "damping_ratio": float(zeta),
        "amplitude": float(2.0 * abs(amps[best])),
        "r2": r2,
        "cycles": float(pole.imag / (2 * math.pi) * (t[-1] - t[0])),
        "damped": float(pole.imag / (2 * math.pi)),
        "oscillation_rms": float(np.sqrt(np.mean(osc**2))),
        "residual_rms": float(np.sqrt(np.mean(resid**2))),
        "duration_s": float(t[-1] - t[0]),
    }


def _pick(speeds: dict, names: tuple[str, ...]) -> str | None:
    return next((n for n in names if n in speeds), None)


@dataclass(frozen=True)
class ShuffleSettings:
    """How a tip-in's shuffle is estimated (module doc); a measured tip-in and its prediction
    use the same settings."""

    settle_s: float = 0.1
    window_s: float = 1.2
    cutoff_hz: float = 10.0
    trend_cutoff_hz: float = 0.8
    fit_rate_hz: float = 64.0
    band_hz: tuple[float, float] = (1.5, 9.0)
    model_order: int = 8
    min_r2: float = 0.9
    min_cycles: float = 3.0
    max_zeta: float = 0.6
    max_drift: float = 0.02


def shuffle_estimate(
    time_s,
    speeds_rpm: dict,
    step_end_s: float,
    stop_s: float | None = None,
    *,
    settings: ShuffleSettings | None = None,
    where: str = "",
    warnings: list | None = None,
) -> ShuffleEstimate | None:
    """The shuffle of one tip-in segment (see the module doc), or ``None`` with a warning.

    ``time_s`` and ``speeds_rpm`` (name → rpm) on one uniform time base; ``step_end_s`` is when
    the throttle step ends (the pedal reaches its held value), ``stop_s`` when the pedal is
    released (default: the end of the data). The fit covers ``[step_end_s + settle_s,
    min(stop_s, step_end_s + settle_s + window_s)]``. The frequency reported is the undamped
    natural one (|s|/2π, comparable with a modal analysis), ``damped_hz`` the observed ringing.
    σ: a Cramér-Rao-like scaling for a damped tone in white noise, σ_ω ≈ √12 · rate /
    (SNR · n^1.5) · (1 + αT) with SNR = oscillation RMS / residual RMS over the n samples of the
    window T (α the decay rate); at least 0.5 % of the frequency and 8 % of the damping ratio
    (the spread of estimates when the pedal timing moves by a CAN period). The fit window starts
    at the first extremum of ``d`` after ``step_end_s + settle_s`` (signal-defined).
    """
    c = settings or ShuffleSettings()
    warnings = warnings if warnings is not None else []
    label = f"{where}: " if where else ""
    t = np.asarray(time_s, dtype=float)
    engine = _pick(speeds_rpm, ENGINE_SIDE)
    wheel = _pick(speeds_rpm, WHEEL_SIDE)
    if engine is None or wheel is None or len(t) < 16:
        warnings.append(
            f"{label}shuffle needs an engine-side ({'/'.join(ENGINE_SIDE)}) and a wheel-side "
            f"({'/'.join(WHEEL_SIDE)}) speed; none estimated"
        )
        return None
    rate = (len(t) - 1) / (t[-1] - t[0])
    n_eng = np.asarray(speeds_rpm[engine], dtype=float)
    n_whl = np.asarray(speeds_rpm[wheel], dtype=float)
    ok = np.isfinite(n_eng) & np.isfinite(n_whl) & (np.abs(n_whl) > 1.0)
    if ok.sum() < 16:
        warnings.append(f"{label}no valid {engine}/{wheel} speeds; no shuffle estimate")
        return None
    ratio = float(np.median(n_eng[ok] / n_whl[ok]))
    t_low, d_low, rate_low = _shuffle_signal(t, n_eng, n_whl, ok, ratio, rate, c)
    stop = t[-1] if stop_s is None else min(stop_s, t[-1])
    lo = _first_extremum(t_low, d_low, step_end_s + c.settle_s)
    estimate, reasons = _fit_window(t_low, d_low, lo, min(stop, lo + c.window_s), c, label)
    if reasons and stop > lo + c.window_s and estimate is not None:
        # a slow shuffle holds few cycles in the default window, too few for its consistency
        # check on three quarters of it: once more over five cycles of the first estimate (or
        # half as long again), as far as the held pedal allows
        longer = min(stop, lo + max(1.5 * c.window_s, 5.0 / estimate["damped_hz"]))
        again, again_reasons = _fit_window(t_low, d_low, lo, longer, c, label)
        if again is not None and not again_reasons:
            estimate, reasons = again, []
    if estimate is None or reasons:
        warnings.append(
            reasons[0]
            if estimate is None
            else f"{label}shuffle estimate {estimate['frequency_hz']:.2f} Hz rejected ("
            + "; ".join(reasons)
            + "): no shuffle target"
        )
        return None
    return _with_sigma(estimate, rate_low, (engine, wheel), ratio)


def _shuffle_signal(t, n_eng, n_whl, ok, ratio, rate, c: ShuffleSettings):
    """The shuffle's signal ``d`` = engine side − ratio × the wheel side's trend, low-passed and
    resampled to ``c.fit_rate_hz``: ``(time, d, rate)``."""
    from scipy.signal import butter, resample_poly

    eng = np.interp(t, t[ok], n_eng[ok])
    whl = np.interp(t, t[ok], n_whl[ok])
    low = butter(6, c.cutoff_hz, fs=rate, output="sos")
    trend = butter(4, c.trend_cutoff_hz, fs=rate, output="sos")
    # the wheel side gives the vehicle's trend only: the once-per-revolution pattern of a slow
    # shaft's wheel (its pitch errors) lies in the shuffle band
    d = _zero_phase(low, t, eng) - ratio * _zero_phase(trend, t, whl)
    down = max(1, round(rate / c.fit_rate_hz))
    d_low = resample_poly(d, 1, down, padtype="line") if down > 1 else d
    rate_low = rate / down
    return t[0] + np.arange(len(d_low)) / rate_low, d_low, rate_low


def _first_extremum(t_low, d_low, lo: float) -> float:
    """Signal-defined start: the first extremum of the ringing in the 0.6 s after ``lo``, so
    that a measured tip-in (pedal timing from CAN, tens of ms) and its simulation are cut alike
    (``lo`` itself without one)."""
    look = np.flatnonzero((t_low >= lo) & (t_low <= lo + 0.6))
    if len(look) > 3:
        slope = np.diff(d_low[look])
        turn = np.flatnonzero(np.sign(slope[1:]) != np.sign(slope[:-1]))
        if len(turn):
            return float(t_low[look[turn[0] + 1]])
    return lo


def _with_sigma(fit: dict, rate_low: float, channels, ratio: float) -> ShuffleEstimate:
    """The estimate with its σ (the Cramér-Rao-like scaling of :func:`shuffle_estimate`)."""
    n = int(fit["keep"].sum())
    snr = fit["oscillation_rms"] / max(fit["residual_rms"], 1e-12)
    omega = 2 * math.pi * fit["frequency_hz"]
    alpha = fit["damping_ratio"] * omega
    sig_w = rate_low / (snr * n**1.5) * (1.0 + alpha * fit["duration_s"]) * math.sqrt(12.0)
    return ShuffleEstimate(
        frequency_hz=fit["frequency_hz"],
        damped_hz=fit["damped_hz"],
        damping_ratio=fit["damping_ratio"],
        amplitude_rpm=fit["amplitude"],
        r2=fit["r2"],
        cycles=fit["cycles"],
        sigma_hz=max(0.005 * fit["frequency_hz"], sig_w / (2 * math.pi)),
        sigma_zeta=max(0.08 * fit["damping_ratio"], sig_w / omega),
        channels=channels,
        ratio=ratio,
    )


def _fit_window(t_low, d_low, lo, hi, c, label):
    """The matrix-pencil fit of ``d`` over [lo, hi] and the reasons it fails the quality
    rules: (fit with its sample mask ``keep``, reasons), or (None, [why there is no fit])."""
    band_hz, model_order = c.band_hz, c.model_order
    min_r2, min_cycles, max_zeta, max_drift = c.min_r2, c.min_cycles, c.max_zeta, c.max_drift
    keep = (t_low >= lo) & (t_low <= hi)
    if keep.sum() < 4 * model_order:
        return None, [
            f"{label}tip-in window {lo:.2f}-{hi:.2f} s is too short for a shuffle fit; none "
            "estimated"
        ]
    fit = fit_damped_oscillation(t_low[keep], d_low[keep], band_hz, model_order, max_zeta)
    if fit is None:
        return None, [
            f"{label}no damped oscillation in {band_hz[0]:g}-{band_hz[1]:g} Hz after the "
            "tip-in; no shuffle target"
        ]
    fit["keep"] = keep
    # consistency: the same fit over the first three quarters of the window
    short = keep & (t_low <= lo + 0.75 * (hi - lo))
    again = fit_damped_oscillation(t_low[short], d_low[short], band_hz, model_order, max_zeta)
    drift_f = abs(again["frequency_hz"] / fit["frequency_hz"] - 1) if again else math.inf
    drift_z = abs(again["damping_ratio"] / fit["damping_ratio"] - 1) if again else math.inf
    reasons = []
    if drift_f > max_drift or drift_z > 10 * max_drift:
        reasons.append(
            f"not consistent over the window (frequency {100 * drift_f:.1f} %, damping "
            f"{100 * drift_z:.0f} % apart on its first three quarters)"
        )
    if fit["r2"] < min_r2:
        reasons.append(f"fit quality r2 {fit['r2']:.2f} < {min_r2:g}")
    if fit["cycles"] < min_cycles:
        reasons.append(f"{fit['cycles']:.1f} cycles < {min_cycles:g}")
    if not 0.0 < fit["damping_ratio"] < max_zeta:
        reasons.append(f"damping ratio {fit['damping_ratio']:.2f} outside (0, {max_zeta:g})")
    return fit, reasons


def _zero_phase(sos, t, x):
    """Zero-phase filtering of ``x`` less its straight line (added back): no edge transient from
    a run's rising speed."""
    from scipy.signal import sosfiltfilt

    line = np.polyval(np.polyfit(t - t[0], x, 1), t - t[0])
    pad = min(len(x) - 1, 3 * len(x) // 4)
    return sosfiltfilt(sos, x - line, padlen=pad) + line
