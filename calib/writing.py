"""What a calibration writes: ``calibration.json`` (through :class:`calib.result.
CalibrationResult`), ``parameters.toml``, ``cases.csv`` / ``.parquet`` and ``convergence.csv``,
from a :class:`calib.campaign.CalibrationRun`; and the labels and quality block they carry."""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np

from .diagnostics import assess
from .free import FreeParameter, key_values, pretty_unit
from .predict import case_conditions
from .result import CASE_KEYS, CalibrationResult

CASE_COLUMNS = [
    *CASE_KEYS,
    "target",
    "sigma",
    "before",
    "after",
    "residual_before",
    "residual_after",
    "case_fit",
    "residual_case_fit",
    "case_free",
    "source",
]


def format_value(free, name, value) -> str:
    for f in free:
        if f.name == name:
            if f.kind == "scale":
                return f"×{value:.4g}"
            return f"{f.to_display(value):.5g} {f.unit}"
    return f"{value:.5g}"


def history_rows(objective, history: list[dict]) -> list[dict]:
    return [
        {
            "iteration": h["iteration"],
            "evaluations": h["evaluations"],
            "cost": h["cost"],
            "values": (np.array(h["z"]) * objective.reference).tolist(),
        }
        for h in history
    ]


def _observation_rows(run) -> list[dict]:
    models, before = run.models, run.before
    joint = run.joint
    after = np.array(joint["after"]) if joint else np.full(len(before), np.nan)
    rows, k = [], 0
    for model in models:
        fit = run.case_fits.get(model.case.name)
        case_after = fit["after"] if fit else [math.nan] * len(model.observations)
        spread = (
            np.sqrt(np.sum(model.noise**2, axis=1))
            if model.noise is not None
            else np.zeros(len(model.observations))
        )
        for i, o in enumerate(model.observations):
            c = model.case
            sigma_total = math.hypot(o.sigma, float(spread[i]))
            row = {
                "case": c.name,
                "gear": c.gear,
                "load": c.load,
                "load_kg": c.load_kg,
                "throttle": c.throttle,
                "quantity": o.quantity,
                "mode": o.mode,
                "location": o.location,
                "order": o.order,
                "unit": o.unit,
                "target": o.value,
                "sigma": o.sigma,
                "before": float(before[k]),
                "after": float(after[k]),
                "residual_before": (float(before[k]) - o.value) / o.sigma,
                "residual_after": (float(after[k]) - o.value) / o.sigma,
                "case_fit": float(case_after[i]),
                "residual_case_fit": (float(case_after[i]) - o.value) / o.sigma,
                "case_free": ";".join(fit["free"]) if fit else "",
                "source": o.source,
                "sigma_parts": o.sigma_parts,
                "derived": o.derived,
                "sensor_note": o.sensor_note,
                "label": target_label(
                    {
                        "quantity": o.quantity,
                        "mode": o.mode,
                        "order": o.order,
                        "location": o.location,
                    }
                ),
                "sigma_total": sigma_total,
                "residual_total": (float(after[k]) - o.value) / sigma_total,
            }
            rows.append(row)
            k += 1
    return rows


def _json_cases(rows: list[dict]) -> list[dict]:
    out = []
    for r in rows:
        entry = {
            k: r[k]
            for k in ("case", "gear", "load", "load_kg", "throttle", "quantity", "mode", "order")
        }
        if r["location"]:
            entry["location"] = r["location"]
        suffix = {"Hz": "hz", "1": "ratio"}.get(r["unit"], "rpm")
        entry.update(
            {
                f"target_{suffix}": r["target"],
                f"sigma_{suffix}": r["sigma"],
                f"before_{suffix}": r["before"],
                f"after_{suffix}": r["after"],
                f"case_fit_{suffix}": r["case_fit"],
                "residual_before": r["residual_before"],
                "residual_after": r["residual_after"],
                "residual_case_fit": r["residual_case_fit"],
                "unit": r["unit"],
                "source": r["source"],
                "sigma_parts": dict(r["sigma_parts"]),
                "derived": r["derived"],
            }
        )
        out.append(entry)
    return out


