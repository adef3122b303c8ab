"""Second-generation Vold-Kalman order filter: several orders jointly, bandwidth settable.

Model (Vold & Leuridan 1993; Tůma 2005, "Setting the passband width in the Vold-Kalman order
tracking filter"): the signal ``y[n]`` (speed fluctuation, rpm) is a sum of order components
plus noise,

    y[n] = Σ_k Re(x_k[n] exp(j 2π o_k θ[n])) + η[n],

where ``θ`` is the reference shaft angle in revolutions (:func:`reference_angle_rev`) and
``x_k = a_k + j b_k`` the slowly varying complex envelope of order ``o_k``: ``|x_k|`` is the
**peak** amplitude, ``arg x_k`` the phase against ``o_k θ``. The envelopes minimise

    Σ_n (y[n] − Σ_k Re(x_k c_k))² + Σ_k Σ_m r_k[m]² |∇^s x_k[m]|²

with ``∇^s`` the ``s``-th order difference (the structural equation; ``s = 2`` by default). The
data term is written in real form (``a_k``, ``b_k`` as unknowns), so the negative-frequency
image of each order needs no filtering and orders are separated jointly even when their bands
overlap (close orders such as 3 and 3.5, which share the data equation).

The normal equations are a symmetric positive definite banded system: unknowns interleaved per
sample give a half-bandwidth of ``2 K s`` for ``K`` orders. It is assembled directly in banded
storage (never a dense matrix) and solved by banded Cholesky, both in one compiled kernel
(numba; the same arithmetic as ``scipy.linalg.solveh_banded`` on :func:`_banded_system`'s
storage, to float rounding; numba is imported on the first solve, not with this module);
:func:`vkf_normal_matrix` gives the same system as a ``scipy.sparse`` matrix.

**Bandwidth.** For a constant-frequency order the filter acts on the envelope as the low-pass
``H(f) = 1 / (1 + 2 r² (2 sin(π f / fs))^(2s))``; ``bandwidth_hz`` is the full −3 dB width
``B`` of the pass band around the order frequency (±B/2), giving
``r² = (√2 − 1) / (2 (2 sin(π B / (2 fs)))^(2s))``. ``bandwidth_fraction`` instead sets
``B = fraction × order frequency`` (constant-percentage bandwidth; ``r`` then varies along the
run). A wider band follows faster envelope changes (fast sweeps, sharp resonances) and lets in
more noise.

**Decimation.** When the sample rate is far above the highest order frequency, the fluctuation
is low-passed (zero-phase Butterworth) and decimated by an integer factor before the solve so
that about 3 samples remain per period of the highest order frequency plus band; envelopes are
interpolated back to the full rate. This changes nothing in band and makes 51.2 kHz records
cheap.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from .errors import TrackingError
from .fluctuation import butter_filtfilt

DEFAULT_FILTER_ORDER = 2
# Samples kept per period of the highest order frequency plus band when decimating: with the
# 16th-order anti-alias low-pass at 0.9 of the new Nyquist frequency (1.35 × that top) the top
# of the band loses 0.01 % (twice (1 / 1.35)^32 / 2, zero phase); what folds back lands near
# the new Nyquist frequency, far from every order tracked.
SAMPLES_PER_PERIOD = 3.0
ANTI_ALIAS_ORDER = 16


@dataclass
class VoldKalmanResult:
    """Envelopes of the orders on the full-rate time base.

    ``envelope[i]`` is the complex envelope of ``orders[i]`` (rpm, peak; phase in rad against
    ``orders[i] × θ``); ``waveform_rpm[i] = Re(envelope · exp(j 2π o θ))`` the order waveform.
    """

    orders: tuple[float, ...]
    envelope: np.ndarray  # complex, shape (K, N)
    angle_rev: np.ndarray  # reference angle (rev) of each sample, shape (N,)
    bandwidth_hz: np.ndarray  # full −3 dB width per order (constant) or nan when proportional
    filter_order: int
    decimation: int

    @property
    def waveform_rpm(self) -> np.ndarray:
        """Order waveforms ``Re(envelope · exp(j 2π o θ))`` (rpm), shape (K, N); computed on
        demand (a complex exponential per sample and order)."""
        phase = 2 * np.pi * np.outer(self.orders, self.angle_rev)
        return self.envelope.real * np.cos(phase) - self.envelope.imag * np.sin(phase)

    @property
    def amplitude_rpm(self) -> np.ndarray:
        """Peak amplitude envelope of each order (rpm)."""
        return np.abs(self.envelope)

    @property
    def phase_deg(self) -> np.ndarray:
        """Phase of each order against ``order × θ`` (degrees, −180…180)."""
        return np.rad2deg(np.angle(self.envelope))

    def take(self, rows) -> VoldKalmanResult:
        """Only the orders at ``rows`` (indices into ``orders``): e.g. the ones of interest of a
        joint fit whose other orders model neighbours that would otherwise leak into them."""
        rows = [int(i) for i in rows]
        return replace(
            self,
            orders=tuple(self.orders[i] for i in rows),
            envelope=self.envelope[rows],
            bandwidth_hz=self.bandwidth_hz[rows],
        )


def _difference_coefficients(s: int) -> np.ndarray:
    from math import comb

    return np.array([(-1) ** (s - i) * comb(s, i) for i in range(s + 1)], dtype=float)


def weight_for_bandwidth(bandwidth_hz: np.ndarray | float, rate_hz: float, s: int) -> np.ndarray:
    """Structural weight ``r²`` giving a full −3 dB bandwidth ``bandwidth_hz`` (see module doc)."""
    bandwidth_hz = np.asarray(bandwidth_hz, dtype=float)
    if np.any(bandwidth_hz <= 0) or np.any(bandwidth_hz >= rate_hz):
        raise TrackingError(
            f"Vold-Kalman bandwidth must be between 0 and the sample rate ({rate_hz:g} Hz)"
        )
    x = 2.0 * np.sin(np.pi * bandwidth_hz / (2.0 * rate_hz))
    return (np.sqrt(2.0) - 1.0) / (2.0 * x ** (2 * s))


def _banded_system(
    phases: np.ndarray, weights: np.ndarray, s: int
) -> tuple[np.ndarray, np.ndarray]:
    """Lower banded storage of the normal matrix and the carrier matrix ``g`` (N, 2K)."""
    k_orders, n = phases.shape
    m = 2 * k_orders
    g = np.empty((n, m))
    g[:, 0::2] = np.cos(phases).T
    g[:, 1::2] = -np.sin(phases).T
    bw = m * s
    ab = np.zeros((bw + 1, n * m))
    # Data term: g gᵀ per sample (offsets 0 … m−1 within a sample's block).
    for d in range(m):
        block = g[:, d:] * g[:, : m - d]  # (n, m−d): A[q+d, q] = g_{q+d} g_q
        view = ab[d].reshape(n, m)
        view[:, : m - d] += block
    # Structural term Dᵀ W D per variable, W = r² per difference row.
    coef = _difference_coefficients(s)
    rows = n - s
    for v in range(m):
        k = v // 2
        w = weights[k]
        for e in range(s + 1):
            diag = np.zeros(n)
            for b in range(s + 1 - e):
                # Row m couples samples m+b and m+b+e with weight d_b d_{b+e}.
                diag[b : b + rows] += coef[b] * coef[b + e] * w[:rows]
            ab[e * m].reshape(n, m)[:, v] += diag
    return ab, g


_COMPILED: list = []  # the compiled kernel, made on first use (numba is imported only then)


def _solve_banded_kernel(orders, angle_rev, weights, y, coef):
    """The compiled :func:`_solve_banded_python` (numba, cached on disk).

    numba is imported on the first Vold-Kalman solve, not with the module: the map method of
    ``torsion track`` never loads it (0.16 s of start-up, issue 16).
    """
    if not _COMPILED:
        from numba import njit

        _COMPILED.append(njit(cache=True, nogil=True)(_solve_banded_python))
    return _COMPILED[0](orders, angle_rev, weights, y, coef)


def _solve_banded_python(orders, angle_rev, weights, y, coef):  # pragma: no cover - compiled
    """Assemble the normal equations in banded storage and solve them (banded Cholesky).

    The same system as :func:`_banded_system` (data term ``g gᵀ`` per sample, structural term
    ``Dᵀ W D`` per unknown; unknowns interleaved per sample), stored by column with the
    diagonal first, ``ab[j, d] = A[j + d, j]``, factorised in place as ``L Lᵀ`` and solved for
    ``rhs = g y``. Returns the unknowns, shape ``(n, 2K)``.
    """
    k_orders = orders.shape[0]
    n = angle_rev.shape[0]
    m = 2 * k_orders
    s = coef.shape[0] - 1
    bw = m * s
    size = n * m
    ab = np.zeros((size, bw + 1))
    rhs = np.empty(size)
    g = np.empty(m)
    two_pi = 2.0 * np.pi
    for i in range(n):
        for k in range(k_orders):
            ph = two_pi * orders[k] * angle_rev[i]
            g[2 * k] = np.cos(ph)
            g[2 * k + 1] = -np.sin(ph)
        base = i * m
        for a in range(m):
            rhs[base + a] = g[a] * y[i]
            for b in range(a + 1):  # A[base + a, base + b], a ≥ b
                ab[base + b, a - b] += g[a] * g[b]
    rows = n - s
    for v in range(m):
        k = v // 2
        for e in range(s + 1):
            for b in range(s + 1 - e):
                c = coef[b] * coef[b + e]
                for r in range(rows):
                    ab[(b + r) * m + v, e * m] += c * weights[k, r]
    # Banded Cholesky, column by column (right-looking).
    for j in range(size):
        d = np.sqrt(ab[j, 0])
        ab[j, 0] = d
        inv = 1.0 / d
        top = min(bw, size - 1 - j)
        col = ab[j]
        for r in range(1, top + 1):
            col[r] *= inv
        for c in range(1, top + 1):
            lc = col[c]
            target = ab[j + c]
            for r in range(c, top + 1):
                target[r - c] -= col[r] * lc
    # L z = rhs, then Lᵀ u = z (in place).
    for j in range(size):
        rhs[j] /= ab[j, 0]
        zj = rhs[j]
        top = min(bw, size - 1 - j)
        for r in range(1, top + 1):
            rhs[j + r] -= ab[j, r] * zj
    for j in range(size - 1, -1, -1):
        acc = rhs[j]
        top = min(bw, size - 1 - j)
        for r in range(1, top + 1):
            acc -= ab[j, r] * rhs[j + r]
        rhs[j] = acc / ab[j, 0]
    return rhs.reshape(n, m)


def vkf_normal_matrix(
    angle_rev: np.ndarray,
    orders: tuple[float, ...],
    rate_hz: float,
    bandwidth_hz: float,
    filter_order: int = DEFAULT_FILTER_ORDER,
):
    """The normal matrix of the filter as a ``scipy.sparse`` CSR matrix (for checks, small N).

    Unknowns are interleaved per sample: ``[a_1, b_1, …, a_K, b_K]`` at sample 0, then sample 1…
    """
    from scipy import sparse

    phases = 2 * np.pi * np.outer(orders, angle_rev)
    n = len(angle_rev)
    r2 = np.full((len(orders), n), float(weight_for_bandwidth(bandwidth_hz, rate_hz, filter_order)))
    ab, _ = _banded_system(phases, r2, filter_order)
    size = ab.shape[1]
    diagonals = [ab[d, : size - d] for d in range(ab.shape[0])]
    lower = sparse.diags(diagonals, offsets=[-d for d in range(ab.shape[0])], format="csr")
    upper = sparse.diags(diagonals[1:], offsets=list(range(1, ab.shape[0])), format="csr")
    return (lower + upper).tocsr()


def vold_kalman(
    fluctuation: np.ndarray,
    rate_hz: float,
    angle_rev: np.ndarray,
    orders: tuple[float, ...] | list[float],
    bandwidth_hz: float | np.ndarray | None = None,
    bandwidth_fraction: float | None = None,
    filter_order: int = DEFAULT_FILTER_ORDER,
    decimate: bool = True,
) -> VoldKalmanResult:
    """Extract ``orders`` of ``fluctuation`` (rpm) jointly with a 2nd-generation Vold-Kalman filter.

    ``angle_rev`` is the reference shaft angle (revolutions) at each sample. Give the band as
    ``bandwidth_hz`` (full −3 dB width in Hz: one value, one per order, or an array of shape
    ``(len(orders), len(fluctuation))`` varying along the run) or ``bandwidth_fraction`` (full
    width as a fraction of each order's instantaneous frequency). Returns complex envelopes
    whose modulus is the **peak** amplitude in rpm (RMS = peak / sqrt 2); orders tracked only to
    model their neighbours are dropped with :meth:`VoldKalmanResult.take`.
    """
    orders = tuple(float(o) for o in orders)
    _check_orders(orders, bandwidth_hz, bandwidth_fraction, filter_order)
    y = np.asarray(fluctuation, dtype=float)
    angle_rev = np.asarray(angle_rev, dtype=float)
    n_full = len(y)
    if len(angle_rev) != n_full:
        raise TrackingError("the angle and the fluctuation must have the same samples")
    if n_full < 16:
        raise TrackingError(f"the run is too short for the Vold-Kalman filter ({n_full} samples)")
    rev_hz = np.abs(np.gradient(angle_rev)) * rate_hz  # reference rev/s at each sample
    order_hz = np.outer(np.abs(orders), rev_hz)  # (K, N)
    band = _band(order_hz, bandwidth_hz, bandwidth_fraction)
    f_top = float(np.max(order_hz + band))
    q = max(1, int(rate_hz // (SAMPLES_PER_PERIOD * f_top))) if decimate else 1
    if q > 1:
        y_d = butter_filtfilt(ANTI_ALIAS_ORDER, 0.9 * rate_hz / (2 * q), rate_hz, y)[::q]
    else:
        y_d = y
    angle_d = angle_rev[::q]
    band_d = band[:, ::q]
    rate_d = rate_hz / q
    if np.max(band_d) >= rate_d / 2:
        raise TrackingError(
            f"Vold-Kalman bandwidth {np.max(band_d):g} Hz is above half the sample rate "
            f"({rate_d / 2:g} Hz)"
        )
    r2 = np.ascontiguousarray(weight_for_bandwidth(band_d, rate_d, filter_order), dtype=float)
    u = _solve_banded_kernel(
        np.array(orders, dtype=float),
        np.ascontiguousarray(angle_d),
        r2,
        np.ascontiguousarray(y_d, dtype=float),
        _difference_coefficients(filter_order),
    )
    if not np.all(np.isfinite(u)):
        raise TrackingError(
            "the Vold-Kalman normal equations are not positive definite (band too narrow for "
            "the float precision, or a non-finite fluctuation)"
        )
    env = _full_rate((u[:, 0::2] + 1j * u[:, 1::2]).T, n_full, q)
    constant = np.all(band == band[:, :1], axis=1)
    bandwidths = np.where(constant, band[:, 0], np.nan)
    return VoldKalmanResult(orders, env, angle_rev, bandwidths, filter_order, q)


def _check_orders(orders, bandwidth_hz, bandwidth_fraction, filter_order) -> None:
    if not orders:
        raise TrackingError("give at least one order to the Vold-Kalman filter")
    if len(set(orders)) != len(orders):
        raise TrackingError(f"orders must be distinct, found {list(orders)}")
    if (bandwidth_hz is None) == (bandwidth_fraction is None):
        raise TrackingError("give the Vold-Kalman band as bandwidth_hz or bandwidth_fraction")
    if filter_order not in (1, 2, 3):
        raise TrackingError(f"Vold-Kalman filter order must be 1, 2 or 3, found {filter_order}")


def _band(order_hz: np.ndarray, bandwidth_hz, bandwidth_fraction) -> np.ndarray:
    """The full −3 dB band [Hz] of each order at each sample, shape of ``order_hz``."""
    if bandwidth_hz is not None:
        band = np.broadcast_to(
            np.asarray(bandwidth_hz, dtype=float).reshape(
                (-1, 1) if np.ndim(bandwidth_hz) == 1 else np.shape(bandwidth_hz)
            ),
            order_hz.shape,
        )
    else:
        if not 0 < bandwidth_fraction < 1:
            raise TrackingError(
                f"Vold-Kalman bandwidth fraction must be in (0, 1), found {bandwidth_fraction}"
            )
        band = np.maximum(order_hz * bandwidth_fraction, 1e-3)
    if np.any(~np.isfinite(band)) or np.any(band <= 0):
        raise TrackingError("Vold-Kalman bandwidth must be positive and finite")
    return band


def _full_rate(env_d: np.ndarray, n_full: int, q: int) -> np.ndarray:
    """Envelopes decimated by ``q`` back on the full-rate samples (linear interpolation)."""
    if q == 1:
        return env_d
    t_full = np.arange(n_full, dtype=float)
    t_d = t_full[::q]
    env = np.empty((len(env_d), n_full), dtype=complex)
    for i in range(len(env_d)):
        env[i].real = np.interp(t_full, t_d, env_d[i].real)
        env[i].imag = np.interp(t_full, t_d, env_d[i].imag)
    return env
