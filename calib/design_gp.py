"""A small Gaussian-process emulator: the clutch design's surrogate of nonlinear run-ups.

Inputs are the design variables scaled to the unit cube, outputs one scalar per emulator
(the log of a peak, a constraint margin, …). Kernel: a constant mean plus an anisotropic
squared exponential, ``s² exp(−½ Σ ((x_i − x'_i) / l_i)²)``, and a nugget ``n²`` (tracked
peaks of simulated run-ups are deterministic but not smooth to the last digit: the resonance
fit moves with the tracking lattice). The hyperparameters maximise the log marginal likelihood
(:func:`scipy.optimize.minimize`, L-BFGS-B, a few starts). :meth:`GaussianProcess.loo` gives
the closed-form leave-one-out predictions (Rasmussen & Williams 2006, eq. 5.12): what the
emulator says at a simulated point without having seen it, the honest test of the surrogate.
"""

from __future__ import annotations

import math

import numpy as np

LENGTH_BOUNDS = (0.03, 10.0)  # of the unit cube
NUGGET_BOUNDS = (1e-6, 0.3)  # relative to the outputs' standard deviation


class GaussianProcess:
    """``fit(X, y)`` then ``predict(X) -> (mean, sd)``; ``X`` in the unit cube (n × d)."""

    def __init__(self, seed: int = 0, nugget_max: float = NUGGET_BOUNDS[1]):
        self.seed = seed
        self.nugget_max = nugget_max
        self.x = np.zeros((0, 0))
        self.y = np.zeros(0)

    def fit(self, x, y) -> GaussianProcess:
        from scipy.optimize import minimize

        self.x = np.atleast_2d(np.asarray(x, dtype=float))
        y = np.asarray(y, dtype=float)
        if len(y) != len(self.x) or len(y) < 2 or not np.all(np.isfinite(y)):
            raise ValueError("GaussianProcess.fit: need >= 2 finite outputs, one per input row")
        self.mean = float(np.mean(y))
        self.scale = float(np.std(y)) or 1.0
        self.y = (y - self.mean) / self.scale
        d = self.x.shape[1]
        lo = [math.log(LENGTH_BOUNDS[0])] * d + [math.log(0.05), math.log(NUGGET_BOUNDS[0])]
        hi = [math.log(LENGTH_BOUNDS[1])] * d + [math.log(20.0), math.log(self.nugget_max)]
        rng = np.random.default_rng(self.seed)
        starts = [np.array([math.log(0.3)] * d + [0.0, math.log(min(1e-3, self.nugget_max))])]
        starts += [rng.uniform(lo, hi) for _ in range(3)]
        best = None
        for start in starts:
            r = minimize(self._nll, start, method="L-BFGS-B", bounds=list(zip(lo, hi, strict=True)))
            if best is None or r.fun < best.fun:
                best = r
        self._set(best.x)
        return self

    def _kernel(self, a, b, lengths, signal) -> np.ndarray:
        diff = (a[:, None, :] - b[None, :, :]) / lengths
        return signal * np.exp(-0.5 * np.sum(diff**2, axis=2))

    def _nll(self, theta) -> float:
        d = self.x.shape[1]
        lengths, signal, nugget = np.exp(theta[:d]), math.exp(theta[d]), math.exp(theta[d + 1])
        k = self._kernel(self.x, self.x, lengths, signal)
        k += (nugget**2 + 1e-10) * np.eye(len(self.y))
        try:
            chol = np.linalg.cholesky(k)
        except np.linalg.LinAlgError:
            return 1e10
        alpha = np.linalg.solve(chol.T, np.linalg.solve(chol, self.y))
        return float(0.5 * self.y @ alpha + np.sum(np.log(np.diag(chol))))

    def _set(self, theta) -> None:
        d = self.x.shape[1]
        self.lengths = np.exp(theta[:d])
        self.signal = math.exp(theta[d])
        self.nugget = math.exp(theta[d + 1])
        k = self._kernel(self.x, self.x, self.lengths, self.signal)
        k += (self.nugget**2 + 1e-10) * np.eye(len(self.y))
        self._chol = np.linalg.cholesky(k)
        self._kinv = np.linalg.inv(k)
        self._alpha = self._kinv @ self.y

    def predict(self, x) -> tuple[np.ndarray, np.ndarray]:
        """Mean and standard deviation (of the latent function) at the rows of ``x``."""
        x = np.atleast_2d(np.asarray(x, dtype=float))
        ks = self._kernel(x, self.x, self.lengths, self.signal)
        mean = ks @ self._alpha
        v = np.linalg.solve(self._chol, ks.T)
        var = np.maximum(self.signal - np.sum(v**2, axis=0), 0.0)
        return self.mean + self.scale * mean, self.scale * np.sqrt(var)

    def loo(self) -> np.ndarray:
        """Leave-one-out means at the training points (hyperparameters kept)."""
        return self.mean + self.scale * (self.y - self._alpha / np.diag(self._kinv))
