"""The clutch design's defaults, in one light module (no numpy): :mod:`calib.design` uses
them and ``torsion optimize clutch --help`` is written from them (a test compares the two)."""

from __future__ import annotations

DESIGN_KEYS = ("damper.main_stiffness", "damper.main_hysteresis")
# the study's two variables: main stiffness 0.8-1.2 x (the study's optimum, 42.1 -> 38.13 Hz,
# is 0.80 x the stiffness of 42.1 Hz: model-reconstruction 3.1), main hysteresis 0.5-2.5 x
DEFAULT_FACTORS = {"damper.main_stiffness": (0.8, 1.2), "damper.main_hysteresis": (0.5, 2.5)}
PLAUSIBLE_SD = 4.0  # another variable's default bounds: ± this many prior sd …
PLAUSIBLE_MIN = 0.2  # … and at least ± 20 %
DESIGN_METHODS = ("sa", "ga", "pso")
AGGREGATES = ("worst", "weighted")
STATISTICS = ("mean", "p90")
CONSTRAINTS = ("stop", "slip", "capacity")
TOLERANCE = 0.05  # surrogate against nonlinear, relative
PENALTY = 10.0  # penalised objective: peak x (1 + PENALTY x the sum of positive margins)
CONSTRAINT_KAPPA = 1.0  # a candidate is feasible when every emulated margin + this sd is <= 0
CONSTRAINT_NUGGET = 1e-3  # margins are interpolated (a nugget this small, relative)
EXPLORE_KAPPA = 2.0  # exploration candidate: minimum of exp(mean - kappa sd) of log peak
END_RPM = 2000.0  # the study's run-up: 650-2000 rpm
ROUNDS = 8
PARETO = 4
POPULATION = 30  # the study's populations
ITERATIONS = 20


def defaults_text() -> str:
    """The default ranges in words (the help's)."""
    return ", ".join(f"{k} {lo:g}-{hi:g} x" for k, (lo, hi) in DEFAULT_FACTORS.items())
