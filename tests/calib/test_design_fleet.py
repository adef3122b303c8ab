"""The design's fleet and its statistics, without simulation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from torsion.calib.design_fleet import HALFSHAFT_KEYS, TRUNCATE_SD, draw_fleet
from torsion.calib.design_objective import aggregate, scaled
from torsion.model.params import load_parameters


def test_fleet_draws_every_prior_within_its_truncation():
    base = load_parameters()
    fleet = draw_fleet(base, 20, seed=3)
    assert fleet == draw_fleet(base, 20, seed=3)  # reproducible
    with_sd = {p.key: p.sd for p in base if math.isfinite(p.sd) and p.sd > 0}
    with_sd.pop("vehicle.mass", None)
    for truck in fleet:
        assert set(truck) == set(with_sd)
        for key, factor in truck.items():
            assert abs(factor - 1.0) <= TRUNCATE_SD * with_sd[key] + 1e-12
        assert len({truck[k] for k in HALFSHAFT_KEYS if k in truck}) == 1
    # the draws spread like the priors: the damper stiffness's sample sd near its prior sd
    k = np.array([t["damper.main_stiffness"] for t in draw_fleet(base, 400, seed=4)])
    assert np.std(k) == pytest.approx(with_sd["damper.main_stiffness"], rel=0.2)
    truck = fleet[0]
    moved = scaled(base, truck)
    assert moved.value("damper.main_stiffness") == pytest.approx(
        base.value("damper.main_stiffness") * truck["damper.main_stiffness"]
    )


def test_aggregate_over_trucks_and_cases():
    rng = np.random.default_rng(0)
    runs = [
        {
            "peak": p,
            "rms": r,
            "frequency": 40.0,
            "critical": 800.0,
            "twist": t,
            "stop": s,
            "slip": -0.2,
        }
        for p, r, t, s in zip(
            rng.uniform(30, 60, 10),
            rng.uniform(10, 20, 10),
            rng.uniform(9, 11, 10),
            rng.uniform(-0.2, 0.01, 10),
            strict=True,
        )
    ]
    # two cases of five trucks each
    out = aggregate(runs, 5, [1.0, 3.0], "worst", "p90", -0.1)
    p90 = [np.percentile([r["peak"] for r in runs[i : i + 5]], 90) for i in (0, 5)]
    assert out["peak"] == pytest.approx(max(p90))
    assert out["stop"] == pytest.approx(max(r["stop"] for r in runs))
    weighted = aggregate(runs, 5, [1.0, 3.0], "weighted", "mean", -0.1)
    means = [np.mean([r["peak"] for r in runs[i : i + 5]]) for i in (0, 5)]
    assert weighted["peak"] == pytest.approx((means[0] + 3.0 * means[1]) / 4.0)
    assert weighted["fleet_peaks"] == [r["peak"] for r in runs[:5]]
