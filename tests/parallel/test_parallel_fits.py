"""Parallel fits give the serial answer (issue 16, point 2).

The truth is the serial fit itself: the simulations are deterministic, so a fit whose points are
evaluated on a local process pool or a dask cluster, with the Jacobian columns started
speculatively beside the trial point, must take the same steps (same evaluations, same
history) and converge to the same value as the fit evaluated one point after the other in this
process. Tolerance: equal to 1e-12 relative (float noise; in practice the numbers are
bit-identical, the same compiled kernel running on the same inputs).
"""

from __future__ import annotations

import csv

import numpy as np
import pytest
from torsion.calib.campaign import Settings, calibrate
from torsion.calib.executor import ProcessExecutor, SerialExecutor
from torsion.calib.free import parse_free
from torsion.calib.objective import Objective
from torsion.calib.optimizers import optimise
from torsion.calib.predict import CaseModel, case_parameters
from torsion.calib.targets import Case, Observation, TargetSet
from torsion.ingest.tracking import track_speeds
from torsion.model.nonlinear import Scenario, simulate
from torsion.model.params import load_parameters


@pytest.fixture(scope="module")
def preset():
    return load_parameters()


@pytest.fixture(scope="module")
def short_run_up(preset):
    """One 10th-gear run-up 700-1100 rpm of a truth with the damper damping at 60 N m s/rad
    (the preset has 40): its tracked gearbox-input 3rd-order peak is the one target."""
    truth = preset.with_values({"damper.viscous_damping": "60 N*m*s/rad"}, "truth")
    run = simulate(truth, 10, Scenario("run_up", 1.0, 700.0, 1100.0, 60.0), rate_hz=1024.0)
    tracked = track_speeds(run.time_s, run.place_speeds(), orders=(3.0,), method="map")
    peak = tracked.order("gearbox_input", 3.0).resonance.peak_amplitude_rpm
    case = Case("g10_full_wot", 10, "full", 48400.0, 1.0, start_rpm=700.0, end_rpm=1100.0)
    obs = [Observation(case.name, "amplitude", peak, 0.5, "clutch", "gearbox_input")]
    return TargetSet([case], obs, "simulated run-up")


class CountingExecutor(SerialExecutor):
    """The serial executor posing as two workers, counting the points submitted to it."""

    def __init__(self, workers: int = 2):
        self.workers = workers
        self.submitted: list[np.ndarray] = []

    def submit(self, fn, calls):
        calls = list(calls)
        self.submitted += [np.asarray(c[1]) for c in calls]
        return super().submit(fn, calls)


def _fit(preset, targets, folder, executor, workers=None):
    settings = Settings(
        method="lsq",
        fidelity="nonlinear",
        fits="joint",
        executor=executor,
        workers=workers,
        quiet=True,
        iterations=6,
    )
    bounds = ["damper.viscous_damping=20:120 N*m*s/rad"]
    result = calibrate(
        preset, targets, folder, ["damper.viscous_damping"], bounds=bounds, settings=settings
    )
    with open(folder / "convergence.csv", encoding="utf-8") as f:
        convergence = list(csv.DictReader(f))
    return result, convergence


@pytest.fixture(scope="module")
def serial_fit(tmp_path_factory, preset, short_run_up):
    """The serial fit, the truth both parallel fits are compared with (computed once)."""
    return _fit(preset, short_run_up, tmp_path_factory.mktemp("serial"), "serial")


def _same_fit(fit_a, fit_b) -> None:
    (a, ha), (b, hb) = fit_a, fit_b
    va = a["parameters"]["damper.viscous_damping"]
    vb = b["parameters"]["damper.viscous_damping"]
    assert vb["value"] == pytest.approx(va["value"], rel=1e-12)
    assert vb["stderr"] == pytest.approx(va["stderr"], rel=1e-12)
    assert b["cost"] == pytest.approx(a["cost"], rel=1e-12)
    assert b["evaluations"] == a["evaluations"]
    # every iteration of the fit (convergence.csv)
    assert len(ha) == len(hb) > 2
    assert [h["evaluations"] for h in hb] == [h["evaluations"] for h in ha]
    costs_a = [float(h["cost"]) for h in ha]
    assert np.allclose([float(h["cost"]) for h in hb], costs_a, rtol=1e-12, atol=0)


