"""Crank-slider kinematics and the reciprocating inertia torque (Heywood 1988, section 2.2)."""

from __future__ import annotations

import math

import numpy as np

from .parameters import _CYCLE, EngineParameters

# ---------------------------------------------------------------------------------------------
# Crank-slider kinematics (Heywood 1988, section 2.2, eq. 2.3)
# ---------------------------------------------------------------------------------------------
# The reference torque evaluates the same kinematic factors of the same angle grid again and
# again (a cycle of 2880 angles x 6 cylinders, four times per mean brake torque, a few mean
# brake torques per run's initial state): the last few large grids are remembered, keyed by
# their exact bytes, and a copy handed out (bit for bit what the formula gives).
_MEMO: dict = {}
_MEMO_SIZE = 12
_MEMO_MIN = 512  # smaller arrays are computed (hashing would cost more than it saves)
_MEMO_MAX = 65536  # and larger ones too (bounded memory: at most ~12 MB remembered)


def _memo(kind, phi, r, l_rod, compute):
    if not _MEMO_MIN <= phi.size <= _MEMO_MAX:
        return compute(phi, r, l_rod)
    key = (kind, float(r), float(l_rod), phi.shape, phi.tobytes())
    found = _MEMO.get(key)
    if found is None:
        found = compute(phi, r, l_rod)
        if len(_MEMO) >= _MEMO_SIZE:
            _MEMO.pop(next(iter(_MEMO)), None)
        _MEMO[key] = found
    return found.copy()


def _displacement(phi, crank_radius_m, conrod_length_m):
    lam = crank_radius_m / conrod_length_m
    root = np.sqrt(1.0 - (lam * np.sin(phi)) ** 2)
    return crank_radius_m * (1.0 - np.cos(phi)) + conrod_length_m * (1.0 - root)


def _velocity_factor(phi, crank_radius_m, conrod_length_m):
    lam = crank_radius_m / conrod_length_m
    s, c = np.sin(phi), np.cos(phi)
    root = np.sqrt(1.0 - (lam * s) ** 2)
    return crank_radius_m * (s + lam * s * c / root)


def _acceleration_factor(phi, crank_radius_m, conrod_length_m):
    lam = crank_radius_m / conrod_length_m
    s, c = np.sin(phi), np.cos(phi)
    root = np.sqrt(1.0 - (lam * s) ** 2)
    return crank_radius_m * (c + lam * np.cos(2.0 * phi) / root + lam**3 * (s * c) ** 2 / root**3)


def piston_displacement(crank_angle, crank_radius_m, conrod_length_m):
    """Piston displacement from TDC, x(phi) = r(1 - cos phi) + l(1 - sqrt(1 - lambda^2 sin^2 phi)).

    Parameters
    ----------
    crank_angle : array_like
        Crank angle of the cylinder from its TDC, phi [rad].
    crank_radius_m : float
        Crank radius r [m].
    conrod_length_m : float
        Connecting-rod length l [m].

    Returns
    -------
    numpy.ndarray
        Displacement x [m] (0 at TDC, 2 r at BDC).

    References
    ----------
    Heywood (1988), eq. 2.3 (s = a cos(theta) + sqrt(l^2 - a^2 sin^2 theta), x = l + a - s);
    reconstruction section 5.
    """
    phi = np.asarray(crank_angle, dtype=float)
    return _memo("x", phi, crank_radius_m, conrod_length_m, _displacement)


def piston_velocity_factor(crank_angle, crank_radius_m, conrod_length_m):
    """Kinematic velocity factor dx/dphi = r[sin phi + lambda sin phi cos phi / sqrt(1 - lambda^2 sin^2 phi)].

    The piston velocity is U_p = omega dx/dphi; dx/dphi is also the lever arm of the gas force
    about the crank axis (virtual work), so a force F along the bore gives the torque F dx/dphi.

    Parameters
    ----------
    crank_angle : array_like
        Crank angle phi [rad].
    crank_radius_m, conrod_length_m : float
        Crank radius r and con-rod length l [m].

    Returns
    -------
    numpy.ndarray
        dx/dphi [m/rad].

    References
    ----------
    Heywood (1988), eq. 2.6 (derivative of eq. 2.3); reconstruction section 5.
    """  # noqa: E501
    phi = np.asarray(crank_angle, dtype=float)
    return _memo("x1", phi, crank_radius_m, conrod_length_m, _velocity_factor)


