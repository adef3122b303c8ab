"""Resonance extraction from an order cut: critical speed, frequency, peak and −3 dB width.

One rule, used by ``torsion track``, the report and calibration (they read
:attr:`Resonance.is_resonance`):

* **settled samples only**: samples within ``settle_s`` of either end of the run (the filter's
  settling time: the Vold-Kalman envelope's start-up transient, or half a map frame) are never a
  peak and take no part in the decision below;
* **a resonance rises and falls**: the largest settled amplitude must exceed ``MIN_PEAK_RPM``
  (below it a cut is the numerical noise of a channel without the order) and stand at least 3 dB
  (a factor sqrt 2) above the lowest settled amplitude on *both* sides of it. Otherwise the cut
  is a maximum, not a resonance: ``is_resonance`` is ``False``, ``critical_rpm`` and
  ``frequency_hz`` are ``nan`` and only the maximum (``max_amplitude_rpm``, ``max_at_rpm``) is
  given (``peak_amplitude_rpm`` then holds the maximum too).

For a resonance the estimates are **smooth in the signal** (not tied to the rpm increment or to
which sample is largest): a single-degree-of-freedom resonance swept slowly has
``A(x) = P / sqrt(1 + (2 (x − x_c) / w)²)``, i.e. ``1 / A²`` is a quadratic in ``x`` (rpm). That
quadratic is fitted by weighted linear least squares, in relative terms (``A_i² q(x_i) ≈ 1``), to
the contiguous samples around the maximum above 60 % of it; the weights rise smoothly from 0 at
60 % to 1 at 90 % of the maximum, so samples enter and leave the fit continuously. From it:

* **critical engine speed** ``x_c`` = the quadratic's vertex; **resonant frequency**
  ``k × x_c / 60`` (Hz) for order ``k``;
* **peak amplitude** ``P`` = ``1 / sqrt(q(x_c))``, in the cut's amplitude format;
* **−3 dB width** ``w = 2 / (P sqrt(c))`` (``c`` the quadratic coefficient), the points
  ``x_c ± w / 2``; also in Hz of the order (``k w / 60``) and as the half-power damping estimate
  ``ζ ≈ w / (2 x_c)``.

When the fit is not possible (fewer than 5 weighted samples, or no minimum of ``1 / A²``) the
vertex of the parabola through the maximum and its neighbours and linearly interpolated −3 dB
crossings are used instead.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

RISE_FALL = math.sqrt(2.0)  # 3 dB: a resonance rises and falls at least by this factor
# a maximum below this is numerical noise (a channel without the order), never a resonance
MIN_PEAK_RPM = 1e-3
FIT_FLOOR = 0.6  # samples above this fraction of the maximum enter the fit …
FIT_FULL = 0.9  # … with full weight above this fraction


@dataclass
class Resonance:
    """Resonance of one channel and order; amplitudes in the cut's format (peak by default).

    ``is_resonance`` is ``False`` when the settled cut does not rise and fall by 3 dB around its
    maximum: then ``critical_rpm``, ``frequency_hz``, the widths and ``damping_ratio`` are
    ``nan`` and ``peak_amplitude_rpm`` is the maximum at ``max_at_rpm``.
    """

    order: float
    critical_rpm: float
    frequency_hz: float
    peak_amplitude_rpm: float
    amplitude: str
    width_3db_rpm: float
    width_3db_hz: float
    lower_3db_rpm: float
    upper_3db_rpm: float
    damping_ratio: float
    is_resonance: bool = True
    max_amplitude_rpm: float = math.nan
    max_at_rpm: float = math.nan
    settle_s: float = 0.0

    def to_json_dict(self) -> dict:
        return {
            "resonance": bool(self.is_resonance),
            "critical_rpm": self.critical_rpm,
            "frequency_hz": self.frequency_hz,
            "peak_amplitude_rpm": self.peak_amplitude_rpm,
            "width_3db_rpm": self.width_3db_rpm,
            "width_3db_hz": self.width_3db_hz,
            "lower_3db_rpm": self.lower_3db_rpm,
            "upper_3db_rpm": self.upper_3db_rpm,
            "damping_ratio": self.damping_ratio,
            "max_amplitude_rpm": self.max_amplitude_rpm,
            "max_at_rpm": self.max_at_rpm,
        }

    @classmethod
    def from_json_dict(cls, order: float, amplitude: str, d: dict) -> Resonance:
        def num(key: str) -> float:
            v = d.get(key)
            return math.nan if v is None else float(v)

        return cls(
            order=float(order),
            critical_rpm=num("critical_rpm"),
            frequency_hz=num("frequency_hz"),
            peak_amplitude_rpm=num("peak_amplitude_rpm"),
            amplitude=amplitude,
            width_3db_rpm=num("width_3db_rpm"),
            width_3db_hz=num("width_3db_hz"),
            lower_3db_rpm=num("lower_3db_rpm"),
            upper_3db_rpm=num("upper_3db_rpm"),
            damping_ratio=num("damping_ratio"),
            is_resonance=bool(d.get("resonance", True)),
            max_amplitude_rpm=num("max_amplitude_rpm"),
            max_at_rpm=num("max_at_rpm"),
        )


def _parabola_vertex(x: np.ndarray, y: np.ndarray) -> tuple[float, float]:
    (x0, x1, x2), (y0, y1, y2) = x, y
    denom = (x0 - x1) * (x0 - x2) * (x1 - x2)
    if denom == 0:
        return float(x1), float(y1)
    a = (x2 * (y1 - y0) + x1 * (y0 - y2) + x0 * (y2 - y1)) / denom
    b = (x2**2 * (y0 - y1) + x1**2 * (y2 - y0) + x0**2 * (y1 - y2)) / denom
    c = (x1 * x2 * (x1 - x2) * y0 + x2 * x0 * (x2 - x0) * y1 + x0 * x1 * (x0 - x1) * y2) / denom
    if a >= 0:
        return float(x1), float(y1)
    xv = -b / (2 * a)
    lo, hi = min(x0, x2), max(x0, x2)
    xv = min(max(xv, lo), hi)
    return float(xv), float(max(a * xv**2 + b * xv + c, y1))


def _crossing(rpm: np.ndarray, amp: np.ndarray, i: int, level: float, step: int) -> float:
    """rpm where ``amp`` first falls below ``level`` walking from ``i`` by ``step`` (±1)."""
    side = amp[i::-1] if step < 0 else amp[i:]
    below = np.flatnonzero(side < level)
    if len(below) == 0:
        return math.nan
    j1 = i + step * int(below[0])
    j0 = j1 - step
    a0, a1 = amp[j0], amp[j1]
    f = (a0 - level) / (a0 - a1) if a0 != a1 else 0.0
    return float(rpm[j0] + f * (rpm[j1] - rpm[j0]))


def _fit_lorentzian(rpm: np.ndarray, amp: np.ndarray, i: int) -> tuple[float, float, float] | None:
    """``(x_c, P, w)`` of the weighted fit of ``1 / A²`` by a quadratic (see the module doc)."""
    top = amp[i]
    if not top > 0:
        return None
    above = amp > FIT_FLOOR * top
    lo = i
    while lo > 0 and above[lo - 1]:
        lo -= 1
    hi = i
    while hi < len(amp) - 1 and above[hi + 1]:
        hi += 1
    x = rpm[lo : hi + 1]
    a = amp[lo : hi + 1]
    u = np.clip((a / top - FIT_FLOOR) / (FIT_FULL - FIT_FLOOR), 0.0, 1.0)
    w = u * u * (3.0 - 2.0 * u)  # smoothstep: continuous entry and exit of samples
    if np.count_nonzero(w > 0) < 5:
        return None
    x0 = float(rpm[i])
    scale = float(np.max(np.abs(x - x0))) or 1.0
    z = (x - x0) / scale
    a2 = (a / top) ** 2
    design = np.column_stack([a2, a2 * z, a2 * z * z]) * w[:, None]
    coef, *_ = np.linalg.lstsq(design, w, rcond=None)
    c0, c1, c2 = (float(v) for v in coef)
    if not c2 > 0:
        return None
    zc = -c1 / (2.0 * c2)
    if not (z[0] <= zc <= z[-1] or z[-1] <= zc <= z[0]):
        return None
    q_min = c0 - c1 * c1 / (4.0 * c2)
    if not q_min > 0:
        return None
    peak_rel = 1.0 / math.sqrt(q_min)
    width_z = 2.0 / (peak_rel * math.sqrt(c2))
    return x0 + zc * scale, peak_rel * top, width_z * scale


def _settled(time_s: np.ndarray | None, n: int, settle_s: float) -> np.ndarray:
    if time_s is None or settle_s <= 0 or n == 0:
        return np.ones(n, dtype=bool)
    t = np.asarray(time_s, dtype=float)
    return (t >= np.min(t) + settle_s) & (t <= np.max(t) - settle_s)


def find_resonance(
    rpm: np.ndarray,
    amplitude_rpm: np.ndarray,
    order: float,
    amplitude: str = "peak",
    *,
    time_s: np.ndarray | None = None,
    settle_s: float = 0.0,
    require_rise_fall: bool = True,
) -> Resonance:
    """The resonance of an order cut given in traversal order (see the module doc).

    ``rpm`` and ``amplitude_rpm`` may be a map cut (ascending rpm) or a sample-by-sample
    Vold-Kalman envelope in time order (a run-up or a run-down); non-finite values are skipped.
    ``time_s`` (same length) and ``settle_s`` exclude the samples within the filter's settling
    time of either end. ``require_rise_fall=False`` estimates the peak even where the cut does
    not rise and fall by 3 dB (``is_resonance`` still tells whether it does): a prediction
    compared with a measured resonance is estimated the same way, whichever side of the 3 dB
    rule its own cut falls (calibration).
    """
    rpm = np.asarray(rpm, dtype=float)
    amp = np.asarray(amplitude_rpm, dtype=float)
    keep = _settled(time_s, len(rpm), settle_s)
    ok = np.isfinite(rpm) & np.isfinite(amp) & keep
    rpm, amp = rpm[ok], amp[ok]
    nan = math.nan

    def not_resonance(peak: float, at: float) -> Resonance:
        return Resonance(
            order, nan, nan, peak, amplitude, nan, nan, nan, nan, nan, False, peak, at, settle_s
        )

    if len(amp) == 0:
        return not_resonance(nan, nan)
    i = int(np.argmax(amp))
    top, at = float(amp[i]), float(rpm[i])
    left_min = float(np.min(amp[: i + 1]))
    right_min = float(np.min(amp[i:]))
    rises_falls = (
        top > MIN_PEAK_RPM and top >= RISE_FALL * left_min and top >= RISE_FALL * right_min
    )
    if not rises_falls and (require_rise_fall or not top > 0):
        return not_resonance(top, at)
    fit = _fit_lorentzian(rpm, amp, i)
    if fit is not None:
        critical, peak, width = fit
        lower, upper = critical - width / 2.0, critical + width / 2.0
    else:
        if 0 < i < len(amp) - 1:
            critical, peak = _parabola_vertex(rpm[i - 1 : i + 2], amp[i - 1 : i + 2])
        else:
            critical, peak = at, top
        level = peak / RISE_FALL
        found = [
            v
            for v in (_crossing(rpm, amp, i, level, -1), _crossing(rpm, amp, i, level, +1))
            if np.isfinite(v)
        ]
        lower = min((v for v in found if v <= critical), default=nan)
        upper = max((v for v in found if v >= critical), default=nan)
        width = upper - lower
    return Resonance(
        order=float(order),
        critical_rpm=float(critical),
        frequency_hz=order * critical / 60.0,
        peak_amplitude_rpm=float(peak),
        amplitude=amplitude,
        width_3db_rpm=float(width),
        width_3db_hz=order * width / 60.0,
        lower_3db_rpm=float(lower),
        upper_3db_rpm=float(upper),
        damping_ratio=width / (2.0 * critical) if critical > 0 else nan,
        is_resonance=bool(rises_falls),
        max_amplitude_rpm=top,
        max_at_rpm=at,
        settle_s=float(settle_s),
    )