def _parameter_entries(run) -> dict:
    free: list[FreeParameter] = run.free
    base = run.base
    joint = run.joint
    out = {}
    values = joint["values"] if joint else [f.initial for f in free]
    stderr = joint["stderr"] if joint else [None] * len(free)
    for j, f in enumerate(free):
        v, s = float(values[j]), stderr[j]
        at_bound = bool(joint) and (
            math.isclose(v, f.lower, rel_tol=1e-6) or math.isclose(v, f.upper, rel_tol=1e-6)
        )
        entry = {
            "initial": f.initial,
            "value": v,
            "stderr": s,
            "stderr_measurement": _part(joint, "stderr_measurement", j),
            "stderr_model": _part(joint, "stderr_model", j),
            "model_sources": _model_sources(run, j),
            "unit": pretty_unit(f.si_unit) if f.kind == "value" else "factor",
            "bounds": [f.lower, f.upper],
            "prior": {"mean": f.prior[0], "sd": f.prior[1]} if f.prior else None,
            "kind": f.kind,
            "keys": list(f.keys),
            "at_bound": at_bound,
            "meaning": f.meaning,
        }
        if f.kind == "value" and f.unit:
            entry["display"] = {
                "unit": f.unit,
                "initial": f.to_display(f.initial),
                "value": f.to_display(v),
                "stderr": None if s is None else f.to_display(s),
                "stderr_measurement": _display_or_none(f, entry["stderr_measurement"]),
                "stderr_model": _display_or_none(f, entry["stderr_model"]),
                "bounds": [f.to_display(f.lower), f.to_display(f.upper)],
            }
        else:
            entry["display"] = {
                "unit": entry["unit"],
                "initial": f.initial,
                "value": v,
                "stderr": s,
                "stderr_measurement": entry["stderr_measurement"],
                "stderr_model": entry["stderr_model"],
            }
        out[f.name] = entry
    for key, item in key_values(base, free, values).items():
        if key in out or item["factor"] is None:
            continue
        f = next(f for f in free if f.name == item["free"])
        j = free.index(f)
        p = base.parameter(key)
        factor_sd = stderr[j]
        scale_of = np.asarray(item["initial"], dtype=float)
        out[key] = {
            "initial": item["initial"],
            "value": item["value"],
            "stderr": None if factor_sd is None else (np.abs(scale_of) * factor_sd).tolist(),
            "unit": pretty_unit(p.si_unit),
            "bounds": [(scale_of * f.lower).tolist(), (scale_of * f.upper).tolist()],
            "derived_from": f.name,
        }
    return out


def _model_sources(run, j: int, top: int = 5) -> list[dict]:
    """The unfreed parameters that make most of free parameter ``j``'s model uncertainty:
    each one's one-sd shift of the estimate (values units), largest first."""
    shifts = (run.joint or {}).get("nuisance_shifts")
    used = (run.nuisance or {}).get("used") or []
    if not shifts or not used:
        return []
    row = np.asarray(shifts[j], dtype=float)
    order = np.argsort(-np.abs(row))[:top]
    return [{"parameter": used[k].key, "shift": float(row[k])} for k in order if row[k] != 0]


def _display_or_none(f, value):
    return None if value is None else f.to_display(value)


def _part(joint, key: str, j: int):
    values = (joint or {}).get(key)
    return None if not values else values[j]


def write_convergence(run) -> None:
    from .output import write_table

    free = run.free
    columns = ["fit", "method", "iteration", "evaluations", "cost"]
    labels = {
        f.name: f"{f.name} [{'factor' if f.kind == 'scale' else (f.unit or '1')}]" for f in free
    }
    columns += list(labels.values())
    rows = []
    settings = run.settings
    for name, fit in run.case_fits.items():
        names = list(fit["free"])
        for h in fit["history"]:
            row = {
                "fit": name,
                "method": fit["method"],
                **{k: h[k] for k in ("iteration", "evaluations", "cost")},
            }
            for n, v in zip(names, h["values"], strict=True):
                row[labels[n]] = _display_value(free, n, v)
            rows.append(row)
    joint_history = (run.joint or {}).get("history") or run.joint_history
    for h in joint_history:
        row = {
            "fit": "joint",
            "method": settings.method,
            **{k: h[k] for k in ("iteration", "evaluations", "cost")},
        }
        for f, v in zip(free, h["values"], strict=True):
            row[labels[f.name]] = _display_value(free, f.name, v)
        rows.append(row)
    write_table(run.out_dir, "convergence", rows, columns, parquet=False)


