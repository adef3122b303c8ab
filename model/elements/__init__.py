"""Physical laws of the network's elements, as small documented functions (SI units).

Each function cites the study's section ("the study": Adv. Mech. Eng. 2024,
doi:10.1177/16878132241263936) or the reconstruction (shared/reference/model-reconstruction.md).
They are plain numpy/math so that the linear model differentiates them at an operating point and
the compiled nonlinear kernel uses the same laws.
"""

from __future__ import annotations

import math

import numpy as np

LOG2 = math.log(2.0)


def smooth_step(x, sharpness):
    """tanh-smoothed unit step ½(1 + tanh(σx)); the study's smoothing of stage transitions."""
    return 0.5 * (1.0 + np.tanh(sharpness * x))


def smooth_ramp(x, sharpness):
    """Integral of :func:`smooth_step`: ½(x + ln cosh(σx)/σ), a smoothed max(x, 0).

    ``ln cosh z`` is written as ``|z| + ln(1 + e^{-2|z|}) − ln 2`` so it never overflows.
    """
    z = np.abs(sharpness * x)
    return 0.5 * (x + (z + np.log1p(np.exp(-2.0 * z)) - LOG2) / sharpness)


def damper_spring_torque(
    twist, k_pre, k_main, k_stop, drive_pre, drive_stop, coast_pre, coast_stop, sharpness
):
    """Spring torque [N m] of the staged clutch damper at ``twist`` [rad] (disc minus hub).

    Study, section "Clutch model" (Figure 4): pre-stage stiffness ``k_pre`` between
    −``coast_pre`` and +``drive_pre``, main stage up to +``drive_stop`` / −``coast_stop``, then the
    spacer-pin stage ``k_stop`` (the gearbox input shaft). Angles are magnitudes [rad]; stiffness
    N m/rad. Transitions are tanh-smoothed with ``sharpness`` [1/rad], so the torque is the
    integral of a smoothed piecewise-constant stiffness (:func:`damper_stiffness`).
    """
    d1 = k_main - k_pre
    d2 = k_stop - k_main
    return (
        k_pre * twist
        + d1
        * (smooth_ramp(twist - drive_pre, sharpness) - smooth_ramp(-twist - coast_pre, sharpness))
        + d2
        * (smooth_ramp(twist - drive_stop, sharpness) - smooth_ramp(-twist - coast_stop, sharpness))
    )


def damper_stiffness(
    twist, k_pre, k_main, k_stop, drive_pre, drive_stop, coast_pre, coast_stop, sharpness
):
    """Tangent stiffness d(torque)/d(twist) [N m/rad] of :func:`damper_spring_torque`."""
    d1 = k_main - k_pre
    d2 = k_stop - k_main
    return (
        k_pre
        + d1
        * (smooth_step(twist - drive_pre, sharpness) + smooth_step(-twist - coast_pre, sharpness))
        + d2
        * (smooth_step(twist - drive_stop, sharpness) + smooth_step(-twist - coast_stop, sharpness))
    )


def damper_hysteresis(
    twist, h_pre, h_main, h_stop, drive_pre, drive_stop, coast_pre, coast_stop, sharpness
):
    """Hysteresis torque [N m] (loop height: twice the friction torque) at ``twist``."""
    return (
        h_pre
        + (h_main - h_pre)
        * (smooth_step(twist - drive_pre, sharpness) + smooth_step(-twist - coast_pre, sharpness))
        + (h_stop - h_main)
        * (smooth_step(twist - drive_stop, sharpness) + smooth_step(-twist - coast_stop, sharpness))
    )


def hysteresis_loss_factor(hysteresis, stiffness, amplitude):
    """Equivalent loss factor of Coulomb friction ``hysteresis``/2 beside a spring.

    Harmonic balance of a friction torque T_f = H/2 over a cycle of twist amplitude A dissipates
    4 T_f A; a hysteretic spring with loss factor η dissipates π η k A²; so η = 4 T_f/(π k A)
    (e.g. Den Hartog, "Forced vibrations with combined Coulomb and viscous friction", 1931).
    """
    return 4.0 * (0.5 * hysteresis) / (math.pi * stiffness * amplitude)


def tyre_torsional_stiffness(slip_stiffness, relaxation_length, radius, coordinate_ratio):
    """Spring limit [N m/rad] of the relaxation-length tyre, referred to the network coordinate.

    Reconstruction 1.3 / 6: the tyre force F = C_κ u/σ builds up over the relaxation length σ
    (u̇ = r ω_w − v − |v| u/σ). Linearised, it is a spring C_κ/σ [N/m] at the wheel radius r in
    series with a damper C_κ/|v|; referred to a coordinate turning ``coordinate_ratio`` times
    faster than the wheel (the pinion, i0): k_t = C_κ r² /(σ i0²).
    """
    return slip_stiffness * radius**2 / (relaxation_length * coordinate_ratio**2)


def tyre_series_damping(slip_stiffness, radius, coordinate_ratio, vehicle_speed):
    """Series (Maxwell) damping [N m s/rad] of the linearised tyre at ``vehicle_speed`` [m/s].

    c_t = C_κ r²/(|v| i0²): infinite at standstill (the tyre is then a pure spring).
    """
    if vehicle_speed <= 0.0:
        return math.inf
    return slip_stiffness * radius**2 / (vehicle_speed * coordinate_ratio**2)


def maxwell_complex_stiffness(stiffness, series_damping, omega):
    """Complex stiffness k·iωc/(k + iωc) of a spring in series with a damper at ``omega``."""
    if math.isinf(series_damping):
        return complex(stiffness)
    z = 1j * omega * series_damping
    return stiffness * z / (stiffness + z)


def cardan_speed_ratio(angle_in, joint_angle):
    """ω_out/ω_in of a single cardan joint with bending angle β at input angle φ.

    ω_out/ω_in = cos β / (1 − sin²β cos²φ): a second-order ripple of amplitude ≈ β²/2 (study,
    "Cardan joint model"; reconstruction 6).
    """
    s = math.sin(joint_angle)
    return math.cos(joint_angle) / (1.0 - s * s * np.cos(angle_in) ** 2)


def vehicle_equivalent_inertia(mass, radius, coordinate_ratio):
    """Vehicle mass as a rotational inertia at a coordinate ``coordinate_ratio`` × wheel speed."""
    return mass * radius**2 / coordinate_ratio**2
