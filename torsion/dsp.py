"""Light signal processing on numpy alone: what the tracking path needs of scipy, without the
second of importing :mod:`scipy.signal` and :mod:`scipy.interpolate` (issue 16, light start-up).

Drop-in for the calls the workbench makes, same signatures and the same numbers to rounding:

- :func:`butter` — a digital Butterworth low-pass as second-order sections, designed as
  :func:`scipy.signal.butter` does it (analog prototype poles, pre-warped cut-off, bilinear
  transform, zeros at z = −1, conjugate poles paired per section, the sections ordered by pole
  radius, the gain in the first section). Other band types go to scipy.
- :func:`sosfiltfilt` — zero-phase filtering of a 1-D signal as
  :func:`scipy.signal.sosfiltfilt`: the same odd extension and default pad length, each pass
  started in the steady state of its first sample (scipy's ``sosfilt_zi × x[0]``). A stable
  linear filter started in the steady state of ``x0`` gives ``x0 · H(1)`` plus its zero-state
  response to ``x − x0``; the zero-state response is computed as a product in the frequency
  domain (FFT) on a length that holds the signal and the filter's impulse response until it
  has decayed below 1e-18, so the circular convolution equals the linear one to rounding.
- :class:`CubicSpline` — a not-a-knot cubic spline through samples at ``0, 1, …, n − 1`` (the
  only abscissae the tracking uses): the second derivatives solve the tridiagonal system
  ``M[i−1] + 4 M[i] + M[i+1] = 6 Δ²y[i]`` as a particular solution (the Green's function of the
  bi-infinite system, ``z^|k| / (2√3)`` with ``z = √3 − 2``, truncated where it is below 1e-18)
  plus the two homogeneous solutions ``z^i`` and ``z^(n−1−i)`` fitted to the not-a-knot end
  conditions. Other abscissae go to scipy.

Inside :func:`compiled_filters` (the Vold–Kalman path of the tracking, which loads numba for its
solver anyway) the zero-state responses of :func:`sosfiltfilt` are computed by a compiled
recursion (direct form II transposed, as scipy's ``sosfilt``; numba, compiled on first use and
cached) instead of the FFT product: the same numbers to rounding, 3–5× faster on long low-pass
filters such as the 2 Hz speed trend. Everywhere else nothing imports numba.

``signal`` and ``interpolate`` are namespaces with these names, so a module can write
``from torsion.dsp import interpolate, signal`` in place of ``from scipy import interpolate,
signal``. Checked against scipy in ``tests/startup/test_dsp.py``.
"""

from __future__ import annotations

import contextlib
import contextvars
import math
from types import SimpleNamespace

import numpy as np

_Z = math.sqrt(3.0) - 2.0  # pole of the uniform cubic-spline system
_GREEN = _Z ** np.abs(np.arange(-34, 35)) / (2.0 * math.sqrt(3.0))  # |z|^34 < 1e-19


def butter(N, Wn, btype="low", analog=False, output="ba", fs=None):
    """:func:`scipy.signal.butter` for digital low-pass second-order sections; anything else
    is passed to scipy."""
    if analog or output != "sos" or btype not in ("low", "lowpass") or np.ndim(Wn) != 0:
        from scipy import signal as _signal

        return _signal.butter(N, Wn, btype=btype, analog=analog, output=output, fs=fs)
    n = int(N)
    wn = float(Wn)
    if fs is not None:
        wn = 2.0 * wn / float(fs)
    if not 0.0 < wn < 1.0:
        raise ValueError("Digital filter critical frequencies must be 0 < Wn < 1")
    # analog prototype (buttap), pre-warped cut-off, lp2lp, bilinear transform (fs = 2)
    poles = -np.exp(1j * np.pi * np.arange(-n + 1, n, 2) / (2 * n))
    warped = 4.0 * math.tan(math.pi * wn / 2.0)
    poles = warped * poles
    gain = warped**n
    fs2 = 4.0
    z_poles = (fs2 + poles) / (fs2 - poles)
    gain = float(np.real(gain / np.prod(fs2 - poles)))
    return _zpk_lowpass_sos(z_poles, gain)


