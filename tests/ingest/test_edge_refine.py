"""Edge times refined by a least-squares cubic through the flank (``ingest.edge_refine``),
against the known crossing times of synthetic pickup signals."""

from __future__ import annotations

import numpy as np
import pytest
from torsion.ingest.edges import INIT_SAMPLES, EdgeDetector

RATE = 51_200.0
FREQ = 800.0  # tooth frequency [Hz]: 64 samples per period
PHASE = 0.3


def _signal(shape: str, noise: float, n: int = 200_000, seed: int = 1) -> np.ndarray:
    t = np.arange(n) / RATE
    phase = 2 * np.pi * FREQ * t + PHASE
    clean = {"sine": np.sin(phase), "square": np.tanh(20 * np.sin(phase))}[shape]
    rng = np.random.default_rng(seed)
    return (clean + rng.normal(0.0, noise, n)).astype(np.float32)


def _errors(edges_s: np.ndarray, n: int) -> np.ndarray:
    """Each edge's error [samples] against the nearest true upward zero crossing."""
    true = (np.arange(1, int(FREQ * n / RATE)) - PHASE / (2 * np.pi)) / FREQ
    inner = edges_s[(edges_s > 0.01) & (edges_s < n / RATE - 0.01)]
    k = np.clip(np.searchsorted(true, inner), 1, len(true) - 1)
    nearest = np.where(abs(inner - true[k]) < abs(inner - true[k - 1]), true[k], true[k - 1])
    return (inner - nearest) * RATE


def _edges(x: np.ndarray, refine: bool, chunk: int | None = None) -> np.ndarray:
    """Edges of ``x`` fed whole or, after the detector's first ``INIT_SAMPLES`` (its start
    values and the pulse shape come from them), in chunks of ``chunk`` samples."""
    detector = EdgeDetector(RATE, refine=refine)
    step = chunk or len(x)
    head = INIT_SAMPLES if chunk else len(x)
    detector.feed(x[:head])
    for i in range(head, len(x), step):
        detector.feed(x[i : i + step])
    return detector.edge_times_s()


def test_noisy_sine_edges_reach_the_least_squares_variance():
    """Noise sigma on a unit sine: the cubic's intercept over n samples has the variance
    9 sigma^2 / (4 n s^2) (s the slope per sample); the two-sample time is much worse."""
    sigma = 0.05
    x = _signal("sine", sigma)
    linear = _errors(_edges(x, refine=False), len(x))
    refined = _errors(_edges(x, refine=True), len(x))
    assert len(linear) == len(refined)
    slope = 2 * np.pi * FREQ / RATE  # per sample, unit amplitude
    n = 2 * round(0.2 * RATE / FREQ)  # the window: 0.2 periods each way
    expected = np.sqrt(9.0 / (4.0 * n)) * sigma / slope
    rms = float(np.sqrt(np.mean((refined - refined.mean()) ** 2)))
    assert rms == pytest.approx(expected, rel=0.3)
    assert rms < 0.5 * float(np.sqrt(np.mean((linear - linear.mean()) ** 2)))


def test_clean_sine_edges_stay_exact():
    x = _signal("sine", 0.0)
    refined = _errors(_edges(x, refine=True), len(x))
    assert np.ptp(refined) < 0.01  # samples: a constant offset at most, no pattern


def test_square_wave_keeps_the_linear_times():
    """A steep pulse has no flank to fit: its edges are the two-sample times."""
    x = _signal("square", 0.05)
    np.testing.assert_array_equal(_edges(x, refine=True), _edges(x, refine=False))


def test_chunked_stream_gives_the_same_edges():
    x = _signal("sine", 0.05, n=60_000)
    whole = _edges(x, refine=True)
    for chunk in (997, 4096, 25_000):
        np.testing.assert_allclose(_edges(x, refine=True, chunk=chunk), whole, atol=1e-12)


def test_take_edges_hands_out_each_edge_once():
    x = _signal("sine", 0.05, n=60_000)
    detector = EdgeDetector(RATE)
    detector.feed(x[:INIT_SAMPLES])
    taken = [detector.take_edges()]
    for i in range(INIT_SAMPLES, len(x), 5000):
        detector.feed(x[i : i + 5000])
        taken.append(detector.take_edges())
    taken.append(detector.edge_times_s())
    np.testing.assert_allclose(np.concatenate(taken), _edges(x, refine=True), atol=1e-12)
