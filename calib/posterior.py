"""The posterior of the free parameters, sampled (``torsion calibrate --posterior``).

The likelihood is the calibration's own: the targets' residuals whitened by the data covariance
``C = diag(sigma²) + D Dᵀ`` (the nuisance parameters marginalised under their priors in the
linearised Gaussian sense, :mod:`calib.nuisance`), the free parameters' Gaussian priors, and
their bounds as a uniform prior. A fit worse than its sigmas (χ²/dof > 1) widens ``C`` by the
Birge ratio squared, as it widens the least-squares stderr (never narrowed).

It is sampled over an **emulator** of the calibration's predictions, not the predictions
themselves: a full quadratic in the free parameters per prediction, fitted by least squares to
the corrected surrogate (the linear model plus the like-for-like nonlinear corrections of the
last outer iteration) at design points spread over ±``SPAN_SD``
standard errors about the fit (``DESIGN_PER_COEFFICIENT`` points per coefficient, evaluated
concurrently on the calibration's executor), then refitted where the posterior lives (design
points drawn from a pilot chain's samples). Its own error stays in the likelihood: a quarter of
the design points are held out, and the emulator's RMS error on them is added to each target's
variance. After sampling, the nonlinear model is run once per case at the posterior mean
(``refresh``): where it differs from the emulator by more than the target's sigma a warning
says so.

Sampler: emcee's affine-invariant ensemble (Goodman & Weare 2010; Foreman-Mackey et al. 2013,
doi:10.1086/670067), well kept, pure Python, no compiled dependency; ``vectorize`` hands every
walker's step to the emulator at once. Convergence: the integrated autocorrelation time per
parameter (:func:`emcee.autocorr.integrated_time`), the effective sample count ``walkers ×
kept steps / τ``; a warning when the chain is shorter than ``MIN_TAU_MULTIPLE`` τ or yields
fewer than ``MIN_EFFECTIVE`` effective samples.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from itertools import combinations_with_replacement

import numpy as np

SPAN_SD = 4.0  # first design points within this many standard errors of the fit
DESIGN_PER_COEFFICIENT = 3
HOLDOUT = 0.25
MIN_TAU_MULTIPLE = 50.0
MIN_EFFECTIVE = 1000.0
DEFAULT_STEPS = 5000
BURN_FRACTION = 0.3
PILOT_STEPS = 400


@dataclass
class Emulator:
    """A quadratic in the normalised coordinates, per prediction: ``centre`` and ``scale`` map
    ``z`` to ``u = (z − centre) / scale``; ``coef`` (terms × predictions)."""

    centre: np.ndarray
    scale: np.ndarray
    coef: np.ndarray
    error: np.ndarray  # RMS error on the held-out design points, per prediction

    @staticmethod
    def terms(u: np.ndarray) -> np.ndarray:
        u = np.atleast_2d(u)
        cols = [np.ones(len(u))] + [u[:, j] for j in range(u.shape[1])]
        cols += [u[:, a] * u[:, b] for a, b in combinations_with_replacement(range(u.shape[1]), 2)]
        return np.column_stack(cols)

    def __call__(self, z: np.ndarray) -> np.ndarray:
        u = (np.atleast_2d(z) - self.centre) / self.scale
        return self.terms(u) @ self.coef


@dataclass
class Posterior:
    names: list[str]
    samples: np.ndarray  # values (SI or factors), kept steps × walkers flattened
    tau: np.ndarray
    effective: float
    acceptance: float
    steps: int
    walkers: int
    emulator_error: np.ndarray
    refresh: dict = field(default_factory=dict)
    warnings: list[str] = field(default_factory=list)
    elapsed_s: float = 0.0
    design_points: int = 0

    def summary(self) -> dict:
        s = self.samples
        mean = s.mean(axis=0)
        sd = s.std(axis=0, ddof=1)
        q = np.percentile(s, [2.5, 16, 50, 84, 97.5], axis=0)
        corr = np.corrcoef(s.T) if s.shape[1] > 1 else np.ones((1, 1))
        return {
            "parameters": {
                n: {
                    "mean": float(mean[j]),
                    "sd": float(sd[j]),
                    "median": float(q[2, j]),
                    "interval_68": [float(q[1, j]), float(q[3, j])],
                    "interval_95": [float(q[0, j]), float(q[4, j])],
                    "autocorrelation_steps": float(self.tau[j]),
                }
                for j, n in enumerate(self.names)
            },
            "correlation": {"parameters": self.names, "matrix": np.atleast_2d(corr).tolist()},
            "walkers": self.walkers,
            "steps": self.steps,
            "effective_samples": self.effective,
            "acceptance_fraction": self.acceptance,
            "emulator_rms_error": self.emulator_error.tolist(),
            "design_points": self.design_points,
            "refresh": self.refresh,
            "warnings": list(self.warnings),
            "elapsed_s": self.elapsed_s,
        }


def design(z_hat, sd_z, lower, upper, count: int, seed: int) -> np.ndarray:
    """``count`` Latin-hypercube points in ``z_hat ± SPAN_SD sd_z`` clipped to the bounds."""
    rng = np.random.default_rng(seed)
    n = len(z_hat)
    lo = np.maximum(z_hat - SPAN_SD * sd_z, lower)
    hi = np.minimum(z_hat + SPAN_SD * sd_z, upper)
    cells = np.column_stack([rng.permutation(count) for _ in range(n)])
    u = (cells + rng.random((count, n))) / count
    return lo + u * (hi - lo)


def fit_emulator(zs, predictions, seed: int = 0) -> Emulator:
    """The quadratic emulator of ``predictions`` (points × outputs) at ``zs``, with the RMS
    error on a held-out share of the points (then refitted on all of them)."""
    zs = np.asarray(zs, dtype=float)
    y = np.asarray(predictions, dtype=float)
    centre = zs.mean(axis=0)
    scale = np.where(zs.std(axis=0) > 0, zs.std(axis=0), 1.0)
    x = Emulator.terms((zs - centre) / scale)
    rng = np.random.default_rng(seed)
    order = rng.permutation(len(zs))
    held = order[: max(1, int(HOLDOUT * len(zs)))]
    train = order[len(held) :]
    coef, *_ = np.linalg.lstsq(x[train], y[train], rcond=None)
    error = np.sqrt(np.mean((x[held] @ coef - y[held]) ** 2, axis=0))
    coef, *_ = np.linalg.lstsq(x, y, rcond=None)
    return Emulator(centre, scale, coef, error)


def log_probability_factory(objective, emulator: Emulator, inflation: float = 1.0):
    """A vectorised log-posterior over ``z`` (walkers × parameters) for emcee; ``inflation``
    multiplies the data covariance (the Birge ratio squared of a fit worse than its sigmas)."""
    counted = objective.counted
    cov = inflation * objective.data_covariance() + np.diag(emulator.error[counted] ** 2)
    whiten = np.linalg.inv(np.linalg.cholesky(cov))
    y = objective.y[counted]
    priors = list(objective.priors)
    reference = objective.reference

    def log_probability(zs):
        zs = np.atleast_2d(zs)
        inside = np.all((zs >= objective.lower) & (zs <= objective.upper), axis=1)
        pred = emulator(zs)[:, counted]
        r = (pred - y) @ whiten.T
        lp = -0.5 * np.sum(r * r, axis=1)
        for j, (mean, sd) in priors:
            lp -= 0.5 * ((zs[:, j] * reference[j] - mean) / sd) ** 2
        return np.where(inside & np.isfinite(lp), lp, -np.inf)

    return log_probability


def design_predictions(objective, zs, executor=None) -> np.ndarray:
    """The objective's predictions at ``zs``: on the executor's workers (one task per chunk
    of points, the case models sent along) when there are several and the objective is the
    calibration's, else here."""
    from .objective import Objective

    workers = getattr(executor, "workers", 1) if executor is not None else 1
    if isinstance(objective, Objective) and workers > 1 and len(zs) > 1:
        chunks = np.array_split(np.asarray(zs), workers)
        tasks = [
            (objective.base, objective.free, objective.models, [objective.values(z) for z in c])
            for c in chunks
            if len(c)
        ]
        parts = executor.map(chunk_task, tasks)
        return np.vstack([np.asarray(p) for p in parts])
    return np.vstack(objective.predictions_many(list(zs)))


