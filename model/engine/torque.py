"""Engine torque on the two crank sections, NumPy reference: components, mean brake torque,
order torques."""

from __future__ import annotations

import numpy as np

from .combustion import cylinder_pressure, gas_torque, operating_charge
from .friction import crank_friction_torque, piston_friction_torque
from .kinematics import (
    cylinder_phases,
    front_cylinder_mask,
    reciprocating_inertia_torque,
    wrap_cycle_angle,
)
from .parameters import _CYCLE, EngineParameters
from .pressure_table import table_pressure


# ---------------------------------------------------------------------------------------------
# Engine torque on the two crank sections (NumPy reference)
# ---------------------------------------------------------------------------------------------
def _cylinder_pressures(phi, speed, throttle, engine, pressure_table):
    """Pressures at cylinder-local angles phi (..., cylinders), speed/throttle shaped (...)."""
    if pressure_table is None:
        p_int, heat = operating_charge(speed, throttle, engine)
        return cylinder_pressure(phi, p_int[..., None], heat[..., None], engine)
    return table_pressure(
        phi, np.asarray(speed)[..., None], np.asarray(throttle)[..., None], pressure_table
    )


def engine_torque_components(
    theta_rad, omega_rad_s, alpha_rad_s2, throttle, engine: EngineParameters, pressure_table=None
):
    """Gas, reciprocating-inertia and friction torque on the front and rear crank sections (NumPy).

    Parameters
    ----------
    theta_rad : array_like
        Crank angle of cylinder 1 from its firing TDC [rad].
    omega_rad_s, alpha_rad_s2 : array_like
        Crank speed [rad/s] and acceleration [rad/s^2], broadcast with theta.
    throttle : array_like
        Throttle / load fraction [-] (0 motored, 1 full load).
    engine : EngineParameters
        Engine model.
    pressure_table : PressureTable, optional
        Use this measured pressure instead of the Wiebe model.

    Returns
    -------
    dict
        ``gas``, ``inertia``, ``friction``: each a (front, rear) pair of arrays [N m]. The crank
        friction (bearings, valve train, auxiliaries) is split by the cylinder count of each
        section.
    """
    theta, omega, alpha, thr = np.broadcast_arrays(
        *(np.asarray(v, dtype=float) for v in (theta_rad, omega_rad_s, alpha_rad_s2, throttle))
    )
    phi = wrap_cycle_angle(theta[..., None] - cylinder_phases(engine))
    pressure = _cylinder_pressures(phi, omega, thr, engine, pressure_table)
    gas = gas_torque(phi, pressure, engine)
    inertia = reciprocating_inertia_torque(phi, omega[..., None], alpha[..., None], engine)
    friction = piston_friction_torque(phi, omega[..., None], pressure, engine)
    front = front_cylinder_mask(engine)
    share = engine.cylinders_front / engine.cylinders
    crank = crank_friction_torque(omega, engine)
    return {
        "gas": (gas[..., front].sum(-1), gas[..., ~front].sum(-1)),
        "inertia": (inertia[..., front].sum(-1), inertia[..., ~front].sum(-1)),
        "friction": (
            friction[..., front].sum(-1) + share * crank,
            friction[..., ~front].sum(-1) + (1.0 - share) * crank,
        ),
    }


def engine_torque_reference(
    theta_rad, omega_rad_s, alpha_rad_s2, throttle, engine: EngineParameters, pressure_table=None
):
    """Total engine torque on the front (J1) and rear (J2) crank sections, NumPy reference [N m].

    T_section = sum over its cylinders of (T_gas + T_inertia + T_piston friction) + its share of
    the crank friction (reconstruction section 5: T_e = sum_i (T_g,i + T_j,i) - T_f). Same
    arguments as :func:`engine_torque_components`; returns ``(front, rear)``.
    """
    parts = engine_torque_components(
        theta_rad, omega_rad_s, alpha_rad_s2, throttle, engine, pressure_table
    )
    front = parts["gas"][0] + parts["inertia"][0] + parts["friction"][0]
    rear = parts["gas"][1] + parts["inertia"][1] + parts["friction"][1]
    return front, rear


def _cycle_angles(samples):
    return _CYCLE * np.arange(samples) / samples


def mean_brake_torque(
    speed_rad_s, throttle, engine: EngineParameters, pressure_table=None, samples=2880
):
    """Cycle-mean brake torque of the whole engine at steady speed [N m].

    The mean over one 720 deg cycle of the total torque (gas + inertia + friction; the inertia
    mean is zero at constant speed), evaluated on ``samples`` equally spaced crank angles.

    Parameters
    ----------
    speed_rad_s : array_like
        Engine speed [rad/s] (vectorised).
    throttle : array_like
        Throttle / load fraction [-].
    engine : EngineParameters
        Engine model.
    pressure_table : PressureTable, optional
        Measured pressure instead of the Wiebe model.
    samples : int
        Crank angles per cycle (2880 = 0.25 deg).

    Returns
    -------
    numpy.ndarray
        Mean brake torque [N m]; at throttle 1 with the Wiebe model, the full-load curve.
    """
    speed, thr = np.broadcast_arrays(np.asarray(speed_rad_s, float), np.asarray(throttle, float))
    theta = _cycle_angles(samples)
    front, rear = engine_torque_reference(
        theta, speed[..., None], 0.0, thr[..., None], engine, pressure_table
    )
    return (front + rear).mean(-1)


def engine_order_torques(
    speed_rad_s,
    throttle,
    engine: EngineParameters,
    orders=(3, 6, 9),
    pressure_table=None,
    samples=2880,
):
    """Complex engine-order harmonics of the excitation torque on each crank section (peak, N m).

    The torque (gas + reciprocating inertia; friction only as its mean, which does not enter
    the harmonics) over one cycle at steady speed (alpha = 0) is Fourier analysed in the crank
    angle of cylinder 1:

        T_section(theta) = T_mean + sum_k Re(C_k exp(i k theta)),   k = order per revolution,

    so |C_k| is the peak amplitude and arg C_k the phase relative to cylinder 1's firing TDC.
    Half orders (1.5, 4.5) are available since the cycle spans two revolutions.

    Parameters
    ----------
    speed_rad_s : array_like
        Engine speed [rad/s] (vectorised).
    throttle : array_like
        Throttle / load fraction [-].
    engine : EngineParameters
        Engine model.
    orders : sequence of float
        Engine orders (multiples of 0.5).
    pressure_table : PressureTable, optional
        Measured pressure instead of the Wiebe model.
    samples : int
        Crank angles per cycle for the FFT (2880 = 0.25 deg).

    Returns
    -------
    dict
        ``{order: (C_front, C_rear)}``, complex arrays shaped like the broadcast speed/throttle
        [N m peak].
    """
    speed, thr = np.broadcast_arrays(np.asarray(speed_rad_s, float), np.asarray(throttle, float))
    theta = _cycle_angles(samples)
    parts = engine_torque_components(
        theta, speed[..., None], 0.0, thr[..., None], engine, pressure_table
    )
    result = {}
    spectra = [
        np.fft.rfft(parts["gas"][s] + parts["inertia"][s], axis=-1) * 2.0 / samples for s in (0, 1)
    ]
    for order in orders:
        harmonic = 2.0 * float(order)
        if abs(harmonic - round(harmonic)) > 1e-9 or harmonic <= 0 or harmonic >= samples / 2:
            raise ValueError(
                f"engine order {order} must be a positive multiple of 0.5 below {samples / 4:g}"
            )
        n = round(harmonic)
        result[order] = (spectra[0][..., n], spectra[1][..., n])
    return result
