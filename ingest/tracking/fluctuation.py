"""Speed fluctuation: a speed minus its slow trend, the reference speed and the reference angle.

Trend method (documented, the same for every channel and for measured and simulated runs): a
4th-order Butterworth low-pass applied forwards and backwards (zero phase, so the trend does not
lag the run-up; 8th-order magnitude roll-off), cutoff ``trend_cutoff_hz`` (2 Hz by default).
The ends are padded over ``3 / cutoff`` seconds by odd reflection about a straight line fitted
to the first (last) ``1 / cutoff`` seconds: this continues a linear run-up or run-down exactly,
and, unlike reflection about the end sample, is not thrown off by the fluctuation's value there.

The cutoff must lie well below the lowest frequency of interest: the 3rd order at 650 rpm is
32.5 Hz, and the shuffle mode of the study (3.3 Hz, Figures 8 and 14) must stay in the
fluctuation. At 3.3 Hz a 2 Hz cutoff keeps 98 % of the fluctuation; at 32.5 Hz all of it.
"""

from __future__ import annotations

import functools

import numpy as np

from .errors import TrackingError

DEFAULT_TREND_CUTOFF_HZ = 2.0


@functools.lru_cache(maxsize=64)
def _butter_sos(order: int, cutoff_hz: float, rate_hz: float) -> np.ndarray:
    from torsion.dsp import signal

    return signal.butter(order, cutoff_hz, fs=rate_hz, output="sos")


def butter_sos(order: int, cutoff_hz: float, rate_hz: float) -> np.ndarray:
    """A Butterworth low-pass as second-order sections, designed once per (order, cutoff, rate)."""
    return _butter_sos(int(order), float(cutoff_hz), float(rate_hz)).copy()


def butter_filtfilt(
    order: int, cutoff_hz: float, rate_hz: float, x: np.ndarray, pad: bool = True
) -> np.ndarray:
    """Zero-phase Butterworth low-pass of ``x``: ``scipy.signal.sosfiltfilt(sos, x)`` with the
    design computed once per (order, cutoff, rate).

    The same steps as scipy's ``sosfiltfilt`` (odd extension over ``3 × (2 sections + 1)``
    samples when ``pad``, none otherwise; forward, then backward, each started from the
    steady state of its first value), run by :func:`torsion.dsp.sosfiltfilt` (no scipy.signal
    import on the tracking path: an FFT product in numpy, or numba's compiled recursion on the
    Vold-Kalman path), so the result is scipy's to rounding.
    """
    from torsion.dsp import signal

    key = (int(order), float(cutoff_hz), float(rate_hz))
    sos = _butter_sos(*key)
    x = np.asarray(x, dtype=float)
    edge = 0
    if pad:
        n_sections = sos.shape[0]
        ntaps = 2 * n_sections + 1 - min(int((sos[:, 2] == 0).sum()), int((sos[:, 5] == 0).sum()))
        edge = 3 * ntaps
        if len(x) <= edge:
            raise TrackingError(
                f"a zero-phase low-pass of order {order} needs more than {edge} samples, "
                f"found {len(x)}"
            )
        x = np.concatenate((2 * x[0] - x[edge:0:-1], x, 2 * x[-1] - x[-2 : -(edge + 2) : -1]))
    y = signal.sosfiltfilt(sos, x, padtype=None)
    return y[edge:-edge] if edge > 0 else y


def speed_trend(speed_rpm: np.ndarray, rate_hz: float, cutoff_hz: float = 2.0) -> np.ndarray:
    """The slow trend of ``speed_rpm`` (rpm): zero-phase Butterworth low-pass, see module doc."""
    speed_rpm = np.asarray(speed_rpm, dtype=float)
    if not 0 < cutoff_hz < rate_hz / 2:
        raise TrackingError(
            f"trend cutoff must be between 0 and half the sample rate ({rate_hz / 2:g} Hz), "
            f"found {cutoff_hz:g} Hz"
        )
    if len(speed_rpm) < 8:
        raise TrackingError(f"a speed needs at least 8 samples, found {len(speed_rpm)}")
    n = len(speed_rpm)
    pad = int(min(n - 1, round(3.0 * rate_hz / cutoff_hz)))
    fit = int(min(n, max(4, round(rate_hz / cutoff_hz))))
    # Odd reflection about a straight line fitted to the first and last 1/cutoff seconds, not
    # about the end samples themselves: those carry the fluctuation, which would otherwise
    # shift the trend near the ends by the fluctuation's instantaneous value.
    head = _line_value(speed_rpm[:fit], at_end=False)
    tail = _line_value(speed_rpm[-fit:], at_end=True)
    padded = np.concatenate(
        (2 * head - speed_rpm[pad:0:-1], speed_rpm, 2 * tail - speed_rpm[-2 : -pad - 2 : -1])
    )
    return butter_filtfilt(4, cutoff_hz, rate_hz, padded, pad=False)[pad : pad + n]


def _line_value(values: np.ndarray, at_end: bool) -> float:
    """Value at the first (or last) sample of a least-squares line through ``values``."""
    t = np.arange(len(values), dtype=float)
    slope, intercept = np.polyfit(t, values, 1)
    return float(intercept + slope * (t[-1] if at_end else 0.0))


def speed_fluctuation(speed_rpm: np.ndarray, rate_hz: float, cutoff_hz: float = 2.0) -> np.ndarray:
    """Speed fluctuation (rpm): ``speed_rpm`` minus :func:`speed_trend`."""
    speed_rpm = np.asarray(speed_rpm, dtype=float)
    return speed_rpm - speed_trend(speed_rpm, rate_hz, cutoff_hz)


def clutch_relative_speed(flywheel_rpm: np.ndarray, gearbox_input_rpm: np.ndarray) -> np.ndarray:
    """Relative speed across the clutch damper (rpm): flywheel − gearbox input.

    Both are crankshaft-side speeds (the gearbox input shaft turns with the clutch disc).
    """
    flywheel_rpm = np.asarray(flywheel_rpm, dtype=float)
    gearbox_input_rpm = np.asarray(gearbox_input_rpm, dtype=float)
    if flywheel_rpm.shape != gearbox_input_rpm.shape:
        raise TrackingError(
            f"flywheel and gearbox_input must have the same samples, found "
            f"{flywheel_rpm.shape} and {gearbox_input_rpm.shape}"
        )
    return flywheel_rpm - gearbox_input_rpm


def rms(values: np.ndarray) -> float:
    """Root mean square of ``values``."""
    values = np.asarray(values, dtype=float)
    return float(np.sqrt(np.mean(values**2)))


def reference_angle_rev(reference_rpm: np.ndarray, rate_hz: float) -> np.ndarray:
    """Shaft angle (revolutions) from a speed in rpm: trapezoidal integral, 0 at the first sample.

    Order phases are stated against this angle: an order ``k`` component is
    ``a cos(2π k angle_rev + φ)``.
    """
    reference_rpm = np.asarray(reference_rpm, dtype=float)
    rev_per_s = reference_rpm / 60.0
    angle = np.empty_like(rev_per_s)
    angle[0] = 0.0
    np.cumsum(0.5 * (rev_per_s[1:] + rev_per_s[:-1]) / rate_hz, out=angle[1:])
    return angle
