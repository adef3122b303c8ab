"""How a calibration's like-for-like simulations are handed to the executor.

Two rules, both measured by the executor's timeline (:func:`calib.executor.timeline_summary`):

- **Longest first.** A batch of simulations on a few workers ends when its last task does; a
  long run-up started last keeps one worker busy while the others wait. Within a batch the
  tasks are submitted in the order of their expected length (:func:`expected_seconds`: the
  simulated time of the case, from its measured run), the longest first (list scheduling after
  Graham, "Bounds on multiprocessing timing anomalies", SIAM J. Appl. Math. 17 (1969) 416:
  within 4/3 of the best schedule). The results come back in the callers' order.
- **Surrogate steps on the workers.** A corrected surrogate's evaluation with amplitude
  targets solves the order response of every case (10-25 ms a case, against about a
  millisecond to ship the case models and return the numbers): on a local pool its fits'
  evaluations go to the workers, one task per case (:func:`surrogate_on_workers`).
  Frequencies alone (a modal solve, about a millisecond) stay in the calling process, and so
  does every surrogate evaluation on dask.
- **Never twice.** The simulations are deterministic: a run asked for again with the same
  parameter values, free set and case (the nuisance stage's reference runs at the start values
  are the corrected surrogate's first iterate) is taken from :class:`CorrectionRuns` instead of
  being simulated again.
"""

from __future__ import annotations

import numpy as np


def expected_seconds(model) -> float:
    """A simulation's expected length, for ordering only (its simulated time, seconds): a
    run-up's measured duration plus the pedal's lead and ramp, a tip-in's hold and ramp."""
    case = model.case
    return float(case.duration_s + case.onset_lead_s + case.ramp_s)


def surrogate_on_workers(models, executor) -> bool:
    """Whether a surrogate (corrected) objective's evaluations are worth a worker each: a
    local pool of more than one worker, and an order response to solve (an amplitude target).
    Not on dask: a task's round trip through the scheduler (several ms, more on a loaded
    machine, where the scheduler competes with the workers) eats what the workers gain."""
    if getattr(executor, "kind", "") != "local" or getattr(executor, "workers", 1) < 2:
        return False
    return any(o.quantity == "amplitude" for m in models for o in m.observations)


def longest_first(costs) -> list[int]:
    """The indices of ``costs`` from the largest to the smallest (ties in their order)."""
    return sorted(range(len(costs)), key=lambda i: -float(costs[i]))


def map_longest_first(executor, fn, items, costs) -> list:
    """``executor.map(fn, items)`` with the items submitted longest first (``costs``: one
    expected length per item); the results in the order of ``items``."""
    items = list(items)
    order = longest_first(costs)
    results = executor.map(fn, [items[i] for i in order])
    out: list = [None] * len(items)
    for i, result in zip(order, results, strict=True):
        out[i] = result
    return out


def _key(free, values, model) -> tuple:
    """What a correction run depends on besides the calibration's base parameters: the free
    set (what :func:`calib.free.apply` reads of it), the exact values and the case."""
    names = tuple((f.name, tuple(f.keys), f.kind, float(f.initial), f.index) for f in free)
    return names, np.asarray(values, dtype=float).tobytes(), model.case.name


class CorrectionRuns:
    """The like-for-like runs of one calibration (``correction_task``: nonlinear and linear
    predictions of a case at given values), each simulated once, batches longest first.
    ``simulated``: how many ran; ``reused``: how many were asked for again."""

    def __init__(self, executor, base):
        self.executor, self.base = executor, base
        self._done: dict[tuple, tuple[np.ndarray, np.ndarray]] = {}
        self.simulated = 0
        self.reused = 0

    def run(self, calls) -> list[tuple[np.ndarray, np.ndarray]]:
        """``calls``: ``(free, values, case model)`` triples; their (nonlinear, linear)
        predictions in order, the new ones simulated as one batch on the executor."""
        from .predict import correction_task

        calls = list(calls)
        keys = [_key(free, values, model) for free, values, model in calls]
        todo = {}
        for key, call in zip(keys, calls, strict=True):
            if key not in self._done and key not in todo:
                todo[key] = call
        self.reused += len(calls) - len(todo)
        if todo:
            batch = [(self.base, f, x, m) for f, x, m in todo.values()]
            costs = [expected_seconds(m) for _, _, m in todo.values()]
            results = map_longest_first(self.executor, correction_task, batch, costs)
            self.simulated += len(batch)
            self._done.update(zip(todo, results, strict=True))
        return [self._done[key] for key in keys]
