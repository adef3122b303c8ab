"""Calibration speed: the study's 10th-gear case, a 16 × 2 joint modal fit, a nonlinear swarm.

Targets (issue 6): calibrating the preset to the study's measured 10th-gear values (40 Hz clutch
mode, 3.4 Hz shuffle) from a targets TOML in under 1 s; a joint modal calibration over 16 gears
× 2 loads in at most 5 s; a nonlinear amplitude calibration with 30 particles × 20 iterations in
at most 10 minutes on a 2-core machine.

Baselines, measured in the same run:
- modal: a naive objective that rebuilds everything per evaluation (reads and converts the
  preset, parses the network, resolves every gear: ``load_parameters`` + ``gear_sweep``), timed
  per evaluation and multiplied by the fit's evaluation count;
- nonlinear: the same evaluations in one process (serial), timed on a few evaluations and
  multiplied by the swarm's count, against the local process pool.

Issue 11: the default (corrected-surrogate) fit of a four-run campaign (WOT run-ups in 8th, 10th,
12th gear full and 10th empty of a hidden truck with the damper stiffness +8 % and its viscous
damping −20 %, made by the sample-data generator and ingested from MCAP) for the damper main
stiffness and viscous damping in at most 60 s on 2 cores; baseline in the same run: the same fit
with the nonlinear like-for-like prediction in every evaluation (``--fidelity nonlinear``).

Issue 16: a nonlinear least-squares calibration with one free parameter (the damper main
stiffness; one WOT run-up in 10th gear of a hidden truck with it +8 %, made by the sample-data
generator, ingested and tracked once) on 1 and 2 local workers and on a dask ``LocalCluster``
with 2 worker processes, one thread each: the speed-up of 2 workers over 1 (target >= 1.7x)
and whether the fits agree. Each dask fit is the first on a cluster this script starts for it
and stops after it (the start is not counted, the workers' warm-up is: the executor warms
every worker at once as it connects). Its workers are forked from this process, as the local
pool's are; the same fit on spawned workers (fresh interpreters, what a new remote worker
pays) is printed beside it. ``--repeat N`` runs the 1-worker, 2-worker and dask fits N times,
one after the other, with the load average before and after each run: on a shared machine
the workers compete with other work, so the ratios of one run are compared. Beside each run,
the parallel room the machine had then: twice the time of one simulation on a warm pool over
the time of two side by side (2 on an idle 2-core machine, 1 when other work fills it), the
mean of before and after the run; the summary is the run with the most room.

Run: python benchmarks/calibrate.py [--quick] [--only four-runs|parallel] [--repeat N] (quick:
a 6 × 3 swarm instead of 30 × 20)
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

# `python benchmarks/calibrate.py` puts benchmarks/ first on sys.path, where benchmarks/ingest.py
# would shadow the ingest package: put the repository first instead.
_HERE = Path(__file__).resolve().parent
sys.path[:] = [str(_HERE.parent)] + [p for p in sys.path if Path(p or ".").resolve() != _HERE]

STUDY_TOML = """
[[target]]
gear = 10
load = "full"
mode = "clutch"
frequency_hz = 40.0

