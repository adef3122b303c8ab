"""torsion.numerics.brentq is scipy.optimize.brentq step for step: the same root to the last bit
(truth: scipy itself, on textbook roots and random cubics), the same errors."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq as scipy_brentq

from torsion.numerics import brentq

CASES = [
    (lambda x: x**3 - 2 * x - 5, 2.0, 3.0),  # Wallis's cubic, root 2.0945514815423265
    (lambda x: math.cos(x) - x, 0.0, 1.0),  # the Dottie number 0.7390851332151607
    (lambda x: math.exp(x) - 10.0, 0.0, 5.0),  # ln 10
    (lambda x: math.tanh(50 * (x - 0.3)), -1.0, 1.0),  # a steep step
    (lambda x: x - 1e9, 0.0, 2e9),  # a large root: the relative tolerance acts
    (math.sin, 3.0, 4.0),  # pi
]


@pytest.mark.parametrize(("f", "a", "b"), CASES)
@pytest.mark.parametrize("xtol", [2e-12, 1e-6, 1e-15])
def test_same_root_as_scipy_to_the_last_bit(f, a, b, xtol):
    assert brentq(f, a, b, xtol=xtol) == scipy_brentq(f, a, b, xtol=xtol)


def test_known_roots():
    assert brentq(math.sin, 3.0, 4.0) == pytest.approx(math.pi, abs=2e-12)
    assert brentq(lambda x: math.cos(x) - x, 0.0, 1.0) == pytest.approx(
        0.7390851332151607, abs=2e-12
    )


def test_random_cubics_match_scipy():
    rng = np.random.default_rng(0)
    checked = 0
    for _ in range(200):
        c = rng.normal(size=4)

        def f(x, c=c):
            return ((c[0] * x + c[1]) * x + c[2]) * x + c[3]

        if f(-10.0) * f(10.0) > 0:
            continue
        assert brentq(f, -10.0, 10.0, xtol=1e-12) == scipy_brentq(f, -10.0, 10.0, xtol=1e-12)
        checked += 1
    assert checked > 50


def test_errors_like_scipys():
    with pytest.raises(ValueError, match="different signs"):
        brentq(lambda x: x * x + 1.0, -1.0, 1.0)
    with pytest.raises(ValueError, match="xtol too small"):
        brentq(math.sin, 3.0, 4.0, xtol=0.0)
    with pytest.raises(RuntimeError, match="Failed to converge"):
        brentq(lambda x: (x - 1e-3) ** 5, -1.0, 2.0, maxiter=5)
