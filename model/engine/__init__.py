"""Engine excitation of the 16-DOF powertrain model: gas, reciprocating inertia and friction torque.

A small package: :mod:`.parameters` (the parameter table, one key table, defaults from the
preset), :mod:`.kinematics` (crank slider, reciprocating inertia), :mod:`.combustion` (Wiebe heat
release, single-zone pressure, gas torque, full-load calibration), :mod:`.friction`,
:mod:`.pressure_table` (a measured pressure table), :mod:`.torque` (NumPy reference sums) and
:mod:`.kernel` (precomputed tables, the compiled torque). Every public name is importable from
``torsion.model.engine``.

The study's engine is a six-cylinder four-stroke heavy-duty diesel (firing order 1-5-3-6-2-4,
120 deg crank-angle firing interval), crank radius 77.5 mm, con-rod 269.8 mm, bore 123 mm,
reciprocating mass 5.3 kg per cylinder (paper.txt, "Transient model of engine excitation";
Appendix 1 rows 15-18). The paper's equations were lost; this module follows the reconstruction
(``model-reconstruction.md`` section 5, defaults section 6):

* crank-slider kinematics x(phi), dx/dphi, d2x/dphi2 (Heywood 1988, section 2.2, eq. 2.3);
* cylinder pressure from a single-zone first-law model with a Wiebe heat release (Heywood 1988,
  sections 9.2.2 and 10.3, eqs. 9.23 and 10.8), motored when the throttle is 0;
  or, alternatively, a user-supplied pressure table (:func:`load_pressure_table`);
* gas torque (p - p_cc) A_p dx/dphi per cylinder;
* reciprocating inertia torque -m_rec (omega^2 x'' + alpha x') x' per cylinder;
* friction torque in the component form of Rezeka & Henein (1984);
* the sums on the two crank sections: cylinders 1-3 on the front crank inertia J1, 4-6 on the
  rear section J2 (reconstruction section 1.1 and 1.2).

Sign convention: all torques act on the crankshaft, positive in the direction of rotation. The
crank angle ``theta`` is the angle of cylinder 1 from its firing TDC; cylinder i sits at
phi_i = theta - psi_i with psi_i its firing delay (0, 120, ..., 600 deg in firing order). One
four-stroke cycle is 4 pi rad (720 deg). Cylinder-local angles are wrapped to [-360, 360) deg,
negative before firing TDC (crank angle ATDC).

Load. The throttle scales the charge: at throttle 0 the cylinders are motored at the motored
intake pressure with no fuel; at throttle 1 the intake (boost) pressure and the heat release are
those calibrated at build time so that the mean brake torque follows the full-load curve; in
between both scale linearly, so that the cylinder pressure is
``p = p_motored + throttle * (p_WOT - p_motored)`` exactly (reconstruction section 5, "throttle
blending"; the single-zone model is linear in charge and heat). The mean brake torque at throttle
theta is therefore ``T_motored + theta * (T_full_load - T_motored)`` with ``T_motored`` the
(negative) motoring torque.

Two evaluation paths:

* a NumPy reference (:func:`engine_torque_reference`, :func:`mean_brake_torque`,
  :func:`engine_order_torques`) that evaluates the model at the exact angles;
* a compiled kernel for the time-domain right-hand side: :func:`build_engine_tables` precomputes
  the gas and gas-load friction torque of each crank section over a 720 deg x speed x load grid and
  the kinematic shape functions; :func:`engine_torque` (numba, ``cache=True``) interpolates them
  without allocating.

References
----------
Heywood, J. B. (1988). *Internal Combustion Engine Fundamentals*. McGraw-Hill. Section 2.2
(crank-slider geometry, eq. 2.3-2.6), section 9.2.2 (Wiebe function, eq. 9.23), section 10.3
(single-zone first-law heat release, eq. 10.8), section 13.6 (engine friction, FMEP levels).
Rezeka, S. F., Henein, N. A. (1984). A new approach to evaluate instantaneous friction and its
components in internal combustion engines. SAE Technical Paper 840179.
The study (Adv. Mech. Eng. 2024, doi:10.1177/16878132241263936): "Nonlinear modeling of
heavy-duty vehicle powertrain system", "Transient model of engine excitation"; Appendix 1.
The reconstruction of its lost equations (``model-reconstruction.md``): sections 1.2, 5 and 6.
"""

from __future__ import annotations

from .combustion import (
    cylinder_pressure,
    full_load_charge,
    full_load_torque,
    gas_torque,
    heat_per_intake_pressure,
    operating_charge,
    wiebe_burn_rate,
    wiebe_burned_fraction,
)
from .friction import (
    crank_friction_torque,
    piston_friction_torque,
)
from .kernel import (
    EngineTables,
    build_engine_tables,
    engine_reciprocating_inertia,
    engine_torque,
    idle_governor_load,
)
from .kinematics import (
    cylinder_phases,
    cylinder_volume,
    front_cylinder_mask,
    piston_acceleration_factor,
    piston_displacement,
    piston_velocity_factor,
    reciprocating_inertia_torque,
    wrap_cycle_angle,
)
from .parameters import (
    KEYS,
    EngineParameters,
)
from .pressure_table import (
    PressureTable,
    PressureTableError,
    load_pressure_table,
    table_pressure,
)
from .torque import (
    engine_order_torques,
    engine_torque_components,
    engine_torque_reference,
    mean_brake_torque,
)

__all__ = [
    "KEYS",
    "EngineParameters",
    "EngineTables",
    "PressureTable",
    "PressureTableError",
    "build_engine_tables",
    "crank_friction_torque",
    "cylinder_phases",
    "cylinder_pressure",
    "cylinder_volume",
    "engine_order_torques",
    "engine_reciprocating_inertia",
    "engine_torque",
    "engine_torque_components",
    "engine_torque_reference",
    "front_cylinder_mask",
    "full_load_charge",
    "full_load_torque",
    "gas_torque",
    "heat_per_intake_pressure",
    "idle_governor_load",
    "load_pressure_table",
    "mean_brake_torque",
    "operating_charge",
    "piston_acceleration_factor",
    "piston_displacement",
    "piston_friction_torque",
    "piston_velocity_factor",
    "reciprocating_inertia_torque",
    "table_pressure",
    "wiebe_burn_rate",
    "wiebe_burned_fraction",
    "wrap_cycle_angle",
]
