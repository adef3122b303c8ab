"""Per-case fits: each case alone, with the free parameters its targets determine."""

from __future__ import annotations

import math
import time

import numpy as np

from .free import pretty_unit
from .objective import Objective, identifiable, uncertainty
from .optimizers import optimise


def fit_case_task(task) -> dict:
    """One per-case fit (runs in a worker): the identifiable subset, fitted with ``method``."""
    base, free, model, method, seed, options, start = task
    started = time.perf_counter()
    probe = Objective(base, free, [model])
    before = probe.predictions(probe.z0)
    keep = identifiable(probe)
    result = {
        "case": model.case.name,
        "method": method,
        "before": before.tolist(),
        "cost_before": float(np.sum(probe.residuals_from(before, probe.z0) ** 2)),
    }
    if not keep:
        result.update(
            free={},
            after=before.tolist(),
            cost=result["cost_before"],
            evaluations=probe.evaluations,
            iterations=0,
            history=[],
            message="no free parameter is determined by this case's targets",
            elapsed_s=time.perf_counter() - started,
        )
        return result
    sub_free = [free[j] for j in keep]
    obj = Objective(base, sub_free, [model])
    if start:  # warm: from the joint solution of the corrected surrogate
        z = np.array([start.get(f.name, f.initial) for f in sub_free]) / obj.reference
        obj.z0 = np.clip(z, obj.lower, obj.upper)
    outcome = optimise(obj, method, seed, options)
    unc = uncertainty(obj, outcome.z)
    after = obj.predictions(outcome.z)
    values = obj.values(outcome.z)
    result.update(
        free={
            f.name: {
                "initial": f.initial,
                "value": float(values[j]),
                "stderr": finite_or_none(unc["stderr"][j]),
                "unit": pretty_unit(f.si_unit) if f.kind == "value" else "factor",
                "at_bound": _at_bound(f, float(values[j])),
            }
            for j, f in enumerate(sub_free)
        },
        after=after.tolist(),
        cost=float(outcome.cost),
        evaluations=probe.evaluations + obj.evaluations,
        iterations=outcome.iterations,
        history=[
            {**h, "values": (np.array(h["z"]) * obj.reference).tolist()} for h in outcome.history
        ],
        message=outcome.message,
        elapsed_s=time.perf_counter() - started,
    )
    return result


def _at_bound(f, value: float) -> bool:
    return math.isclose(value, f.lower, rel_tol=1e-6) or math.isclose(value, f.upper, rel_tol=1e-6)


def finite_or_none(value):
    value = float(value)
    return value if math.isfinite(value) else None
