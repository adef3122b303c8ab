"""How a calibration's simulations are scheduled (issue 29, item 4).

Truths: a timeline's split of wall time worked out by hand on purpose-made task times; the
serial fit itself for the parallel one (the simulations are deterministic, so a fit whose
simulations and surrogate evaluations run on two workers, longest first, with the nuisance
stage's runs reused by the outer loop, must give the 1-worker fit's numbers to the last digit);
a second, unshared computation for the reused runs.
"""

from __future__ import annotations

import os

import numpy as np
import pytest
from torsion.calib.executor import ProcessExecutor, SerialExecutor, TaskTime, timeline_summary
from torsion.calib.schedule import longest_first, map_longest_first


def _task(submitted, started, finished, received, pid=1):
    return TaskTime("t", submitted, started, finished, received, pid)


def test_timeline_summary_by_hand():
    """Two workers, 10 s: A and B sent at 0, start at 1; B ends at 3 (back at 3.2), A at 5
    (back at 5.5); C sent at 6, runs 6.5-8, back at 8.1. By hand: latency 0-1, 5-5.5,
    6-6.5, 8-8.1 (2.1 s); both busy 1-3 (2 s); one busy 3-5 and 6.5-8 (3.5 s, none queued);
    nothing under way 5.5-6 and 8.1-10 (2.4 s)."""
    tasks = [_task(0, 1, 5, 5.5), _task(0, 1, 3, 3.2), _task(6, 6.5, 8, 8.1)]
    s = timeline_summary(tasks, 0.0, 10.0, 2)
    assert s["latency"] == pytest.approx(2.1)
    assert s["all_busy"] == pytest.approx(2.0)
    assert s["imbalance"] == pytest.approx(3.5)
    assert s["queued"] == 0.0
    assert s["serial"] == pytest.approx(2.4)
    assert s["task_s"] == pytest.approx(7.5)
    assert s["idle_s"] == pytest.approx(3.5 - 3.5 / 2)
    # the identity the benchmark's attribution rests on
    total = s["serial"] + s["latency"] + s["idle_s"] + s["task_s"] / 2
    assert total == pytest.approx(10.0)


def test_a_task_waiting_while_a_worker_is_idle_is_queued():
    """E runs 0-4; F, sent at 0, only starts at 2: 0-2 is queued time (one worker idle)."""
    s = timeline_summary([_task(0, 0, 4, 4), _task(0, 2, 4, 4)], 0.0, 4.0, 2)
    assert s["queued"] == pytest.approx(2.0)
    assert s["all_busy"] == pytest.approx(2.0)
    assert s["imbalance"] == 0.0


def test_pool_tasks_are_timed_in_the_workers():
    pool = ProcessExecutor(2)
    try:
        assert pool.map(abs, [-3, 4, -5]) == [3, 4, 5]
        times = pool.timeline
        assert len(times) == 3
        assert all(t.name == "abs" and t.pid != os.getpid() for t in times)
        assert all(t.submitted <= t.received and t.started <= t.finished for t in times)
    finally:
        pool.close()


class OrderExecutor(SerialExecutor):
    """The serial executor posing as two workers, recording the order items arrive in."""

    def __init__(self):
        self.workers = 2
        self.seen: list = []

    def map(self, fn, items):
        items = list(items)
        self.seen += items
        return super().map(fn, items)


def test_longest_first_submits_by_cost_and_answers_in_order():
    executor = OrderExecutor()
    costs = [1.0, 8.7, 3.0, 8.7, 2.4]
    out = map_longest_first(executor, abs, [-1, -2, -3, -4, -5], costs)
    assert out == [1, 2, 3, 4, 5]
    assert executor.seen == [-2, -4, -3, -5, -1]  # ties in their order
    assert longest_first(costs) == [1, 3, 2, 4, 0]


