"""Trucks of one type drawn from the parameters' priors (the design's fleet).

The same rule as the realistic-truck benchmark (``benchmarks/calibrate_realistic_trucks.py``):
every parameter with a prior sd > 0 (``Parameter.sd``, relative; ``torsion params`` lists
them) except the vehicle mass (the load is a design case) is multiplied by ``1 + sd · g``, ``g``
a standard Gaussian truncated at ±``TRUNCATE_SD``; the four half-shafts share one draw. A truck
is the dictionary of those factors, applied on top of a design (a design variable's own
manufacturing spread therefore stays: a design is never tuned to exact values).
"""

from __future__ import annotations

import math

import numpy as np

TRUNCATE_SD = 2.0
HALFSHAFT_KEYS = (
    "rear_axle.left_halfshaft_stiffness",
    "rear_axle.right_halfshaft_stiffness",
    "middle_axle.left_halfshaft_stiffness",
    "middle_axle.right_halfshaft_stiffness",
)


def draw_factors(params, rng) -> dict[str, float]:
    """One truck: ``{key: factor}`` for every parameter with a prior sd > 0 (module doc)."""
    factors: dict[str, float] = {}
    shafts = None
    for p in params:
        sd = p.sd
        if not (math.isfinite(sd) and sd > 0) or p.key == "vehicle.mass":
            continue
        draw = float(np.clip(rng.normal(), -TRUNCATE_SD, TRUNCATE_SD))
        if p.key in HALFSHAFT_KEYS:
            shafts = draw if shafts is None else shafts
            draw = shafts
        factors[p.key] = 1.0 + sd * draw
    return factors


def draw_fleet(params, trucks: int, seed: int) -> list[dict[str, float]]:
    """``trucks`` trucks (reproducible with ``seed``)."""
    rng = np.random.default_rng(seed)
    return [draw_factors(params, rng) for _ in range(trucks)]