def piston_acceleration_factor(crank_angle, crank_radius_m, conrod_length_m):
    """Kinematic acceleration factor d2x/dphi2 of the crank slider.

    d2x/dphi2 = r[cos phi + lambda cos 2phi / R + lambda^3 sin^2 phi cos^2 phi / R^3], with
    R = sqrt(1 - lambda^2 sin^2 phi). Piston acceleration a_p = omega^2 x'' + alpha x'.

    Parameters
    ----------
    crank_angle : array_like
        Crank angle phi [rad].
    crank_radius_m, conrod_length_m : float
        Crank radius r and con-rod length l [m].

    Returns
    -------
    numpy.ndarray
        d2x/dphi2 [m/rad^2].

    References
    ----------
    Derivative of Heywood (1988) eq. 2.6; reconstruction section 5.
    """
    phi = np.asarray(crank_angle, dtype=float)
    return _memo("x2", phi, crank_radius_m, conrod_length_m, _acceleration_factor)


def cylinder_volume(crank_angle, engine: EngineParameters):
    """Cylinder volume V(phi) = V_c + A_p x(phi) [m^3].

    Parameters
    ----------
    crank_angle : array_like
        Crank angle from TDC, phi [rad].
    engine : EngineParameters
        Geometry (bore, crank radius, con-rod, compression ratio).

    References
    ----------
    Heywood (1988), eq. 2.4.
    """
    x = piston_displacement(crank_angle, engine.crank_radius_m, engine.conrod_length_m)
    return engine.clearance_volume_m3 + engine.piston_area_m2 * x


def wrap_cycle_angle(crank_angle):
    """Wrap crank angles to one four-stroke cycle, [-2 pi, 2 pi) rad (-360..360 deg ATDC)."""
    phi = np.asarray(crank_angle, dtype=float)
    return np.mod(phi + 2.0 * math.pi, _CYCLE) - 2.0 * math.pi


def cylinder_phases(engine: EngineParameters) -> np.ndarray:
    """Firing delay psi_i of each cylinder (index i = cylinder number - 1) [rad].

    Cylinders fire at equal intervals of 4 pi / cylinders in firing order: with 1-5-3-6-2-4,
    psi = 0, 480, 240, 600, 120, 360 deg for cylinders 1..6. The cylinder-local angle is
    phi_i = theta - psi_i.
    """
    phases = np.empty(engine.cylinders)
    interval = _CYCLE / engine.cylinders
    for position, cylinder in enumerate(engine.firing_order):
        phases[cylinder - 1] = position * interval
    return phases


def front_cylinder_mask(engine: EngineParameters) -> np.ndarray:
    """Boolean mask of the cylinders acting on the front crank inertia J1 (cylinders 1..n_front)."""
    return np.arange(1, engine.cylinders + 1) <= engine.cylinders_front


def reciprocating_inertia_torque(crank_angle, omega_rad_s, alpha_rad_s2, engine: EngineParameters):
    """Inertia torque of one cylinder's reciprocating mass T_j = -m_rec (omega^2 x'' + alpha x') x' [N m].

    It equals -d/dt(J_rec omega)/... in Lagrange form, -J_rec(phi) alpha - (1/2) dJ_rec/dphi
    omega^2 with J_rec = m_rec x'^2, so it is energy-consistent. Summed over six cylinders at
    120 deg crank spacing, orders 1, 2, 4, 5 cancel and the 3rd order is 0.0425 omega^2 N m for
    the study's engine (reconstruction section 5).

    Parameters
    ----------
    crank_angle : array_like
        Cylinder-local crank angle phi [rad].
    omega_rad_s : array_like
        Crank angular speed omega [rad/s].
    alpha_rad_s2 : array_like
        Crank angular acceleration alpha [rad/s^2].
    engine : EngineParameters
        Crank radius, con-rod length, reciprocating mass.

    References
    ----------
    Reconstruction section 5 (T_j,i); Heywood (1988), section 2.2.
    """  # noqa: E501
    r, l_rod = engine.crank_radius_m, engine.conrod_length_m
    x1 = piston_velocity_factor(crank_angle, r, l_rod)
    x2 = piston_acceleration_factor(crank_angle, r, l_rod)
    omega = np.asarray(omega_rad_s, dtype=float)
    return -engine.reciprocating_mass_kg * (omega**2 * x2 + np.asarray(alpha_rad_s2) * x1) * x1