@pytest.fixture(scope="module")
def two_cases():
    """Two short 10th- and 12th-gear run-ups (700-1050 rpm) with a clutch frequency and a
    gearbox-input 3rd-order peak each (the numbers near the preset's; the fit's truth here is
    the serial fit, not the values)."""
    from torsion.calib.targets import Case, Observation, TargetSet

    cases, obs = [], []
    for gear, hz, peak in ((10, 41.0, 70.0), (12, 36.5, 80.0)):
        case = Case(f"g{gear}_full_wot", gear, "full", 48400.0, 1.0, 900.0, 700.0, 1050.0)
        cases.append(case)
        obs += [
            Observation(case.name, "frequency", hz, 0.3, "clutch"),
            Observation(case.name, "amplitude", peak, 2.0, "clutch", "gearbox_input"),
        ]
    return TargetSet(cases, obs, "two short run-ups")


def _fit(preset, targets, folder, executor, workers):
    from torsion.calib.campaign import Settings, calibrate

    settings = Settings(
        executor=executor, workers=workers, quiet=True, outer_iterations=2, nuisance=False
    )
    return calibrate(
        preset,
        targets,
        folder,
        ["damper.main_stiffness,damper.viscous_damping"],
        settings=settings,
    )


def test_corrected_fit_on_two_workers_is_the_one_worker_fit(tmp_path, two_cases):
    from torsion.model.params import load_parameters

    preset = load_parameters()
    one = _fit(preset, two_cases, tmp_path / "one", "local", 1)
    two = _fit(preset, two_cases, tmp_path / "two", "local", 2)
    assert "2 workers" in two["options"]["executor"]
    for key in ("damper.main_stiffness", "damper.viscous_damping"):
        assert two["parameters"][key]["value"] == one["parameters"][key]["value"]
        assert two["parameters"][key]["stderr"] == one["parameters"][key]["stderr"]
    assert two["cost"] == one["cost"]
    assert two["evaluations"] == one["evaluations"]

    def steps(result):  # the outer loop's iterates, without their times
        history = result["outer"]["history"]
        return [{k: v for k, v in h.items() if k != "elapsed_s"} for h in history]

    assert steps(two) == steps(one)
    np.testing.assert_array_equal(  # every target's residual after the fit (NaN equal to NaN)
        [float(c["residual_after"]) for c in two["cases"]],
        [float(c["residual_after"]) for c in one["cases"]],
    )


def test_the_outer_loop_starts_from_the_nuisance_stages_runs(two_cases):
    """With one CorrectionRuns for the nuisance stage and the outer loop, the loop's first
    iterate is no new simulation (the stage ran every case at the start values beside its
    screen), and the loop's result equals one that simulated it again."""
    from torsion.calib.campaign import Reporter, Settings
    from torsion.calib.free import parse_free, start_vector
    from torsion.calib.nuisance import Nuisance, Point, simulated_columns
    from torsion.calib.outer import space_mapping
    from torsion.calib.predict import CaseModel, case_parameters
    from torsion.calib.schedule import CorrectionRuns
    from torsion.model.params import load_parameters

    preset = load_parameters()
    free = parse_free(["damper.main_stiffness,damper.viscous_damping"], preset)

    def models():
        out = []
        for case in two_cases.cases:
            m = CaseModel(case, two_cases.of_case(case.name), "corrected")
            m.prepare(case_parameters(preset, case))
            out.append(m)
        return out

    executor = SerialExecutor()
    settings = Settings(outer_iterations=1, quiet=True)
    quiet = Reporter(quiet=True)
    nuisance = [Nuisance("engine.charge_time_constant", 0.3, "test")]
    shared, fresh = models(), models()
    runs = CorrectionRuns(executor, preset)
    at = Point.at(preset, free, start_vector(free))
    columns = simulated_columns(at, shared, nuisance, executor, None, runs)
    assert runs.simulated == 2 * len(shared)  # every case at the start, and its screen
    outer = space_mapping(preset, free, shared, settings, executor, quiet, runs)
    assert runs.reused == len(shared)  # the start runs, taken from the nuisance stage
    assert runs.simulated == 3 * len(shared)  # only the one new iterate
    again = space_mapping(preset, free, fresh, settings, executor, quiet)
    assert outer["before"] == again["before"]
    assert outer["values"] == again["values"]
    for a, b in zip(shared, fresh, strict=True):
        assert np.array_equal(a.corrections, b.corrections)
    # and the stage's columns are those of a stage with runs of its own
    alone = simulated_columns(at, fresh, nuisance, executor)
    assert all(np.array_equal(a, b) for a, b in zip(columns[0], alone[0], strict=True))