def chunk_task(task) -> list[np.ndarray]:
    """Worker entry: predictions of every case at each of ``xs`` (values)."""
    from .free import apply
    from .predict import predict

    base, free, models, xs = task
    return [np.concatenate([predict(apply(base, free, x), m) for m in models]) for x in xs]


@dataclass(frozen=True)
class Chain:
    """How the posterior is sampled: steps of every walker (the first ``BURN_FRACTION``
    discarded), walkers (default 8 per parameter, at least 32), the seed, and the data
    covariance's inflation (the Birge ratio squared of a fit worse than its sigmas)."""

    steps: int = DEFAULT_STEPS
    walkers: int | None = None
    seed: int = 0
    inflation: float = 1.0


def sample(objective, z_hat, cov_z, executor=None, chain: Chain | None = None, report=None):
    """Sample the posterior of ``objective``'s free parameters about its fit ``z_hat`` with
    covariance ``cov_z`` (normalised coordinates; module doc): a :class:`Posterior`."""
    chain = chain or Chain()
    steps, walkers, seed, inflation = chain.steps, chain.walkers, chain.seed, chain.inflation
    import emcee

    started = time.perf_counter()
    z_hat = np.asarray(z_hat, dtype=float)
    n = len(z_hat)
    cov_z = np.asarray(cov_z, dtype=float)
    sd_z = np.sqrt(np.clip(np.diag(cov_z), 0.0, None))
    span = objective.upper - objective.lower
    sd_z = np.where(np.isfinite(sd_z) & (sd_z > 0), sd_z, 0.1 * span)
    terms = Emulator.terms(np.zeros((1, n))).shape[1]
    count = max(DESIGN_PER_COEFFICIENT * terms * 2, 24)
    zs = design(z_hat, sd_z, objective.lower, objective.upper, count, seed)
    if report:
        report(f"posterior: the emulator's {count} design points on the surrogate")
    emulator = fit_emulator(zs, design_predictions(objective, zs, executor), seed)
    walkers = walkers or max(8 * n, 32)
    walkers += walkers % 2
    rng = np.random.default_rng(seed)

    def run_chain(emulator, start, length):
        sampler = emcee.EnsembleSampler(
            walkers,
            n,
            log_probability_factory(objective, emulator, inflation),
            vectorize=True,
        )
        sampler.random_state = np.random.RandomState(seed).get_state()  # reproducible chains
        sampler.run_mcmc(start, length, progress=False)
        return sampler

    start = rng.multivariate_normal(z_hat, 0.01 * np.diag(sd_z**2), size=walkers)
    start = np.clip(start, objective.lower + 1e-9, objective.upper - 1e-9)
    # a pilot chain on the first emulator, then the emulator refitted where the posterior
    # lives (design points drawn from the pilot's samples, the fit among them), and the chain
    pilot = run_chain(emulator, start, PILOT_STEPS)
    bulk = pilot.get_chain(discard=PILOT_STEPS // 2, flat=True)
    pick = rng.choice(len(bulk), size=min(count - 1, len(bulk)), replace=False)
    zs = np.vstack([z_hat[None, :], bulk[pick]])
    if report:
        report(f"posterior: the emulator refitted on {len(zs)} points of the pilot chain")
    emulator = fit_emulator(zs, design_predictions(objective, zs, executor), seed)
    sampler = run_chain(emulator, pilot.get_last_sample().coords, steps)
    count += len(zs)
    burn = int(BURN_FRACTION * steps)
    chain = sampler.get_chain(discard=burn)
    tau = np.asarray(emcee.autocorr.integrated_time(chain, tol=0), dtype=float)
    kept = chain.shape[0]
    effective = float(walkers * kept / max(float(np.max(tau)), 1.0))
    flat = chain.reshape(-1, n) * objective.reference
    warnings = []
    if kept < MIN_TAU_MULTIPLE * float(np.max(tau)):
        warnings.append(
            f"posterior: the chain ({kept} kept steps) is shorter than {MIN_TAU_MULTIPLE:g} "
            f"autocorrelation times ({float(np.max(tau)):.0f} steps): run more steps "
            "(--posterior-steps)"
        )
    if effective < MIN_EFFECTIVE:
        warnings.append(
            f"posterior: only {effective:.0f} effective samples (< {MIN_EFFECTIVE:g}): the "
            "intervals are rough; run more steps"
        )
    post = Posterior(
        names=list(objective.names),
        samples=flat,
        tau=tau,
        effective=effective,
        acceptance=float(np.mean(sampler.acceptance_fraction)),
        steps=steps,
        walkers=walkers,
        emulator_error=emulator.error,
        warnings=warnings,
        design_points=count,
    )
    post.elapsed_s = time.perf_counter() - started
    return post


SAVED_SAMPLES = 20000  # at most this many samples are written (evenly thinned)


def run_posterior(objective, joint: dict, settings, executor, out_dir, report=None) -> dict:
    """Sample the joint fit's posterior, check the emulator against the nonlinear model at the
    posterior mean, write ``posterior.json`` and ``posterior_samples.npz`` into ``out_dir``;
    returns the summary (with its warnings)."""
    import io
    from pathlib import Path

    from torsion.fileio import write_atomic, write_json

    z_hat = np.asarray(joint["z"], dtype=float)
    ref = objective.reference
    cov_values = np.asarray(joint.get("cov_z") or np.diag((0.1 * z_hat) ** 2), dtype=float)
    # a fit worse than its sigmas (chi2/dof > 1) widens the likelihood as it widens the
    # stderr: the data covariance times the Birge ratio squared (never narrowed)
    birge = float(joint.get("stderr_scale") or 1.0)
    cov_z = cov_values / np.outer(ref, ref)
    chain = Chain(
        steps=settings.posterior_steps,
        walkers=settings.posterior_walkers,
        seed=settings.seed,
        inflation=birge**2,
    )
    post = sample(objective, z_hat, cov_z, executor, chain, report)
    post.refresh = refresh(objective, post, executor)
    if post.refresh.get("beyond_sigma"):
        post.warnings.append(
            "posterior: at the posterior mean the nonlinear model differs from the emulator "
            "by more than the target's sigma for "
            + ", ".join(post.refresh["beyond_sigma"])
            + ": refit from there (the surrogate's corrections are stale)"
        )
    summary = post.summary()
    if report:
        text = ", ".join(
            f"{n} {v['mean']:.5g} ± {v['sd']:.3g}" for n, v in summary["parameters"].items()
        )
        report(
            f"posterior: {post.walkers} walkers × {post.steps} steps, "
            f"{post.effective:.0f} effective samples, acceptance {post.acceptance:.2f} "
            f"({post.elapsed_s:.1f} s); {text}"
        )
    out_dir = Path(out_dir)
    thin = max(1, len(post.samples) // SAVED_SAMPLES)
    buffer = io.BytesIO()
    np.savez_compressed(buffer, samples=post.samples[::thin], names=np.array(post.names))
    write_atomic(out_dir / "posterior_samples.npz", buffer.getvalue())
    write_json(out_dir / "posterior.json", summary)
    summary["files"] = ["posterior.json", "posterior_samples.npz"]
    return summary


def refresh(objective, post: Posterior, executor) -> dict:
    """The nonlinear like-for-like predictions at the posterior mean against the emulator's
    (the corrected surrogate's predictions, for the calibration's objective)."""
    from .objective import Objective

    if not isinstance(objective, Objective) or objective.fidelity != "corrected":
        return {}
    from .predict import correction_task

    mean = post.samples.mean(axis=0)
    results = executor.map(
        correction_task, [(objective.base, objective.free, mean, m) for m in objective.models]
    )
    nonlinear = np.concatenate([np.asarray(r[0], dtype=float) for r in results])
    surrogate = np.vstack(objective.predictions_many([mean / objective.reference]))[0]
    diff = (nonlinear - surrogate) / objective.sigma
    labels = [f"{o.case} {o.quantity}" for o in objective.observations]
    beyond = [
        f"{label} ({d:+.1f} sigma)"
        for label, d, c in zip(labels, diff, objective.counted, strict=True)
        if c and np.isfinite(d) and abs(d) > 1.0
    ]
    return {
        "at": mean.tolist(),
        "nonlinear_minus_surrogate_sigma": np.where(np.isfinite(diff), diff, np.nan).tolist(),
        "beyond_sigma": beyond,
    }