@pytest.mark.slow  # 10 s or more on 2 shared cores (issue 27's quick tier)
def test_nonlinear_lsq_on_two_local_workers_is_the_serial_fit(
    tmp_path, preset, short_run_up, serial_fit
):
    serial = serial_fit
    pooled = _fit(preset, short_run_up, tmp_path / "pool", "local", 2)
    _same_fit(serial, pooled)
    assert "2 workers" in pooled[0]["options"]["executor"]
    # and the fit did its job: the damping of the truth within 5 %
    value = serial[0]["parameters"]["damper.viscous_damping"]["value"]
    assert value == pytest.approx(60.0, rel=0.05)


@pytest.mark.slow  # 10 s or more on 2 shared cores (issue 27's quick tier)
def test_nonlinear_lsq_on_dask_is_the_serial_fit(tmp_path, preset, short_run_up, serial_fit):
    import os

    os.environ.setdefault("DASK_TEMPORARY_DIRECTORY", str(tmp_path / "dask"))
    from torsion.calib.executor import local_cluster

    serial = serial_fit
    cluster = local_cluster(2)
    try:
        address = cluster.scheduler_address.removeprefix("tcp://")
        on_dask = _fit(preset, short_run_up, tmp_path / "dask_fit", f"dask://{address}")
    finally:
        cluster.close()
    _same_fit(serial, on_dask)
    assert "dask cluster" in on_dask[0]["options"]["executor"]


def test_trial_point_and_its_jacobian_column_are_one_round(preset, short_run_up):
    """With one free parameter and two workers, asking for the residuals at a point submits it
    together with its forward-difference point; the Jacobian then needs no new simulation and
    equals the serial one exactly."""
    free = parse_free(["damper.viscous_damping"], preset)
    case = short_run_up.cases[0]

    def model():
        m = CaseModel(case, short_run_up.of_case(case.name), "nonlinear")
        m.prepare(case_parameters(preset, case))
        return m

    counting = CountingExecutor()
    parallel = Objective(preset, free, [model()], counting, parallel=True)
    serial = Objective(preset, free, [model()])
    z = parallel.z0 * 1.1
    r = parallel.residuals(z)
    assert len(counting.submitted) == 2  # the point and its one Jacobian column, together
    jac = parallel.jacobian(z, r)
    assert len(counting.submitted) == 2  # the column was under way already
    assert parallel.evaluations == 2  # counted when asked for, as in the serial objective
    r_serial = serial.residuals(z)
    assert np.array_equal(r, r_serial)
    assert np.array_equal(jac, serial.jacobian(z, r_serial))
    assert serial.evaluations == 2
    assert (serial.simulations, serial.rounds) == (2, 2)  # one after the other
    assert (parallel.simulations, parallel.rounds) == (2, 1)  # side by side
    # the predictions at an evaluated point are remembered: no new task
    parallel.predictions(z)
    assert len(counting.submitted) == 2