[[target]]
gear = 10
load = "full"
mode = "shuffle"
frequency_hz = 3.4
"""


def study_case(folder: Path) -> None:
    from torsion.calib.campaign import Settings, calibrate
    from torsion.calib.targets import read_targets_toml
    from torsion.model.params import load_parameters

    path = folder / "study.toml"
    path.write_text(STUDY_TOML, encoding="utf-8")
    t0 = time.perf_counter()
    base = load_parameters()
    t1 = time.perf_counter()
    targets = read_targets_toml(path, base)
    result = calibrate(
        base, targets, folder / "study", settings=Settings(fidelity="modal", quiet=True)
    )
    t2 = time.perf_counter()
    s = result["parameters"]["damper.main_stiffness"]["display"]
    print(
        f"study 10th gear (40 Hz, 3.4 Hz) from a targets TOML: {t2 - t1:.3f} s "
        f"(+ {t1 - t0:.3f} s loading the preset; target < 1 s); damper main stiffness "
        f"{s['value']:.1f} Nm/deg, half-shafts ×{result['parameters']['halfshafts']['value']:.3f}"
        f", cost {result['cost_before']:.3g} -> {result['cost']:.2g}"
    )


def joint_modal(folder: Path) -> None:
    from torsion.calib.campaign import Settings, calibrate
    from torsion.calib.free import HALFSHAFT_KEYS
    from torsion.calib.targets import Case, Observation, TargetSet, case_name
    from torsion.model.params import load_parameters
    from torsion.model.powertrain import gear_sweep

    base = load_parameters()
    moved = {
        "damper.main_stiffness": 0.85 * base.value("damper.main_stiffness"),
        "tyre.relaxation_length": 1.1 * base.value("tyre.relaxation_length"),
        **{k: 1.15 * base.value(k) for k in HALFSHAFT_KEYS},
    }
    units = {k: base.parameter(k).si_unit for k in moved}
    truth = base.with_values({k: f"{v!r} {units[k]}" for k, v in moved.items()}, "truth")
    rng = np.random.default_rng(0)
    cases, obs = [], []
    for r in gear_sweep(truth, ["full", "empty"]):
        name = case_name(r["gear"], r["load"], r["load_kg"], 1.0)
        cases.append(Case(name, r["gear"], r["load"], r["load_kg"], 1.0))
        obs.append(
            Observation(name, "frequency", r["clutch_hz"] + rng.normal(0, 0.25), 0.25, "clutch")
        )
        obs.append(
            Observation(name, "frequency", r["shuffle_hz"] + rng.normal(0, 0.1), 0.1, "shuffle")
        )
    targets = TargetSet(cases, obs, "16 gears x 2 loads")
    t0 = time.perf_counter()
    result = calibrate(
        base,
        targets,
        folder / "joint",
        settings=Settings(fidelity="modal", fits="joint", quiet=True),
    )
    elapsed = time.perf_counter() - t0
    t0 = time.perf_counter()
    calibrate(base, targets, folder / "both", settings=Settings(fidelity="modal", quiet=True))
    elapsed_both = time.perf_counter() - t0
    evaluations = result["evaluations"]

    def naive(values):
        params = load_parameters(overrides=[f"{k}={v!r} {units[k]}" for k, v in values.items()])
        return gear_sweep(params, ["full", "empty"])

    t0 = time.perf_counter()
    for _ in range(3):
        naive(moved)
    per_naive = (time.perf_counter() - t0) / 3
    p = result["parameters"]
    s_err = p["damper.main_stiffness"]["value"] / moved["damper.main_stiffness"] - 1
    h_err = p["halfshafts"]["value"] / 1.15 - 1
    print(
        f"joint modal calibration, 16 gears x 2 loads ({len(obs)} targets, free "
        f"{', '.join(result['free'])}): {elapsed:.2f} s for {evaluations} evaluations "
        f"(target <= 5 s); with the 32 per-case fits too: {elapsed_both:.2f} s"
    )
    print(
        f"  naive objective (re-read the preset, re-parse and re-resolve everything): "
        f"{per_naive * 1e3:.0f} ms per evaluation -> {per_naive * evaluations:.1f} s for the "
        f"same fit; ratio {per_naive * evaluations / elapsed:.1f}x"
    )
    print(
        f"  recovery: damper main stiffness {100 * s_err:+.2f} % "
        f"(stderr {100 * p['damper.main_stiffness']['stderr'] / moved['damper.main_stiffness']:.2f}"
        f" %), half-shafts {100 * h_err:+.2f} % (stderr "
        f"{100 * p['halfshafts']['stderr'] / 1.15:.2f} %)"
    )


def nonlinear_swarm(folder: Path, population: int, iterations: int) -> None:
    from torsion.calib.campaign import Settings, calibrate
    from torsion.calib.free import parse_free
    from torsion.calib.objective import Objective
    from torsion.calib.predict import CaseModel, case_parameters
    from torsion.calib.targets import Case, Observation, TargetSet
    from torsion.model.params import load_parameters

    base = load_parameters()
    case = Case("g10_full_wot", 10, "full", 48400.0, 1.0)
    obs = [
        Observation(case.name, "amplitude", 69.3, 2.0, "clutch", "gearbox_input"),
        Observation(case.name, "frequency", 40.0, 0.25, "clutch"),
    ]
    targets = TargetSet([case], obs, "study 10th gear, measured")
    workers = os.cpu_count() or 1
    t0 = time.perf_counter()
    result = calibrate(
        base,
        targets,
        folder / "nonlinear",
        ["damper.main_stiffness,damper.viscous_damping"],
        settings=Settings(
            method="pso",
            fidelity="nonlinear",
            population=population,
            iterations=iterations,
            quiet=True,
        ),
    )
    elapsed = time.perf_counter() - t0
    free = parse_free(["damper.main_stiffness,damper.viscous_damping"], base)
    model = CaseModel(case, obs, "nonlinear")
    model.prepare(case_parameters(base, case))
    serial = Objective(base, free, [model])
    serial.residuals(serial.z0)  # numba cache load, excitation tables
    rng = np.random.default_rng(1)
    points = [serial.z0 * (1 + 0.1 * (rng.random(2) - 0.5)) for _ in range(4)]
    t0 = time.perf_counter()
    serial.residuals_many(points)
    per_eval = (time.perf_counter() - t0) / len(points)
    evaluations = result["evaluations"]
    p = result["parameters"]
    print(
        f"nonlinear amplitude calibration, PSO {population} particles x {iterations} "
        f"iterations ({evaluations} run-ups of 10th gear 650-{model.end_rpm:.0f} rpm, tracked): "
        f"{elapsed:.1f} s on {workers} workers (target <= 600 s for 30 x 20)"
    )
    print(
        f"  serial in one process: {per_eval:.2f} s per evaluation -> "
        f"{per_eval * evaluations:.1f} s; ratio {per_eval * evaluations / elapsed:.2f}x"
    )
    print(
        f"  result: damper main stiffness {p['damper.main_stiffness']['display']['value']:.1f} "
        f"Nm/deg, viscous damping {p['damper.viscous_damping']['value']:.1f} N m s/rad; "
        f"GB-input peak {result['cases'][0]['after_rpm']:.1f} rpm (target 69.3), clutch mode "
        f"{result['cases'][1]['after_hz']:.2f} Hz (target 40)"
    )


FOUR_RUN_TRUTH = {"damper.main_stiffness": "409.3 Nm/deg", "damper.viscous_damping": "24 N*m*s/rad"}
FOUR_RUN_FREE = "damper.main_stiffness,damper.viscous_damping"


def four_run_campaign(folder: Path) -> Path:
    """Issue 11's four-run campaign of a hidden truck (the damper stiffness +8 %, its viscous
    damping -20 %): generated, ingested; returns the campaign folder (ingest folder inside)."""
    from torsion.ingest.manifest import load_manifest
    from torsion.ingest.pipeline import ingest_batch
    from torsion.sample_data.generate import HiddenTruck, generate

    cases = [
        {"gear": g, "load": load, "throttle": "wot", "name": f"g{g:02d}_{load}_wot"}
        for g, load in ((8, "full"), (10, "full"), (12, "full"), (10, "empty"))
    ]
    campaign = folder / "four"
    if not (campaign / "ingest").is_dir():
        generate(
            campaign,
            seed=11,
            quiet=True,
            truck=HiddenTruck(truth=FOUR_RUN_TRUTH, halfshaft_factor=1.0, cases=cases),
        )
        ingest_batch(load_manifest(campaign / "manifest.toml"), campaign / "ingest", progress=False)
    return campaign


def four_runs(folder: Path, baseline: bool = True) -> None:
    import json

    from torsion.model.params import load_parameters

    import torsion.cli.main

    campaign = four_run_campaign(folder)
    free = FOUR_RUN_FREE
    workers = os.cpu_count() or 1

    def fit(name, extra):
        args = [
            "calibrate",
            str(campaign / "ingest"),
            "--free",
            free,
            "--out",
            str(folder / name),
            "--quiet",
            *extra,
        ]
        t0 = time.perf_counter()
        assert torsion.cli.main.main(args) == 0
        return time.perf_counter() - t0, json.loads(
            (folder / name / "calibration.json").read_text()
        )

    elapsed, result = fit("four_default", [])
    p = result["parameters"]
    k_true = load_parameters(params_file=campaign / "truth.toml").value("damper.main_stiffness")
    c_true = 24.0
    k_err = p["damper.main_stiffness"]["value"] / k_true - 1
    c_err = p["damper.viscous_damping"]["value"] / c_true - 1
    print(
        f"four-run two-parameter fit, default (corrected surrogate, "
        f"{result['outer']['iterations']} re-simulations): {elapsed:.1f} s on {workers} workers "
        f"(target <= 60 s on 2 cores); damper stiffness {100 * k_err:+.2f} %, viscous damping "
        f"{100 * c_err:+.2f} %, chi2/dof {result['chi2_per_dof']:.3g}"
    )
    if baseline:
        base_s, base = fit("four_nonlinear", ["--fidelity", "nonlinear", "--fits", "joint"])
        bp = base["parameters"]
        print(
            f"  baseline: nonlinear like-for-like prediction in every evaluation: {base_s:.1f} s "
            f"({base['evaluations']} evaluations); ratio {base_s / elapsed:.2f}x; its damper "
            f"stiffness {100 * (bp['damper.main_stiffness']['value'] / k_true - 1):+.2f} %, "
            f"viscous damping {100 * (bp['damper.viscous_damping']['value'] / c_true - 1):+.2f} %"
        )


def parallel_lsq(folder: Path, repeat: int = 1) -> None:
    """Issue 16: one-parameter nonlinear lsq on 1 and 2 local workers and on dask (2 workers)."""
    from torsion.calib.campaign import Settings, calibrate
    from torsion.calib.targets import targets_from_campaign
    from torsion.ingest.manifest import load_manifest
    from torsion.ingest.pipeline import ingest_batch
    from torsion.model.params import load_parameters
    from torsion.sample_data.generate import HiddenTruck, generate

    campaign = folder / "one_run"
    generate(
        campaign,
        seed=5,
        quiet=True,
        truck=HiddenTruck(
            truth={"damper.main_stiffness": "409.3 Nm/deg"},
            halfshaft_factor=1.0,
            cases=[{"gear": 10, "load": "full", "throttle": "wot", "name": "g10_full_wot"}],
        ),
    )
    ingest_batch(load_manifest(campaign / "manifest.toml"), campaign / "ingest", progress=False)
    base = load_parameters()
    targets = targets_from_campaign(campaign / "ingest", base)
    free = ["damper.main_stiffness"]

    def fit(name, executor, workers):
        settings = Settings(
            method="lsq",
            fidelity="nonlinear",
            fits="joint",
            executor=executor,
            workers=workers,
            quiet=True,
        )
        t0 = time.perf_counter()
        result = calibrate(base, targets, folder / name, free, settings=settings)
        return time.perf_counter() - t0, result

    def value(result):
        return result["parameters"]["damper.main_stiffness"]["value"]

    os.environ.setdefault("DASK_TEMPORARY_DIRECTORY", str(folder / "dask"))
    from torsion.calib.executor import local_cluster

    def dask_fit(name, start_method):
        """The first fit on a freshly started 2-worker cluster (its warm-up is in the fit)."""
        t0 = time.perf_counter()
        cluster = local_cluster(2, start_method)
        start_s = time.perf_counter() - t0
        try:
            address = cluster.scheduler_address.removeprefix("tcp://")
            fit_s, result = fit(name, f"dask://{address}", None)
        finally:
            cluster.close()
        return start_s, fit_s, result

    from torsion.calib.executor import ProcessExecutor
    from torsion.calib.free import parse_free
    from torsion.calib.objective import predict_shared
    from torsion.calib.predict import CaseModel, case_parameters

    free_set = parse_free(free, base)

    def capacity() -> float:
        """How many simulations the machine runs side by side now (2 on an idle 2-core one):
        twice one task's time over the time of two at once, on a warm 2-worker pool."""
        models = []
        for case in targets.cases:
            m = CaseModel(case, targets.of_case(case.name), "nonlinear")
            m.prepare(case_parameters(base, case))
            models.append(m)
        shared = (base, free_set, models)
        x = np.array([f.reference for f in free_set])
        pool = ProcessExecutor(2)
        try:
            [h.result() for h in pool.submit(predict_shared, [(shared, x, 0)] * 2)]
            t0 = time.perf_counter()
            pool.submit(predict_shared, [(shared, x, 0)])[0].result()
            single = time.perf_counter() - t0
            t0 = time.perf_counter()
            [h.result() for h in pool.submit(predict_shared, [(shared, x, 0)] * 2)]
            return 2.0 * single / (time.perf_counter() - t0)
        finally:
            pool.close()

    load0 = os.getloadavg()[0]
    rows = []
    for k in range(repeat):
        loads = [os.getloadavg()[0]]
        side_by_side = capacity()
        one_s, one = fit(f"lsq_1_{k}", "local", 1)
        two_s, two = fit(f"lsq_2_{k}", "local", 2)
        cluster_s, dask_s, on_dask = dask_fit(f"lsq_dask_{k}", "fork")
        side_by_side = 0.5 * (side_by_side + capacity())
        loads.append(os.getloadavg()[0])
        rows.append((one_s, two_s, dask_s, cluster_s, side_by_side))
        print(
            f"  run {k + 1}/{repeat}: 1 worker {one_s:.1f} s, 2 local workers {two_s:.1f} s "
            f"({one_s / two_s:.2f}x), dask 2 workers {dask_s:.1f} s ({one_s / dask_s:.2f}x); "
            f"the machine ran {side_by_side:.2f} simulations side by side (2 when idle; mean "
            f"before and after); load average {loads[0]:.1f} -> {loads[1]:.1f} on "
            f"{os.cpu_count()} cores"
        )
    spawn_start_s, spawn_s, on_spawned = dask_fit("lsq_dask_spawn", "spawn")
    load1 = os.getloadavg()[0]
    # the same fit's critical path, independent of what else the machine runs: simulations one
    # after the other in this process, against rounds of side-by-side tasks on two workers
    from torsion.calib.executor import SerialExecutor
    from torsion.calib.objective import Objective
    from torsion.calib.optimizers import optimise

    class TwoSlots(SerialExecutor):  # two workers' worth of slots, run here when asked
        workers = 2

    paths = {}
    for label, executor in (("serial", None), ("two", TwoSlots())):
        models = []
        for case in targets.cases:
            m = CaseModel(case, targets.of_case(case.name), "nonlinear")
            m.prepare(case_parameters(base, case))
            models.append(m)
        obj = Objective(base, free_set, models, executor, parallel=executor is not None)
        obj.predictions(obj.z0)  # as the calibration does (its initial predictions)
        outcome = optimise(obj, "lsq")
        obj.predictions(outcome.z)
        paths[label] = (obj.simulations, obj.rounds, outcome.z[0])
    k_true = 409.3
    k_fit = one["parameters"]["damper.main_stiffness"]["display"]["value"]
    same = max(abs(value(r) / value(one) - 1) for r in (two, on_dask, on_spawned))
    one_s, two_s, dask_s, cluster_s, side_by_side = max(rows, key=lambda r: r[4])
    print(
        f"nonlinear lsq calibration, one free parameter (damper main stiffness; one 10th-gear "
        f"WOT run-up, {one['evaluations']} evaluations), the run with the most room "
        f"({side_by_side:.2f} simulations side by side): 1 worker "
        f"{one_s:.1f} s, 2 local workers {two_s:.1f} s (speed-up {one_s / two_s:.2f}x, target "
        f">= 1.7x), dask LocalCluster with 2 workers {dask_s:.1f} s (speed-up "
        f"{one_s / dask_s:.2f}x, target >= 1.7x)"
    )
    print(
        f"  dask: each fit is the first on a cluster started for it ({cluster_s:.1f} s, not "
        f"counted), its workers forked from this process like the local pool's and warmed up "
        f"by the executor in the fit, both at once; with spawned workers (fresh interpreters, "
        f"as a remote cluster's new workers: cluster start {spawn_start_s:.1f} s) the first "
        f"fit takes {spawn_s:.1f} s ({one_s / spawn_s:.2f}x the 1-worker figure above; the "
        f"difference is each worker's imports - scipy.signal, scipy.optimize, numba - and "
        f"kernel load)"
    )
    print(
        f"  result {k_fit:.1f} Nm/deg (truth {k_true}, {100 * (k_fit / k_true - 1):+.2f} %); "
        f"largest relative difference between the fits {same:.1e}; evaluations "
        f"{one['evaluations']}/{two['evaluations']}/{on_dask['evaluations']}; load average "
        f"{load0:.1f} -> {load1:.1f} on {os.cpu_count()} cores"
    )
    (sims, rounds, z1), (sims2, rounds2, z2) = paths["serial"], paths["two"]
    print(
        f"  critical path: {sims} simulations one after the other in this process; on two "
        f"workers {sims2} simulations in {rounds2} rounds (the trial point and its Jacobian "
        f"column side by side): {rounds / rounds2:.2f}x fewer sequential simulations, the "
        f"speed-up on an otherwise idle 2-core machine; same result: {z1 == z2}"
    )


