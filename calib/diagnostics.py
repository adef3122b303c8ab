"""Saying when the model does not fit, and what the targets tell about each parameter.

Misfit warnings (each names its cases; :func:`misfit_warnings`):

- **a target beyond 3 sigma** — its residual after the fit, in the sigma of the prediction's
  comparison with the measurement: the target's own sigma and the spread the unfreed
  parameters give its prediction (``sqrt(sigma² + (D Dᵀ)_ii)``, :mod:`calib.nuisance`);
- **one-sided residuals** — one quantity (a place's peak, the clutch frequency, ...) whose
  residuals share one sign in every one of three or more cases, with a mean that is itself
  beyond ``SIGN_LIMIT`` sigma of the mean (``|Σ r| / sqrt(n)``): a bias the parameters do not
  absorb, e.g. the flywheel peaks at +2.0 ... +2.4 sigma in three gears;
- **per-case fits that disagree** — a parameter fitted per case whose values scatter beyond
  their standard errors (χ² about the weighted mean with probability below ``AGREE_P``): one
  truck cannot have two damper stiffnesses;
- **a fit at a bound**, per case too.

With each warning the unfreed parameters that would best explain the misfit are ranked
(:func:`explain`): for each, the drop of χ² (targets' sigmas alone) that freeing it would give
to first order — the residual's projection on its one-sd effect, after the free parameters'
own directions are projected out: "freeing X would lower χ²/dof from 14 to 1.1".

Identifiability (:func:`identifiability`): per free parameter, each case's and each target's
share of its Fisher information (``(∂y_i/∂θ_j / σ_i)²`` summed), its correlations, its relative
standard error, and whether the targets determine it.
"""

from __future__ import annotations

import math

import numpy as np

TARGET_LIMIT = 3.0  # a target beyond this many sigma is a misfit
SIGN_LIMIT = 3.0  # a one-signed quantity whose mean residual is beyond this many sigma
MIN_SIGN_CASES = 3
AGREE_P = 0.01  # per-case values whose χ² has a smaller probability disagree
EXPLAIN_TOP = 3
UNDETERMINED_RELATIVE = 0.5  # a relative standard error above this: not determined


def quantity_key(row) -> tuple:
    return (row["quantity"], row["mode"], row.get("location") or "", float(row["order"]))


def beyond_sigma(rows, limit: float = TARGET_LIMIT) -> list[str]:
    out = []
    for r in rows:
        z = r.get("residual_total")
        if r.get("derived") or z is None or not math.isfinite(z) or abs(z) <= limit:
            continue
        out.append(
            f"{r['case']}: {r['label']} {z:+.1f} sigma (measured {r['target']:.4g} {r['unit']}, "
            f"predicted {r['after']:.4g}; sigma {r['sigma_total']:.3g} with the unfreed "
            "parameters' spread)" + _sensor_cause([r])
        )
    return out


def _sensor_cause(rows) -> str:
    """The sensor as the likelier cause, when a row's target came from a channel ingest did
    not trust (``sensor_note``)."""
    notes = sorted({r.get("sensor_note") for r in rows if r.get("sensor_note")})
    if not notes:
        return ""
    return "; the sensor is the likelier cause: " + "; ".join(notes) + " (its targets are suspect)"


def one_sided(rows, limit: float = SIGN_LIMIT, min_cases: int = MIN_SIGN_CASES) -> list[str]:
    groups: dict[tuple, list] = {}
    for r in rows:
        z = r.get("residual_total")
        if r.get("derived") or z is None or not math.isfinite(z):
            continue
        groups.setdefault(quantity_key(r), []).append(r)
    out = []
    for members in groups.values():
        z = np.array([m["residual_total"] for m in members])
        if len(z) < min_cases or not (np.all(z > 0) or np.all(z < 0)):
            continue
        mean_sigma = abs(float(np.sum(z))) / math.sqrt(len(z))
        if mean_sigma < limit:
            continue
        cases = ", ".join(f"{m['case']} {m['residual_total']:+.1f}" for m in members)
        out.append(
            f"{members[0]['label']}: one-sided residuals in all {len(z)} cases ({cases} sigma; "
            f"their mean is {mean_sigma:.1f} sigma off): a bias the fitted parameters do not "
            "absorb" + _sensor_cause(members)
        )
    return out