def _display_value(free, name, value):
    for f in free:
        if f.name == name:
            return f.to_display(value)
    return value


def write_outputs(run, status: str):
    """Write the calibration's files as they stand (``status`` running or done): ``cases``,
    ``convergence``, ``parameters.toml`` and, through :class:`CalibrationResult`,
    ``calibration.json``; returns the result."""
    from .output import write_table

    out_dir: Path = run.out_dir
    rows = _observation_rows(run)
    write_table(out_dir, "cases", rows, CASE_COLUMNS)
    write_convergence(run)
    free = run.free
    result = {
        "status": status,
        "method": run.settings.method,
        "fidelity": run.settings.fidelity,
        "seed": run.settings.seed,
        "parameters": _parameter_entries(run),
        "cases": _json_cases(rows),
        "cost_before": float(sum(r["residual_before"] ** 2 for r in rows))
        + _prior_cost(free, [f.initial for f in free]),
    }
    if run.joint:
        result.update(_joint_entries(run.joint, free))
    result.update(_honesty_entries(run, rows, result))
    result.update(_run_entries(run, rows))
    if run.joint:
        _write_parameters(run, result)
    calibration = CalibrationResult.from_json_dict(result, out_dir)
    calibration.write(out_dir)
    return calibration


def _joint_entries(joint: dict, free) -> dict:
    return {
        "cost": joint["cost"],
        "chi2_per_dof": joint["chi2"] / joint["dof"] if joint["dof"] > 0 else None,
        "dof": joint["dof"],
        "stderr_scale": joint["stderr_scale"],
        "evaluations": joint["evaluations"],
        "iterations": joint["iterations"],
        "message": joint["message"],
        "correlation": {"parameters": [f.name for f in free], "matrix": joint["correlation"]},
        "undetermined": joint["undetermined"],
    }


def _honesty_entries(run, rows, result: dict) -> dict:
    """The per-case fits, the conditions of the after-fit values, the posterior, the nuisance
    parameters, the misfit and identifiability (:func:`calib.diagnostics.assess`), the
    quality block."""
    out: dict = {
        "case_fits": [
            {k: v for k, v in fit.items() if k not in ("history", "before", "after")}
            for fit in run.case_fits.values()
        ],
        "conditions": {m.case.name: case_conditions(m) for m in run.models},
    }
    if run.posterior:
        out["posterior"] = run.posterior
    if run.nuisance:
        out["nuisance"] = {k: v for k, v in run.nuisance.items() if k not in ("columns", "used")}
    if run.joint:
        out.update(assess(run, rows, result["parameters"]))
    quality = fit_quality(rows, result.get("chi2_per_dof"), result["parameters"])
    quality["misfit"] = out.get("misfit", [])
    quality["case_fits_at_bound"] = [
        f"{fit['case']}: {name}"
        for fit in run.case_fits.values()
        for name, entry in fit.get("free", {}).items()
        if entry.get("at_bound")
    ]
    out["quality"] = quality
    if run.outer:
        out["outer"] = {k: v for k, v in run.outer.items() if k not in ("before",)}
    return out


def _run_entries(run, rows) -> dict:
    settings = run.settings
    return {
        "free": [f.describe() for f in run.free],
        "free_dropped": run.dropped,
        "targets": {
            "source": run.targets.source,
            "cases": len(run.models),
            "observations": len(rows),
            "unused": [f"{o.case}: {o.label()}" for o in run.unused],
        },
        "options": {
            "population": settings.population,
            "iterations": settings.iterations,
            "tracking": settings.tracking,
            "fits": settings.fits,
            "case_method": settings.case_method or settings.method,
            "executor": run.executor_text,
        },
        "stderr_note": "Jacobian-based: (J^T C^-1 J)^-1 with C the data covariance (the targets' "
        "sigmas and the unfreed parameters' one-sd effects: calib.nuisance), scaled by "
        "max(1, chi2/dof); split into stderr_measurement and stderr_model"
        + (
            "; J of the converged corrected surrogate (the linear model's Jacobian, its "
            "nonlinear correction held at the final point's)"
            if settings.fidelity == "corrected"
            else ""
        ),
        "warnings": run.warnings,
        "elapsed_s": time.perf_counter() - run.started,
        "fingerprint": run.fingerprint,
        "outputs": {
            "parameters": "parameters.toml",
            "cases": ["cases.csv", "cases.parquet"],
            "convergence": "convergence.csv",
        },
    }


