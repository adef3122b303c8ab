"""The network's elements as components, one module per element type (SI units).

Each module (``shaft``, ``mesh``, ``rigid_gear``, ``clutch``, ``damper``, ``tyre``,
``ground_spring``, ``road``) holds its type's parameter schema and units, NumPy law,
linearisation, kernel slots, compiled law and energy, registered in
:mod:`torsion.model.elements.registry`. Laws cite the study's section ("the study": Adv. Mech.
Eng. 2024, doi:10.1177/16878132241263936) or the reconstruction
(shared/reference/model-reconstruction.md). Importing them loads no numba: the compiled laws
are compiled when the simulation first needs them (:mod:`torsion.model.elements.jit`).

The NumPy laws are importable from here under their former names.
"""

from __future__ import annotations

from .damper import (
    DamperCurve,
    damper_hysteresis,
    damper_spring_torque,
    damper_stiffness,
    hysteresis_loss_factor,
)
from .laws import (
    LOG2,
    maxwell_complex_stiffness,
    smooth_ramp,
    smooth_step,
    vehicle_equivalent_inertia,
)
from .shaft import cardan_speed_ratio
from .tyre import tyre_series_damping, tyre_torsional_stiffness

__all__ = [
    "LOG2",
    "DamperCurve",
    "cardan_speed_ratio",
    "damper_hysteresis",
    "damper_spring_torque",
    "damper_stiffness",
    "hysteresis_loss_factor",
    "maxwell_complex_stiffness",
    "smooth_ramp",
    "smooth_step",
    "tyre_series_damping",
    "tyre_torsional_stiffness",
    "vehicle_equivalent_inertia",
]