def case_disagreement(case_fits: dict, p_limit: float = AGREE_P) -> list[str]:
    # chi2's survival function from scipy.special (what scipy.stats.chi2.sf calls): importing
    # scipy.stats costs 0.7 s, a tenth of a warm calibration's own serial part
    from scipy.special import chdtrc

    values: dict[str, list] = {}
    for case, fit in case_fits.items():
        for name, entry in (fit.get("free") or {}).items():
            sd = entry.get("stderr")
            if sd and math.isfinite(sd) and sd > 0 and not entry.get("at_bound"):
                values.setdefault(name, []).append((case, float(entry["value"]), float(sd)))
    out = []
    for name, items in values.items():
        if len(items) < 2:
            continue
        v = np.array([i[1] for i in items])
        s = np.array([i[2] for i in items])
        w = 1 / s**2
        mean = float(np.sum(w * v) / np.sum(w))
        z = (v - mean) / s
        stat = float(np.sum(z**2))
        p = float(chdtrc(len(items) - 1, stat))
        if p >= p_limit:
            continue
        worst = sorted(zip(items, z, strict=True), key=lambda t: -abs(t[1]))[:3]
        text = ", ".join(f"{c} {zz:+.1f} sigma" for (c, _, _), zz in worst)
        out.append(
            f"{name}: the per-case fits disagree beyond their standard errors (chi2 {stat:.3g} "
            f"on {len(items) - 1} dof, p = {p:.2g}; farthest from their weighted mean: {text})"
        )
    return out


def at_bounds(parameters: dict, case_fits: dict) -> list[str]:
    out = [
        f"joint fit: {name} at a bound (widen --bounds or check the data)"
        for name, p in parameters.items()
        if p.get("at_bound")
    ]
    cases: dict[str, list[str]] = {}
    for case, fit in case_fits.items():
        for name, entry in (fit.get("free") or {}).items():
            if entry.get("at_bound"):
                cases.setdefault(name, []).append(case)
    for name, names in cases.items():
        out.append(
            f"per-case fits at a bound: {name} in {len(names)} case(s): {', '.join(names)} "
            "(those cases alone cannot place it within its bounds)"
        )
    return out


def explain(residual, jac, effects, names, dof: int, top: int = EXPLAIN_TOP) -> list[dict]:
    """Rank the unfreed parameters by the χ² drop freeing each would give, to first order.

    ``residual``: the counted residuals in the targets' sigmas (prediction − target) / sigma;
    ``jac``: the free parameters' columns in the same units; ``effects``: each unfreed
    parameter's one-sd effect in the same units (a column each); ``dof``: of the fit as it is.
    The drop is ``(uᵀ r)² / (uᵀ u)`` with ``u`` the effect with the free columns projected out
    (the refit of the free parameters included)."""
    r = np.asarray(residual, dtype=float)
    chi2 = float(r @ r)
    if effects is None or not np.size(effects):
        return []
    j = np.asarray(jac, dtype=float).reshape(len(r), -1)
    if j.shape[1]:
        q, _ = np.linalg.qr(j)
        project = lambda v: v - q @ (q.T @ v)  # noqa: E731
    else:
        project = lambda v: v  # noqa: E731
    out = []
    for k, name in enumerate(names):
        u = project(np.asarray(effects, dtype=float)[:, k])
        norm = float(u @ u)
        if not norm > 1e-12 * max(chi2, 1.0):
            continue
        drop = min(chi2, float(u @ r) ** 2 / norm)
        out.append(
            {
                "parameter": name,
                "chi2_drop": drop,
                "chi2_per_dof_before": chi2 / dof if dof > 0 else math.nan,
                "chi2_per_dof_after": (chi2 - drop) / (dof - 1) if dof > 1 else math.nan,
                # the move that would do it, in its own sds (negative: lower)
                "shift_sd": -float(u @ r) / norm,
            }
        )
    out.sort(key=lambda e: -e["chi2_drop"])
    return out[:top]


def explain_text(ranked: list[dict]) -> str:
    if not ranked:
        return ""
    parts = [
        f"freeing {e['parameter']} would lower chi2/dof from {e['chi2_per_dof_before']:.3g} to "
        f"{e['chi2_per_dof_after']:.3g} (at {e['shift_sd']:+.1f} sd of its prior)"
        for e in ranked
    ]
    return "likeliest unfreed causes: " + "; ".join(parts)