def _write_parameters(run, result: dict) -> None:
    from .free import apply
    from .output import write_parameters

    settings, free, joint = run.settings, run.free, run.joint
    calibrated = apply(run.base, free, joint["values"], "torsion calibrate")
    write_parameters(
        run.out_dir / "parameters.toml",
        calibrated,
        [
            f"Calibrated by torsion calibrate: method {settings.method}, fidelity "
            f"{settings.fidelity}, {len(run.models)} case(s), cost "
            f"{result['cost_before']:.4g} -> {joint['cost']:.4g}.",
            "Free: " + ", ".join(f.describe() for f in free) + ".",
            "Load with --params FILE (layered over the preset named in [meta] base).",
        ],
        run.base,
    )


QUALITY_LIMIT = 3.0  # χ²/dof above which a fit is flagged


def fit_quality(rows, chi2_per_dof, parameters) -> dict:
    """``{"chi2_per_dof", "warning", "worst", "at_bound"}``: the fit's honesty block (the report
    shows a badge from it). ``worst``: the three counted targets with the largest |residual|
    after (a derived one, the critical speed of a resonance whose frequency is a target, is the
    same measurement: not listed beside it)."""
    ranked = sorted(
        (r for r in rows if math.isfinite(r["residual_after"]) and not r.get("derived")),
        key=lambda r: -abs(r["residual_after"]),
    )
    worst = [
        {
            "case": r["case"],
            "target": target_label(r),
            "measured": r["target"],
            "predicted": r["after"],
            "unit": r["unit"],
            "residual_sigma": r["residual_after"],
        }
        for r in ranked[:3]
    ]
    at_bound = [n for n, p in parameters.items() if p.get("at_bound")]
    problems = []
    if chi2_per_dof is not None and chi2_per_dof > QUALITY_LIMIT:
        problems.append(
            f"chi2/dof {chi2_per_dof:.3g} > {QUALITY_LIMIT:g}: the model does not explain the "
            "targets within their sigmas (worst: "
            + "; ".join(
                f"{w['case']} {w['target']} {w['residual_sigma']:+.1f} sigma" for w in worst
            )
            + ")"
        )
    if at_bound:
        problems.append(f"at a bound: {', '.join(at_bound)} (widen --bounds or check the data)")
    return {
        "chi2_per_dof": chi2_per_dof,
        "limit": QUALITY_LIMIT,
        "warning": "; ".join(problems) or None,
        "worst": worst,
        "at_bound": at_bound,
    }


def target_label(row) -> str:
    """What a target row (:data:`CASE_KEYS`) measures, e.g. ``clutch frequency``, ``order 3
    critical speed``; a clutch frequency read from another order than the firing order says
    which (``clutch frequency (order 1.5)``)."""
    if row["quantity"] == "frequency":
        order = row.get("order")
        if row["mode"] == "clutch" and order and float(order) != 3.0:
            return f"clutch frequency (order {float(order):g})"
        return f"{row['mode']} frequency"
    if row["quantity"] == "damping":
        return f"{row['mode']} damping ratio"
    if row["quantity"] == "amplitude":
        return f"order {row['order']:g} peak at {row['location']}"
    if row["quantity"] == "critical_speed":
        return f"order {row['order']:g} critical speed"
    return row["quantity"]


def _prior_cost(free, values) -> float:
    return float(
        sum(
            ((v - f.prior[0]) / f.prior[1]) ** 2
            for f, v in zip(free, values, strict=True)
            if f.prior
        )
    )
