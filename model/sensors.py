"""What the test truck's sensors would record of a simulated run.

- Magnetic (variable-reluctance) pickups on gear teeth: the induced voltage is proportional to the
  rate of change of flux, so to the shaft speed, and has one period per tooth:
  V(t) = V_ref (ω/ω_ref) sin(z θ(t)). The study's test used five such sensors sampled at
  51.2 kHz (flywheel, gearbox input, gearbox output, middle- and rear-axle input shafts).
- Optional tooth-spacing error (each tooth's angular position off by a small random amount, the
  same every revolution), additive noise and dropped pulses, for sample data with known answers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

# Teeth per revolution of the pickup wheels (assumed: the flywheel ring gear, and trigger wheels
# on the shafts). The highest valid order is teeth / 2, and every vibration above it aliases: the
# shafts behind the gearbox carry the gear-mesh orders (about 60 of their own speed: 20 teeth x
# ratio 3, 59-tooth transfer unit), so their wheels have 128 teeth; the gearbox input sees mesh
# order 20, below 60/2.
DEFAULT_TEETH = {
    "flywheel": 132,
    "gearbox_input": 60,
    "gearbox_output": 128,
    "middle_axle": 128,
    "rear_axle": 128,
}
REFERENCE_SPEED = 1000.0 * 2 * math.pi / 60  # rad/s at which the pickup gives V_ref


@dataclass(frozen=True)
class PickupErrors:
    """Imperfections of a pickup signal. Angles in rad, voltages in V, times in s."""

    tooth_spacing_rms: float = 0.0  # RMS angular error of each tooth position [rad]
    noise_rms: float = 0.0  # additive white noise [V]
    dropouts_s: tuple[float, ...] = ()  # times at which one pulse is missing
    seed: int = 0


def pickup_signal(
    angle: np.ndarray,
    rate_hz: float,
    teeth: int,
    amplitude_v: float | np.ndarray = 1.0,
    errors: PickupErrors | None = None,
    *,
    missing: int = 0,
    runout: float = 0.0,
    runout_phase_rad: float = 0.0,
) -> np.ndarray:
    """Voltage of a magnetic pickup [V] sampled at ``rate_hz`` from the shaft angle [rad].

    ``teeth`` tooth positions per revolution; with ``missing`` the last ``missing`` of them are
    absent (a 60−2 trigger wheel is ``teeth=60, missing=2``; the first tooth after the gap has
    its rising zero crossing at angle 0 of each revolution), and over the gap the voltage has no
    positive half-wave (no tooth passes; the negative ones stay, so the edge after the gap has
    the shape of every other). ``runout`` is the air gap's relative amplitude change,
    ``1 + runout cos(angle + runout_phase_rad)``. ``amplitude_v`` may vary per sample (an array).
    """
    errors = errors or PickupErrors()
    rng = np.random.default_rng(errors.seed)
    speed = np.gradient(angle) * rate_hz
    tooth_angle = teeth * angle
    if errors.tooth_spacing_rms > 0:
        # each tooth's edge position off by a fixed amount: a periodic phase error per revolution
        offsets = rng.normal(0.0, errors.tooth_spacing_rms * teeth, teeth)
        offsets -= offsets.mean()
        tooth = np.floor(tooth_angle / (2 * math.pi)).astype(np.int64) % teeth
        frac = tooth_angle / (2 * math.pi) - np.floor(tooth_angle / (2 * math.pi))
        # blend the offset of this tooth and the next so the phase stays continuous
        nxt = (tooth + 1) % teeth
        tooth_angle = tooth_angle - (offsets[tooth] * (1 - frac) + offsets[nxt] * frac)
    signal = amplitude_v * (np.abs(speed) / REFERENCE_SPEED) * np.sin(tooth_angle)
    if runout:
        signal = signal * (1.0 + runout * np.cos(angle + runout_phase_rad))
    if missing:
        position = np.floor(tooth_angle / (2 * math.pi)).astype(np.int64) % teeth
        gap = position >= teeth - missing
        signal[gap] = np.minimum(signal[gap], 0.0)  # no tooth passes: no positive half-wave
    for t_drop in errors.dropouts_s:
        # a missing pulse: one tooth period blanked from the first upward zero crossing after t
        i = round(t_drop * rate_hz)
        if not 0 <= i < len(signal) - 1:
            continue
        up = np.flatnonzero((signal[i:-1] <= 0) & (signal[i + 1 :] > 0))
        if not len(up):
            continue
        j = i + int(up[0]) + 1
        period = max(2, round(2 * math.pi / max(abs(speed[j]) * teeth, 1e-9) * rate_hz))
        signal[j : j + period] = 0.0
    if errors.noise_rms > 0:
        signal = signal + rng.normal(0.0, errors.noise_rms, len(signal))
    return signal


def index_signal(
    angle: np.ndarray, rate_hz: float, amplitude_v: float = 5.0, width_rev: float = 0.02
) -> np.ndarray:
    """A once-per-revolution index (reference) pulse [V]: high for ``width_rev`` of a revolution
    from angle 0 of each revolution (``2π k``), low otherwise."""
    del rate_hz  # the pulse is placed by angle; the rate is the caller's sampling
    phase = np.mod(np.asarray(angle, dtype=float) / (2 * math.pi), 1.0)
    return np.where(phase < width_rev, amplitude_v, 0.0)