def _captured_fit(base, targets, folder: Path, executor: str, workers):
    """The default four-run fit (corrected surrogate, both fits, nuisance) timed, with its
    executor kept open for the timeline: ``(seconds, result, executor, start, end)``."""
    import torsion.calib.executor as executors
    from torsion.calib.campaign import Settings, calibrate

    made = []
    make = executors.make_executor

    def keep(spec, n=None):
        made.append(make(spec, n))
        return made[-1]

    executors.make_executor = keep
    try:
        settings = Settings(executor=executor, workers=workers, quiet=True)
        start = time.time()
        t0 = time.perf_counter()
        result = calibrate(base, targets, folder, [FOUR_RUN_FREE], settings=settings)
        seconds = time.perf_counter() - t0
        end = time.time()
    finally:
        executors.make_executor = make
    return seconds, result, made[0], start, end


def _room(base, targets) -> float:
    """How many of this fit's simulations the machine runs side by side now (2 on an idle
    2-core one, 1 when other work fills it): twice one like-for-like run's time (the longest
    case) over the time of two at once, on a warm 2-worker pool."""
    from torsion.calib.executor import ProcessExecutor
    from torsion.calib.free import parse_free, start_vector
    from torsion.calib.predict import CaseModel, case_parameters, correction_task
    from torsion.calib.schedule import expected_seconds

    free = parse_free([FOUR_RUN_FREE], base)
    models = []
    for case in targets.cases:
        m = CaseModel(case, targets.of_case(case.name), "corrected")
        m.prepare(case_parameters(base, case))
        models.append(m)
    model = max(models, key=expected_seconds)
    call = ((base, free, start_vector(free), model),)
    pool = ProcessExecutor(2)
    try:
        [h.result() for h in pool.submit(correction_task, [call] * 2)]  # warm both
        singles, pairs = [], []
        for _ in range(2):
            t0 = time.perf_counter()
            pool.submit(correction_task, [call])[0].result()
            singles.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            [h.result() for h in pool.submit(correction_task, [call] * 2)]
            pairs.append(time.perf_counter() - t0)
        return 2.0 * min(singles) / min(pairs)
    finally:
        pool.close()