def _zpk_lowpass_sos(poles: np.ndarray, gain: float) -> np.ndarray:
    """Sections of all-zeros-at-−1 ``poles``: conjugate pairs, ordered by radius (the pole
    nearest the unit circle last, as scipy's ``zpk2sos``), the gain in the first section."""
    upper = poles[np.imag(poles) > 1e-14 * np.abs(poles)]
    real = np.real(poles[np.abs(np.imag(poles)) <= 1e-14 * np.abs(poles)])
    sections = []
    for p in sorted(upper, key=lambda p: abs(p)):
        sections.append((abs(p), [1.0, 2.0, 1.0, 1.0, -2.0 * p.real, abs(p) ** 2]))
    if len(real) == 1:
        sections.append((abs(real[0]), [1.0, 1.0, 0.0, 1.0, -real[0], 0.0]))
    elif len(real) > 1:  # pragma: no cover - a Butterworth prototype has at most one real pole
        raise ValueError("more than one real pole")
    sections.sort(key=lambda s: s[0])
    sos = np.array([s[1] for s in sections], dtype=float)
    sos[0, :3] *= gain
    return sos


_RESPONSES: dict = {}  # (sections, transform length) -> (frequency response, decay length)


def _frequency_response(sos: np.ndarray, size: int) -> np.ndarray:
    """``H`` at the ``size // 2 + 1`` rfft frequencies of a length-``size`` transform (kept
    for the last few filters: every channel of a run uses the same one)."""
    key = (sos.tobytes(), size)
    h = _RESPONSES.get(key)
    if h is None:
        w = np.exp(-2j * np.pi * np.arange(size // 2 + 1) / size)
        h = np.ones_like(w)
        for b0, b1, b2, _, a1, a2 in sos:
            h *= (b0 + w * (b1 + w * b2)) / (1.0 + w * (a1 + w * a2))
        if len(_RESPONSES) >= 8:
            _RESPONSES.pop(next(iter(_RESPONSES)))
        _RESPONSES[key] = h
    return h


def _decay_length(sos: np.ndarray) -> int:
    """Samples until the cascade's impulse response is below 1e-18 of its size (e^−42, with
    room for the polynomial factors of clustered poles)."""
    radius = 0.0
    for _, _, _, _, a1, a2 in sos:
        roots = np.roots([1.0, a1, a2]) if a2 != 0 else np.array([-a1])
        radius = max(radius, float(np.max(np.abs(roots))))
    if radius >= 1.0:
        raise ValueError("sosfiltfilt: the filter is not stable")
    if radius == 0.0:
        return 4 * len(sos) + 8
    return math.ceil(-42.0 / math.log(radius)) + 8 * len(sos) + 64


def _fast_length(n: int) -> int:
    """The smallest 2^a 3^b 5^c >= n (a fast FFT length)."""
    best = 1 << (n - 1).bit_length()
    f5 = 1
    while f5 < best:
        f35 = f5
        while f35 < best:
            m = f35
            while m < n:
                m *= 2
            best = min(best, m)
            f35 *= 3
        f5 *= 5
    return best


def _zero_state(sos: np.ndarray, x: np.ndarray, tail: int) -> np.ndarray:
    size = _fast_length(len(x) + tail)
    spectrum = np.fft.rfft(x, size) * _frequency_response(sos, size)
    return np.fft.irfft(spectrum, size)[: len(x)]


_COMPILED_FILTERS = contextvars.ContextVar("torsion_dsp_compiled_filters", default=False)
_RECURSION: list = []  # the compiled recursion, made on first use (numba imported only then)


@contextlib.contextmanager
def compiled_filters(enabled: bool = True):
    """Within the block (this thread), :func:`sosfiltfilt` filters by the compiled recursion
    when ``enabled`` (module doc); the FFT product otherwise."""
    token = _COMPILED_FILTERS.set(bool(enabled))
    try:
        yield
    finally:
        _COMPILED_FILTERS.reset(token)


def _sections_recursion(sos, x):  # pragma: no cover - compiled
    """Zero-state response of the cascade ``sos`` (normalised, ``a0 = 1``) to ``x``: each
    section in direct form II transposed with the operations of scipy's ``sosfilt`` (the same
    numbers), all sections advanced sample by sample so that their dependency chains overlap
    (twice as fast as one section after the other for an 8th order)."""
    sections = sos.shape[0]
    b0, b1, b2 = sos[:, 0].copy(), sos[:, 1].copy(), sos[:, 2].copy()
    a1, a2 = sos[:, 4].copy(), sos[:, 5].copy()
    z1 = np.zeros(sections)
    z2 = np.zeros(sections)
    y = np.empty_like(x)
    for i in range(x.shape[0]):
        v = x[i]
        for k in range(sections):
            out = b0[k] * v + z1[k]
            z1[k] = b1[k] * v - a1[k] * out + z2[k]
            z2[k] = b2[k] * v - a2[k] * out
            v = out
        y[i] = v
    return y


def _zero_state_recursive(sos: np.ndarray, x: np.ndarray, tail: int) -> np.ndarray:
    if not _RECURSION:
        from numba import njit

        _RECURSION.append(njit(cache=True, nogil=True)(_sections_recursion))
    return _RECURSION[0](np.ascontiguousarray(sos), np.ascontiguousarray(x, dtype=np.float64))


def sosfiltfilt(sos, x, axis=-1, padtype="odd", padlen=None):
    """:func:`scipy.signal.sosfiltfilt` of a 1-D ``x`` (module doc); others go to scipy."""
    sos = np.atleast_2d(np.asarray(sos, dtype=float))
    x = np.asarray(x)
    if x.ndim != 1 or padtype not in ("odd", None) or sos.shape[1] != 6 or np.any(sos[:, 3] != 1):
        from scipy import signal as _signal

        return _signal.sosfiltfilt(sos, x, axis=axis, padtype=padtype, padlen=padlen)
    x = x.astype(float, copy=False)
    if padtype is None:
        edge = 0
    else:
        zeros = min(int((sos[:, 2] == 0).sum()), int((sos[:, 5] == 0).sum()))
        edge = 3 * (2 * len(sos) + 1 - zeros) if padlen is None else int(padlen)
    if edge > 0:
        if len(x) <= edge:
            raise ValueError(
                f"The length of the input vector x must be greater than padlen, which is {edge}."
            )
        x = np.concatenate((2 * x[0] - x[edge:0:-1], x, 2 * x[-1] - x[-2 : -edge - 2 : -1]))
    dc = float(np.prod(sos[:, :3].sum(axis=1) / sos[:, 3:].sum(axis=1)))
    tail = _decay_length(sos)  # (also the stability check)
    zero_state = _zero_state_recursive if _COMPILED_FILTERS.get() else _zero_state
    y = x[0] * dc + zero_state(sos, x - x[0], tail)
    r = y[::-1]
    y = (r[0] * dc + zero_state(sos, r - r[0], tail))[::-1]
    return y[edge : len(y) - edge] if edge > 0 else y


class CubicSpline:
    """:class:`scipy.interpolate.CubicSpline` (not-a-knot) through ``y`` at ``x = 0, 1, …``
    (module doc); other abscissae, boundary conditions or short inputs go to scipy."""

    def __new__(cls, x, y, axis=0, bc_type="not-a-knot", extrapolate=None):
        x = np.asarray(x, dtype=float)
        y = np.asarray(y)
        n = len(x)
        uniform = (
            n >= 8
            and y.ndim == 1
            and len(y) == n
            and bc_type == "not-a-knot"
            and extrapolate is None
            and x[0] == 0.0
            and np.array_equal(x, np.arange(n, dtype=float))
        )
        if not uniform:
            from scipy import interpolate as _interpolate

            return _interpolate.CubicSpline(
                x, y, axis=axis, bc_type=bc_type, extrapolate=extrapolate
            )
        self = super().__new__(cls)
        self._fit(y.astype(float))
        return self

    def _fit(self, y: np.ndarray) -> None:
        n = len(y)
        d = np.zeros(n)
        d[1:-1] = 6.0 * (y[2:] - 2.0 * y[1:-1] + y[:-2])
        k = (len(_GREEN) - 1) // 2
        p = np.convolve(d, _GREEN)[k : k + n]  # a particular solution of the interior rows
        i = np.arange(n, dtype=float)
        g0 = _Z**i  # homogeneous solutions, decaying from the start and from the end
        g1 = g0[::-1]

        def bc(v, at):  # not-a-knot: v[j] − 2 v[j+1] + v[j+2] = 0 (third derivative continuous)
            return v[at] - 2.0 * v[at + 1] + v[at + 2]

        a = np.array([[bc(g0, 0), bc(g1, 0)], [bc(g0, n - 3), bc(g1, n - 3)]])
        rhs = -np.array([bc(p, 0), bc(p, n - 3)])
        alpha, beta = np.linalg.solve(a, rhs)
        self._y = y
        self._m = p + alpha * g0 + beta * g1
        self._n = n

    def __call__(self, t, nu=0, extrapolate=None):
        if nu != 0 or extrapolate is not None:
            raise NotImplementedError("torsion.dsp.CubicSpline: values only")
        t = np.asarray(t, dtype=float)
        i = np.clip(np.floor(t).astype(np.int64), 0, self._n - 2)
        u = t - i
        v = 1.0 - u
        y, m = self._y, self._m
        return y[i] * v + y[i + 1] * u + ((v**3 - v) * m[i] + (u**3 - u) * m[i + 1]) / 6.0


signal = SimpleNamespace(butter=butter, sosfiltfilt=sosfiltfilt)
interpolate = SimpleNamespace(CubicSpline=CubicSpline)