def test_population_is_submitted_before_the_first_member_is_awaited(preset):
    """A swarm's members go to the executor as one batch (one task per member and case), and
    the swarm's answer is the serial swarm's (response fidelity: cheap, same machinery)."""
    case = Case("g10_full_wot", 10, "full", 48400.0, 1.0)
    obs = [
        Observation(case.name, "frequency", 41.0, 0.25, "clutch"),
        Observation(case.name, "amplitude", 60.0, 2.0, "clutch", "gearbox_input"),
    ]
    free = parse_free(["damper.main_stiffness,damper.viscous_damping"], preset)

    def objective(executor=None):
        m = CaseModel(case, obs, "response")
        m.prepare(case_parameters(preset, case))
        return Objective(preset, free, [m], executor, parallel=executor is not None)

    counting = CountingExecutor()
    options = {"population": 6, "iterations": 2}
    a = optimise(objective(), "pso", seed=3, options=options)
    par = objective(counting)
    b = optimise(par, "pso", seed=3, options=options)
    assert len(counting.submitted) == 6 * 3  # 6 members x (initial + 2 iterations), no extras
    assert np.array_equal(a.z, b.z)
    assert a.cost == b.cost
    assert a.evaluations == b.evaluations == 18


def test_pool_executor_shares_and_submits(preset):
    """ProcessExecutor.submit runs module-level functions in the workers, results in order."""
    pool = ProcessExecutor(2)
    try:
        data = pool.share(np.arange(5.0))
        handles = pool.submit(np.dot, [(data, data), (data, np.ones(5))])
        assert [h.result() for h in handles] == [30.0, 10.0]  # 0+1+4+9+16, 0+1+2+3+4
    finally:
        pool.close()


def _worker_state() -> dict:
    """What a worker has loaded: the imports of an evaluation and the compiled kernel."""
    import sys

    kernel = sys.modules.get("torsion.model.specialised_kernel")
    return {
        "scipy.signal": "scipy.signal" in sys.modules,
        "scipy.optimize": "scipy.optimize" in sys.modules,
        "kernel": bool(kernel and kernel.kernel_loaded()),
    }


@pytest.mark.slow  # 10 s or more on 2 shared cores (issue 27's quick tier)
def test_dask_workers_are_warmed_up_each_once_by_the_executor(tmp_path, preset, short_run_up):
    """Spawned workers (fresh interpreters) are cold. Connecting warms each worker's evaluation
    imports, sharing a fit that simulates loads the nonlinear part (one pinned task per worker
    each); after that every worker has the imports and the kernel, and warming again does
    nothing (0 s). A modal fit's data loads no kernel."""
    import os

    os.environ.setdefault("DASK_TEMPORARY_DIRECTORY", str(tmp_path / "dask"))
    from torsion.calib.executor import DaskExecutor, local_cluster, warm_evaluation

    cluster = local_cluster(2, "spawn")
    import sys

    import cloudpickle

    # the probe is sent by value: the workers cannot import this test module
    cloudpickle.register_pickle_by_value(sys.modules[__name__])
    try:
        executor = DaskExecutor(cluster.scheduler_address)
        try:
            case = short_run_up.cases[0]
            observations = short_run_up.of_case(case.name)
            modal = CaseModel(case, observations, "modal")
            executor.share((preset, [], [modal]))
            assert len(executor.warm_up_s()) == 2  # the imports only
            states = executor.client.run(_worker_state)
            assert not any(state["kernel"] for state in states.values()), states
            nonlinear = CaseModel(case, observations, "nonlinear")
            executor.share((preset, [], [nonlinear]))
            seconds = executor.warm_up_s()
            assert len(seconds) == 4 and all(s > 0 for s in seconds), seconds
            states = executor.client.run(_worker_state)
            assert len(states) == 2
            assert all(all(state.values()) for state in states.values()), states
            again = executor.client.run(warm_evaluation)
            assert list(again.values()) == [0.0, 0.0]
        finally:
            executor.close()
    finally:
        cloudpickle.unregister_pickle_by_value(sys.modules[__name__])
        cluster.close()


def test_pool_workers_import_the_evaluation_modules_when_they_start():
    """A pool worker's start-up (warm_worker) imports the evaluation modules: warming them
    again there finds nothing to do."""
    from torsion.calib.executor import warm_evaluation

    pool = ProcessExecutor(2)
    try:
        handles = pool.submit(warm_evaluation, [(False,), (False,)])
        assert [h.result() for h in handles] == [0.0, 0.0]
    finally:
        pool.close()