def _where(serial, parallel, workers: int = 2) -> dict:
    """Where a parallel fit's time goes against the serial fit's, from the tasks' timestamps
    (:func:`calib.executor.timeline_summary`): the serial fit is ``S1 + W1`` (its own work and
    its tasks'); the parallel one ``S2 + latency + idle + W2 / n`` exactly. Against the ideal
    ``S1 + W1 / n`` the remainder is: the caller's own work (``S1``, which does not shrink,
    plus ``S2 - S1``), latency (sending tasks, results back), idle workers (a batch's tail,
    queued tasks) and contention (``(W2 - W1) / n``: the tasks slower side by side)."""
    s1, s2 = serial["serial"] + serial["latency"], parallel["serial"]
    return {
        "bound": (s1 + serial["task_s"]) / (s1 + serial["task_s"] / workers),
        "ideal_s": s1 + serial["task_s"] / workers,
        "serial_s": s1,
        "serial_extra_s": s2 - s1,
        "latency_s": parallel["latency"],
        "idle_s": parallel["idle_s"],
        "contention_s": (parallel["task_s"] - serial["task_s"]) / workers,
        "tasks": parallel["tasks"],
    }


def parallel_four(folder: Path, repeat: int = 5) -> None:
    """Issue 29 item 4: the default four-run, two-parameter fit on 1 worker, 2 local workers
    and a dask LocalCluster of 2 workers (started before the fit, not counted; its warm-up is),
    interleaved ``repeat`` times, with the room the machine had and where the time went."""
    import statistics

    from torsion.calib.executor import local_cluster, timeline_summary
    from torsion.calib.targets import targets_from_campaign
    from torsion.model.params import load_parameters

    campaign = four_run_campaign(folder)
    base = load_parameters()
    targets = targets_from_campaign(campaign / "ingest", base)  # tracked once, before timing
    os.environ.setdefault("DASK_TEMPORARY_DIRECTORY", str(folder / "dask"))
    value = "damper.main_stiffness"
    # one untimed fit first: the 1-worker fit runs in this process, and the first fit of a
    # process pays its lazy imports and kernel loads (1-3 s), which the later fits, and the
    # pools forked from this process, do not
    warm_s = _captured_fit(base, targets, folder / "warm", "local", 1)[0]
    print(f"  warm-up fit (not counted): {warm_s:.1f} s on 1 worker", flush=True)
    rows, results = [], []
    for k in range(repeat):
        load_before = os.getloadavg()[0]
        room = _room(base, targets)
        one_s, one, ex1, a1, b1 = _captured_fit(base, targets, folder / f"p1_{k}", "local", 1)
        two_s, two, ex2, a2, b2 = _captured_fit(base, targets, folder / f"p2_{k}", "local", 2)
        cluster = local_cluster(2, "fork")
        try:
            address = cluster.scheduler_address.removeprefix("tcp://")
            dask_s, on_dask, exd, ad, bd = _captured_fit(
                base, targets, folder / f"pd_{k}", f"dask://{address}", None
            )
        finally:
            cluster.close()
        room = 0.5 * (room + _room(base, targets))
        load_after = os.getloadavg()[0]
        t1 = timeline_summary(ex1.timeline, a1, b1, 1)
        t2 = timeline_summary(ex2.timeline, a2, b2, 2)
        td = timeline_summary(exd.timeline, ad, bd, 2)
        rows.append(
            {
                "one": one_s,
                "two": two_s,
                "dask": dask_s,
                "room": room,
                "loads": (load_before, load_after),
                "local": _where(t1, t2),
                "on_dask": _where(t1, td),
            }
        )
        results.append((one, two, on_dask))
        print(
            f"  run {k + 1}/{repeat}: 1 worker {one_s:.1f} s, 2 local workers {two_s:.1f} s "
            f"({one_s / two_s:.2f}x), dask 2 workers {dask_s:.1f} s ({one_s / dask_s:.2f}x); "
            f"room {room:.2f} simulations side by side (2 when idle); load average "
            f"{load_before:.1f} -> {load_after:.1f} on {os.cpu_count()} cores",
            flush=True,
        )
    same = all(
        r[value]["value"] == one["parameters"][value]["value"]
        and r["damper.viscous_damping"]["value"]
        == one["parameters"]["damper.viscous_damping"]["value"]
        for one, *others in results
        for r in (o["parameters"] for o in others)
    )
    local = [r["one"] / r["two"] for r in rows]
    on_dask = [r["one"] / r["dask"] for r in rows]
    rooms = [r["room"] for r in rows]
    print(
        f"default four-run two-parameter fit (corrected surrogate, nuisance, per-case and "
        f"joint fits; the tracking done before): median of {repeat} interleaved runs: 2 local "
        f"workers {statistics.median(local):.2f}x (best {max(local):.2f}x), dask "
        f"LocalCluster 2 workers {statistics.median(on_dask):.2f}x (best {max(on_dask):.2f}x) "
        f"the 1-worker fit (median {statistics.median(r['one'] for r in rows):.1f} s); target "
        f">= 1.8x; the machine's room: median {statistics.median(rooms):.2f} of 2 "
        f"simulations side by side; results identical to the last digit: {same}"
    )
    for label, key in (("2 local workers", "local"), ("dask, 2 workers", "on_dask")):
        w = [r[key] for r in rows]
        med = {f: statistics.median(x[f] for x in w) for f in w[0]}
        print(
            f"  {label}, where the time goes (medians, from every task's timestamps): the "
            f"fit's own bound {med['bound']:.2f}x (its serial part {med['serial_s']:.1f} s: "
            f"surrogate fits, optimiser steps, writing; ideal {med['ideal_s']:.1f} s); beyond "
            f"it: contention {med['contention_s']:+.1f} s (tasks slower side by side), idle "
            f"workers {med['idle_s']:.2f} s (batch tails, queues), latency "
            f"{med['latency_s']:.2f} s (dispatch and results), the caller's own work slower "
            f"{med['serial_extra_s']:+.2f} s; {med['tasks']:.0f} tasks"
        )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="a 6 x 3 swarm instead of 30 x 20")
    parser.add_argument(
        "--only", choices=("four-runs", "parallel", "parallel-four"), help="only this figure"
    )
    parser.add_argument("--no-baseline", action="store_true", help="four-runs: no baseline fit")
    parser.add_argument(
        "--repeat", type=int, default=1, help="parallel: repeat the 1/2/dask fits this many times"
    )
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        if args.only == "parallel":
            parallel_lsq(folder, args.repeat)
            return
        if args.only == "parallel-four":
            parallel_four(folder, args.repeat)
            return
        four_runs(folder, baseline=not args.no_baseline)
        if args.only:
            return
        study_case(folder)
        joint_modal(folder)
        if args.quick:
            nonlinear_swarm(folder, 6, 3)
        else:
            nonlinear_swarm(folder, 30, 20)
        parallel_lsq(folder, args.repeat)


if __name__ == "__main__":
    main()
