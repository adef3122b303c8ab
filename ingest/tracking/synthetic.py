"""Analytic test runs whose tracking answer is known in closed form.

A run-up (or run-down) of the reference speed with order components whose amplitude follows a
resonance shape of known critical speed, peak and −3 dB width. Used by the tests and the
benchmark; also handy to try settings (frame length, bandwidth) on a known answer.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from torsion.ingest.types import Run

from .fluctuation import reference_angle_rev


@dataclass
class OrderComponent:
    """One order component ``a(rpm) cos(2π order angle_rev + phase(rpm))`` of a channel.

    With ``width_rpm`` the amplitude is a resonance: ``peak_rpm / sqrt(1 + u**2)`` and the phase
    ``phase_deg − atan(u)`` with ``u = 2 (rpm − critical_rpm) / width_rpm``; ``width_rpm`` is
    then exactly the −3 dB width (in the reference speed) and the phase turns by 90° through
    it, as a single-degree-of-freedom resonance does. Without ``width_rpm`` the amplitude is a
    constant ``peak_rpm``. Amplitudes are peak values in rpm.
    """

    order: float
    peak_rpm: float
    critical_rpm: float = 0.0
    width_rpm: float | None = None
    phase_deg: float = 0.0

    def amplitude_rpm(self, rpm: np.ndarray) -> np.ndarray:
        rpm = np.asarray(rpm, dtype=float)
        if self.width_rpm is None:
            return np.full_like(rpm, self.peak_rpm)
        u = 2.0 * (rpm - self.critical_rpm) / self.width_rpm
        return self.peak_rpm / np.sqrt(1.0 + u**2)

    def phase_rad(self, rpm: np.ndarray) -> np.ndarray:
        rpm = np.asarray(rpm, dtype=float)
        base = np.deg2rad(self.phase_deg)
        if self.width_rpm is None:
            return np.full_like(rpm, base)
        return base - np.arctan(2.0 * (rpm - self.critical_rpm) / self.width_rpm)


@dataclass
class SyntheticChannel:
    components: list[OrderComponent] = field(default_factory=list)
    noise_rms_rpm: float = 0.0
    ratio: float = 1.0  # shaft speed / reference speed (gear ratio seen by the channel)


def reference_profile_rpm(
    time_s: np.ndarray, start_rpm: float, end_rpm: float, duration_s: float
) -> np.ndarray:
    """A linear sweep of the reference speed from ``start_rpm`` to ``end_rpm`` in ``duration_s``."""
    return start_rpm + (end_rpm - start_rpm) * np.asarray(time_s) / duration_s


def swept_run(
    channels: dict[str, SyntheticChannel],
    start_rpm: float = 650.0,
    end_rpm: float = 2000.0,
    duration_s: float = 10.0,
    rate_hz: float = 4096.0,
    reference: str = "flywheel",
    seed: int = 0,
    name: str = "synthetic",
) -> Run:
    """A run whose reference sweeps linearly; each channel is ``ratio × reference + components``.

    The reference channel itself is included when named in ``channels`` (its components then
    ride on it) or added as the bare sweep otherwise. Components are phased against the angle
    of the bare sweep, 0 at the first sample (:func:`reference_angle_rev`).
    """
    n = round(duration_s * rate_hz)
    time_s = np.arange(n) / rate_hz
    base_rpm = reference_profile_rpm(time_s, start_rpm, end_rpm, duration_s)
    angle_rev = reference_angle_rev(base_rpm, rate_hz)
    rng = np.random.default_rng(seed)
    speeds: dict[str, np.ndarray] = {}
    all_channels = dict(channels)
    all_channels.setdefault(reference, SyntheticChannel())
    for channel_name, spec in all_channels.items():
        speed = spec.ratio * base_rpm
        for c in spec.components:
            phase = 2 * np.pi * c.order * angle_rev + c.phase_rad(base_rpm)
            speed = speed + c.amplitude_rpm(base_rpm) * np.cos(phase)
        if spec.noise_rms_rpm:
            speed = speed + rng.normal(0.0, spec.noise_rms_rpm, n)
        speeds[channel_name] = speed
    return Run(
        name=name,
        start_s=0.0,
        rate_hz=rate_hz,
        speeds_rpm=speeds,
        reference=reference,
        source="synthetic",
    )


def study_like_run(
    sweep_factor: float = 1.0, rate_hz: float = 4096.0, direction: str = "up", seed: int = 0
) -> Run:
    """A five-channel run shaped like the study's 10th-gear WOT run-up (Figures 8 and 9).

    650 → 2000 rpm in ``10 / sweep_factor`` s; gearbox input carries a 3rd-order resonance of
    71.9 rpm peak at 850 rpm (42.5 Hz), −3 dB width 120 rpm; the other shafts about a third of
    it; small 6th and 9th orders and a little noise. ``direction="down"`` mirrors it.
    """
    start, end = (650.0, 2000.0) if direction == "up" else (2000.0, 650.0)

    def resonant(peak: float, ratio: float, phase: float = 0.0) -> SyntheticChannel:
        return SyntheticChannel(
            components=[
                OrderComponent(3.0, peak, 850.0, 120.0, phase),
                OrderComponent(6.0, 0.05 * peak),
                OrderComponent(9.0, 0.02 * peak),
            ],
            noise_rms_rpm=0.2,
            ratio=ratio,
        )

    channels = {
        "flywheel": SyntheticChannel([OrderComponent(3.0, 6.0), OrderComponent(6.0, 2.0)], 0.1),
        "gearbox_input": resonant(71.9, 1.0, 30.0),
        "gearbox_output": resonant(24.1, 1.0 / 3.0, 40.0),
        "middle_axle": resonant(25.0, 1.0 / 3.0, 45.0),
        "rear_axle": resonant(25.9, 1.0 / 3.0, 50.0),
    }
    return swept_run(
        channels, start, end, 10.0 / sweep_factor, rate_hz, "flywheel", seed, "study_like"
    )