def identifiability(names, jac_raw, sigma, cases, labels, cov, values) -> dict:
    """Per free parameter: the cases' and targets' shares of its information, its correlations,
    relative standard error, and whether it is determined.

    ``jac_raw``: d prediction / d value (counted targets × free parameters), ``sigma`` the
    targets' sigmas, ``cases``/``labels`` per target, ``cov`` the parameters' covariance in
    values units, ``values`` the fitted values (or factors)."""
    j = np.asarray(jac_raw, dtype=float) / np.asarray(sigma, dtype=float)[:, None]
    info = j**2
    total = np.sum(info, axis=0)
    cov = np.asarray(cov, dtype=float)
    sd = np.sqrt(np.maximum(np.diag(cov), 0.0)) if cov.size else np.zeros(len(names))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(sd, sd) if cov.size else np.zeros((0, 0))
    out = {}
    for k, name in enumerate(names):
        share = info[:, k] / total[k] if total[k] > 0 else np.zeros(len(sigma))
        by_case: dict[str, float] = {}
        for c, s in zip(cases, share, strict=True):
            by_case[c] = by_case.get(c, 0.0) + float(s)
        targets = sorted(
            (
                {"case": c, "target": t, "share": float(s)}
                for c, t, s in zip(cases, labels, share, strict=True)
            ),
            key=lambda e: -e["share"],
        )
        relative = sd[k] / abs(values[k]) if values[k] else math.inf
        out[name] = {
            "cases": dict(sorted(by_case.items(), key=lambda kv: -kv[1])),
            "targets": [t for t in targets if t["share"] >= 0.01][:8],
            "relative_stderr": float(relative) if math.isfinite(relative) else None,
            "determined": bool(total[k] > 0 and math.isfinite(relative))
            and relative <= UNDETERMINED_RELATIVE,
            "correlations": {
                other: float(corr[k, m])
                for m, other in enumerate(names)
                if m != k and math.isfinite(corr[k, m])
            },
        }
    return out


def assess(run, rows, parameters) -> dict:
    """The misfit warnings (each with the likeliest unfreed causes) and the identifiability
    of the free parameters, for ``calibration.json``, of a
    :class:`calib.campaign.CalibrationRun`."""
    joint = run.joint
    models = run.models
    free = run.free
    counted = np.array([not r["derived"] for r in rows], dtype=bool)
    sigma = np.array([r["sigma"] for r in rows])[counted]
    residual = (np.array([r["after"] for r in rows]) - np.array([r["target"] for r in rows]))[
        counted
    ] / sigma
    residual = np.where(np.isfinite(residual), residual, 0.0)
    jac = np.asarray(joint.get("jacobian") or np.zeros((len(rows), 0)), dtype=float)[counted]
    nuisance = run.nuisance or {}
    used = nuisance.get("used") or []
    effects = None
    if used:
        effects = (
            np.vstack(
                [
                    m.noise if m.noise is not None else np.zeros((len(m.observations), len(used)))
                    for m in models
                ]
            )[counted]
            / sigma[:, None]
        )
    dof = int(np.count_nonzero(counted)) - len(free)
    ranked = explain(residual, jac / sigma[:, None], effects, [n.key for n in used], dof)
    cause = explain_text(ranked)
    misfit = []
    for text in (
        beyond_sigma(rows)
        + one_sided(rows)
        + case_disagreement(run.case_fits)
        + at_bounds(parameters, run.case_fits)
    ):
        misfit.append(text + (f"; {cause}" if cause and "bound" not in text else ""))
    values = [float(v) for v in joint["values"]]
    cov = np.asarray(joint.get("covariance") or np.zeros((0, 0)), dtype=float)
    ident = identifiability(
        [f.name for f in free],
        jac,
        sigma,
        [r["case"] for r, c in zip(rows, counted, strict=True) if c],
        [r["label"] for r, c in zip(rows, counted, strict=True) if c],
        cov,
        values,
    )
    chi2_measured = float(residual @ residual)
    return {
        "misfit": misfit,
        "explanations": ranked,
        "identifiability": ident,
        "chi2_per_dof_measurement": chi2_measured / dof if dof > 0 else None,
    }
