"""What the test truck's sensors would record of a simulated run.

- Magnetic (variable-reluctance) pickups on gear teeth: the induced voltage is proportional to the
  rate of change of flux, so to the shaft speed, and has one period per tooth:
  V(t) = V_ref (ω/ω_ref) sin(z θ(t)). The study's test used five such sensors sampled at
  51.2 kHz (flywheel, gearbox input, gearbox output, middle- and rear-axle input shafts).
- A wheel as a manifest's ``[[sensors]]`` table gives it (:class:`torsion.sensors.Sensor`:
  teeth, missing teeth, pitch error, noise, dropouts, amplitude, run-out):
  :class:`SensorPickup` writes its signal, whole or chunk by chunk.
- Optional tooth-spacing error (each tooth's angular position off by a small random amount, the
  same every revolution), additive noise and dropped pulses, for sample data with known answers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from torsion.sensors import TRUCK_SENSORS, TRUCK_TEETH, Sensor

# The test truck's wheels (torsion.sensors: the one sensor schema, shared with ingest)
DEFAULT_TEETH = dict(TRUCK_TEETH)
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
    runout: complex = 0.0,
    start_s: float = 0.0,
) -> np.ndarray:
    """Voltage of a magnetic pickup [V] sampled at ``rate_hz`` from the shaft angle [rad].

    ``teeth`` tooth positions per revolution; with ``missing`` the last ``missing`` of them are
    absent (a 60−2 trigger wheel is ``teeth=60, missing=2``; the first tooth after the gap has
    its rising zero crossing at angle 0 of each revolution), and over the gap the voltage has no
    positive half-wave (no tooth passes; the negative ones stay, so the edge after the gap has
    the shape of every other). ``runout`` is the air gap's relative amplitude change once per
    revolution, a phasor: ``1 + |runout| cos(angle + arg(runout))`` (a real number: in phase
    with angle 0). ``amplitude_v`` may vary per sample (an array).
    ``start_s`` is the time of the first sample (dropout times are absolute).
    """
    errors = errors or PickupErrors()
    rng = np.random.default_rng(errors.seed)
    speed = np.gradient(angle) * rate_hz
    tooth_angle = teeth * angle
    if errors.tooth_spacing_rms > 0:
        # each tooth's edge position off by a fixed amount: a periodic phase error per revolution
        offsets = _tooth_offsets(rng, errors.tooth_spacing_rms, teeth)
        tooth = np.floor(tooth_angle / (2 * math.pi)).astype(np.int64) % teeth
        frac = tooth_angle / (2 * math.pi) - np.floor(tooth_angle / (2 * math.pi))
        # blend the offset of this tooth and the next so the phase stays continuous
        nxt = (tooth + 1) % teeth
        tooth_angle = tooth_angle - (offsets[tooth] * (1 - frac) + offsets[nxt] * frac)
    signal = amplitude_v * (np.abs(speed) / REFERENCE_SPEED) * np.sin(tooth_angle)
    if runout:
        signal = signal * (1.0 + np.real(complex(runout) * np.exp(1j * angle)))
    if missing:
        position = np.floor(tooth_angle / (2 * math.pi)).astype(np.int64) % teeth
        gap = position >= teeth - missing
        signal[gap] = np.minimum(signal[gap], 0.0)  # no tooth passes: no positive half-wave
    for t_drop in errors.dropouts_s:
        # a missing pulse: one tooth period blanked from the first upward zero crossing after t
        i = round((t_drop - start_s) * rate_hz)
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


def _tooth_offsets(rng: np.random.Generator, rms_rad: float, teeth: int) -> np.ndarray:
    """Each tooth's edge offset in tooth-phase units (``teeth`` x the shaft angle [rad])."""
    offsets = rng.normal(0.0, rms_rad * teeth, teeth)
    return offsets - offsets.mean()


NOISE_BLOCK = 65_536  # samples of pickup noise drawn per seed: the same whatever the chunking


class SensorPickup:
    """The pickup signal [V] of one :class:`torsion.sensors.Sensor` (its wheel: teeth, missing
    teeth, RMS pitch error ``pitch_error_deg``; its pickup: ``amplitude_v`` at 1000 rpm,
    ``runout``, RMS noise ``noise_v``, pulses missing at ``dropouts_s``; ``seed``), from the
    shaft angle. :meth:`signal` may be fed a record whole or in consecutive chunks with the
    same result: the tooth errors are the wheel's, and the noise of each sample depends only
    on its index (blocks of :data:`NOISE_BLOCK` samples, each drawn from the seed and its
    number).
    """

    def __init__(self, sensor: Sensor):
        if sensor.teeth is None:
            raise ValueError(f"sensor {sensor.channel!r}: teeth per revolution not given")
        self.sensor = sensor
        self.errors = PickupErrors(
            tooth_spacing_rms=math.radians(sensor.pitch_error_deg),
            dropouts_s=tuple(sensor.dropouts_s),
            seed=sensor.seed,
        )

    def tooth_spacing(self) -> np.ndarray:
        """The wheel's true pitch of each tooth position relative to the mean, from the first
        tooth after the gap (the edge at shaft angle 0): what a wheel measured on a dividing
        head gives, for ``[[sensors]] tooth_spacing``."""
        teeth = self.sensor.teeth
        if not self.errors.tooth_spacing_rms > 0:
            return np.ones(teeth)
        rng = np.random.default_rng(self.errors.seed)
        offsets = _tooth_offsets(rng, self.errors.tooth_spacing_rms, teeth)
        # the edge of tooth k lies at tooth phase 2 pi k + offsets[k]
        return 1.0 + (np.roll(offsets, -1) - offsets) / (2.0 * math.pi)

    def noise(self, first: int, count: int) -> np.ndarray:
        """The noise [V] of samples ``first`` … ``first + count - 1``."""
        out = np.empty(count)
        done = 0
        while done < count:
            block, offset = divmod(first + done, NOISE_BLOCK)
            rng = np.random.default_rng([self.sensor.seed, 1, block])
            take = min(NOISE_BLOCK - offset, count - done)
            out[done : done + take] = rng.normal(0.0, self.sensor.noise_v, NOISE_BLOCK)[
                offset : offset + take
            ]
            done += take
        return out

    def signal(self, angle: np.ndarray, rate_hz: float, start_s: float = 0.0) -> np.ndarray:
        """Voltage at ``rate_hz`` [Hz] for the shaft angle ``angle`` [rad] from ``start_s``."""
        volts = pickup_signal(
            angle,
            rate_hz,
            self.sensor.teeth,
            self.sensor.amplitude_v,
            self.errors,
            missing=self.sensor.missing,
            runout=self.sensor.runout,
            start_s=start_s,
        )
        if self.sensor.noise_v > 0:
            volts = volts + self.noise(round(start_s * rate_hz), len(volts))
        return volts


def truck_sensors() -> dict[str, Sensor]:
    """The test truck's sensors by place: its five wheels, no errors (``simulate``'s default)."""
    return {s.location: s for s in TRUCK_SENSORS}
