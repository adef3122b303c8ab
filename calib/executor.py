"""Where evaluations run: in this process, a local process pool, or a dask.distributed cluster.

``make_executor("local", workers)`` gives a process pool (``concurrent.futures``; the numba
kernel is cached on disk, so a worker pays its cache load once); ``"dask://HOST:PORT"`` connects
a :class:`distributed.Client` to a running scheduler, for campaigns that outgrow one machine;
``"serial"`` (or one worker) runs everything here. Every executor has ``map(fn, items)`` (results
in order) and ``as_completed(fn, items)`` (``(index, result)`` pairs as they finish), and for
work that goes on while the caller does something else, ``share(data)`` and
``submit(fn, calls)``: ``share`` hands data every task of a fit needs (the base parameters and
the case models) to the workers once — on dask it is scattered to every worker and the tasks
get its future; locally it is the object itself — and ``submit`` starts one task per argument
tuple and returns handles whose ``result()`` waits for it (futures on the pool and on dask;
computed when asked on the serial executor). Workers are started once per executor (one per
fit) and reused: a local pool forks them on its first task, and they keep the loaded numba
kernel until ``close``. Every worker is warmed up once, all at the same time
(:func:`warm_evaluation`): a pool's workers import the evaluation modules as they start
(:func:`warm_worker`; forked, they inherit the kernels the calling process has loaded), a dask
cluster's workers by one task pinned to each: the evaluation modules as soon as the executor
connects, and scipy.signal, scipy.optimize and the kernels from numba's cache when a fit that
simulates shares its data, before its scatter (a worker that is warm already returns at once).
Functions and items must be picklable (module-level functions of :mod:`calib`).

Every task is timed where it runs (:class:`TaskTime`: when the caller submitted it, when a
worker started and finished it, which process, when the caller had its result), in the
executor's ``timeline``: :func:`timeline_summary` splits a stretch of wall time into the
workers' busy time, the caller's serial work between batches (surrogate fits, optimiser
steps), dispatch and return latency, and the tail of a batch when one worker waits for the
other (imbalance), so a benchmark measures where a fit's remainder goes.
"""

from __future__ import annotations

import os
import sys
import time
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass

from .errors import CalibrationError


@dataclass(frozen=True)
class TaskTime:
    """One task's times (``time.time()`` seconds, one clock on one machine): ``submitted`` and
    ``received`` in the caller, ``started`` and ``finished`` in the worker (process ``pid``);
    ``name`` the function's."""

    name: str
    submitted: float
    started: float
    finished: float
    received: float
    pid: int

    @property
    def seconds(self) -> float:
        return self.finished - self.started


_SHARED: dict[tuple, object] = {}  # the data of the last few shares, unpickled in this process
_SHARED_KEEP = 4
_share_count = iter(range(1, 1 << 62))


class Shared:
    """Data every task of a fit needs, on a local pool: pickled once in the calling process,
    unpickled once per worker (kept there for the share's next tasks); each task carries
    the bytes (a few tens of kB through the pipe) instead of pickling the objects anew."""

    __slots__ = ("blob", "key")

    def __init__(self, data):
        import pickle

        self.key = (os.getpid(), next(_share_count))
        self.blob = pickle.dumps(data, protocol=pickle.HIGHEST_PROTOCOL)
        _SHARED[self.key] = data  # this process has it already

    def __getstate__(self):
        return self.key, self.blob

    def __setstate__(self, state):
        self.key, self.blob = state

    def get(self):
        data = _SHARED.get(self.key)
        if data is None:
            import pickle

            data = _SHARED[self.key] = pickle.loads(self.blob)
            while len(_SHARED) > _SHARED_KEEP:
                _SHARED.pop(next(iter(_SHARED)))
        return data


def timed_call(fn: Callable, *args):
    """Worker entry of every task: ``fn(*args)`` (a :class:`Shared` argument given as its
    data) with the worker's start and finish times."""
    started = time.time()
    out = fn(*(a.get() if isinstance(a, Shared) else a for a in args))
    return out, os.getpid(), started, time.time()


class _Handle:
    """A submitted task: ``result()`` waits for it (once) and records its :class:`TaskTime`."""

    __slots__ = ("_done", "_future", "_name", "_submitted", "_timeline", "_value")

    def __init__(self, future, name: str, submitted: float, timeline: list):
        self._future, self._name, self._submitted = future, name, submitted
        self._timeline, self._done, self._value = timeline, False, None

    def result(self):
        if not self._done:
            out, pid, started, finished = self._future.result()
            self._timeline.append(
                TaskTime(self._name, self._submitted, started, finished, time.time(), pid)
            )
            self._value, self._done, self._future = out, True, None
        return self._value


def _name(fn: Callable) -> str:
    return getattr(fn, "__name__", type(fn).__name__)


def warm_worker(parent_pid: int | None = None) -> None:
    """Local pool worker start-up: the process ignores Ctrl-C (the command decides: a worker
    dying of SIGINT inside the pool's queue lock would hang the command), dies with the command
    (even after kill -9; ``parent_pid``: the command's pid) and imports the evaluation modules
    once (a forked worker inherits what the parent imported and the kernels it loaded already)."""
    from torsion.deploy import pool_worker_start

    pool_worker_start(parent_pid)
    warm_evaluation(nonlinear=False)


_WARM: dict[str, float] = {}  # the parts of the warm-up this process has done, and their time


def warm_evaluation(nonlinear: bool = True) -> float:
    """Make this process ready for evaluations, each part once: import the evaluation modules,
    and with ``nonlinear`` what a nonlinear prediction loads on first use (scipy.signal for the
    anti-aliased decimation, scipy.optimize for the initial state, the compiled kernels from
    numba's disk cache by a 50 ms simulation of the preset). Returns the seconds it took now
    (0 when this process, or the one it was forked from, had done it before).

    A worker's first evaluation would do the same; done at start-up it runs on every worker
    at once and while the caller is still preparing its tasks (the nonlinear part about 1.5 s
    in a fresh interpreter on an idle machine, a few ms in a process forked from a warm one).
    """
    todo = [p for p in (("imports", "nonlinear") if nonlinear else ("imports",)) if p not in _WARM]
    if not todo:
        return 0.0
    import time

    t0 = time.perf_counter()
    import torsion.calib.objective
    import torsion.calib.predict  # noqa: F401

    _WARM.setdefault("imports", time.perf_counter() - t0)
    if "nonlinear" in todo:
        import scipy.optimize
        import scipy.signal  # noqa: F401
        from torsion.model.nonlinear import Scenario, simulate
        from torsion.model.params import load_parameters
        from torsion.model.specialised_kernel import kernel_loaded

        if not kernel_loaded():
            scenario = Scenario("run_up", 1.0, 800.0, 900.0, end_time_s=0.05, ramp_s=0.0)
            simulate(load_parameters(), 10, scenario, rate_hz=1024.0)
        _WARM["nonlinear"] = time.perf_counter() - t0
    return time.perf_counter() - t0


def _needs_kernel(data) -> bool:
    """Whether shared fit data ``(base, free, models)`` has a model that simulates."""
    models = data[2] if isinstance(data, tuple) and len(data) == 3 else ()
    try:
        return any(getattr(m, "fidelity", None) == "nonlinear" for m in models)
    except TypeError:
        return False


class _Deferred:
    """A serial executor's handle: the call runs when its result is asked for (once)."""

    __slots__ = ("_args", "_done", "_fn", "_submitted", "_timeline", "_value")

    def __init__(self, fn: Callable, args: tuple, timeline: list | None = None):
        self._fn, self._args, self._done, self._value = fn, args, False, None
        self._submitted, self._timeline = time.time(), timeline

    def result(self):
        if not self._done:
            name = _name(self._fn)
            self._value, pid, started, finished = timed_call(self._fn, *self._args)
            if self._timeline is not None:
                self._timeline.append(
                    TaskTime(name, self._submitted, started, finished, finished, pid)
                )
            self._done, self._fn, self._args = True, None, ()
        return self._value


class SerialExecutor:
    kind = "serial"
    workers = 1

    @property
    def timeline(self) -> list[TaskTime]:
        if "_timeline" not in self.__dict__:
            self._timeline: list[TaskTime] = []
        return self._timeline

    def map(self, fn: Callable, items: Iterable) -> list:
        return [h.result() for h in self.submit(fn, [(item,) for item in items])]

    def as_completed(self, fn: Callable, items: Iterable) -> Iterator[tuple[int, object]]:
        for i, item in enumerate(items):
            yield i, self.submit(fn, [(item,)])[0].result()

    def share(self, data):
        return data

    def submit(self, fn: Callable, calls: Iterable[tuple]) -> list:
        return [_Deferred(fn, tuple(args), self.timeline) for args in calls]

    def close(self) -> None:
        pass

    def describe(self) -> str:
        return "this process"


class ProcessExecutor:
    kind = "local"

    def __init__(self, workers: int | None = None):
        self.workers = max(1, workers or os.cpu_count() or 1)
        self._pool = None
        self.timeline: list[TaskTime] = []

    def _get(self):
        if self._pool is None:
            from concurrent.futures import ProcessPoolExecutor

            # workers end with the command, even when it is killed (kill -9)
            self._pool = ProcessPoolExecutor(
                max_workers=self.workers, initializer=warm_worker, initargs=(os.getpid(),)
            )
        return self._pool

    def share(self, data):
        """``data`` pickled once (:class:`Shared`): each worker unpickles it at its first
        task of the share."""
        return Shared(data)

    def submit(self, fn: Callable, calls: Iterable[tuple]) -> list:
        pool, name = self._get(), _name(fn)
        out = []
        for args in calls:
            submitted = time.time()
            out.append(_Handle(pool.submit(timed_call, fn, *args), name, submitted, self.timeline))
        return out

    def map(self, fn: Callable, items: Iterable) -> list:
        items = list(items)
        if len(items) <= 1:
            return [_Deferred(fn, (item,), self.timeline).result() for item in items]
        return [h.result() for h in self.submit(fn, [(item,) for item in items])]

    def as_completed(self, fn: Callable, items: Iterable) -> Iterator[tuple[int, object]]:
        from concurrent.futures import as_completed

        handles = self.submit(fn, [(item,) for item in list(items)])
        index = {h._future: i for i, h in enumerate(handles)}
        for future in as_completed(list(index)):
            i = index[future]
            yield i, handles[i].result()

    def close(self) -> None:
        """End the pool: wait for the running tasks; called while a KeyboardInterrupt
        propagates (a ``finally`` after Ctrl-C), cancel the pending ones and end the workers
        after a short grace (:func:`torsion.deploy.close_pool`)."""
        if self._pool is not None:
            from torsion.deploy import close_pool

            pool, self._pool = self._pool, None
            close_pool(pool, interrupted=isinstance(sys.exc_info()[1], KeyboardInterrupt))

    def describe(self) -> str:
        return f"local process pool ({self.workers} workers)"


class DaskExecutor:
    kind = "dask"

    def __init__(self, address: str, timeout_s: float = 20.0, warm: bool = True):
        try:
            from distributed import Client
        except ImportError as exc:  # pragma: no cover - dask[distributed] is a dependency
            raise CalibrationError(
                f"--executor dask://…: dask.distributed missing ({exc})"
            ) from None
        self.address = address
        try:
            self.client = Client(address, timeout=timeout_s)
        except (OSError, TimeoutError) as exc:
            raise CalibrationError(
                f"--executor dask://{address.removeprefix('tcp://')}: cannot connect to a dask "
                f"scheduler there ({exc})"
            ) from None
        threads = self.client.nthreads()
        self.workers = max(1, sum(threads.values()))
        self._warm: list = []
        self._warming = warm
        self.timeline: list[TaskTime] = []
        if warm:
            self._warm_up(nonlinear=False)

    def _warm_up(self, nonlinear: bool) -> None:
        """One warm-up task pinned to each worker, all at once; not awaited (a worker's next
        tasks follow it)."""
        self._warm += [
            self.client.submit(
                warm_evaluation,
                nonlinear,
                workers=[w],
                allow_other_workers=False,
                pure=False,
            )
            for w in self.client.nthreads()
        ]

    def warm_up_s(self) -> list[float]:
        """The warm-up tasks' times, in the order submitted (waits for them; 0 for a worker
        that had done that part already)."""
        return [float(f.result()) for f in self._warm]

    def map(self, fn: Callable, items: Iterable) -> list:
        return [h.result() for h in self.submit(fn, [(item,) for item in items])]

    def share(self, data):
        """``data`` scattered to every worker once; tasks given the future receive the data.
        When its models simulate, every worker loads the nonlinear kernel meanwhile."""
        if self._warming and _needs_kernel(data):
            self._warm_up(nonlinear=True)
        return self.client.scatter([data], broadcast=True, hash=False)[0]

    def submit(self, fn: Callable, calls: Iterable[tuple]) -> list:
        name, out = _name(fn), []
        for args in calls:
            submitted = time.time()
            future = self.client.submit(timed_call, fn, *args, pure=False)
            out.append(_Handle(future, name, submitted, self.timeline))
        return out

    def as_completed(self, fn: Callable, items: Iterable) -> Iterator[tuple[int, object]]:
        from distributed import as_completed

        handles = self.submit(fn, [(item,) for item in list(items)])
        index = {h._future.key: i for i, h in enumerate(handles)}
        for future in as_completed([h._future for h in handles]):
            i = index[future.key]
            yield i, handles[i].result()

    def close(self) -> None:
        self._warm = []
        self.client.close()

    def describe(self) -> str:
        return f"dask cluster at {self.address} ({self.workers} threads)"


def timeline_summary(tasks: list[TaskTime], start: float, end: float, workers: int) -> dict:
    """Where the wall time from ``start`` to ``end`` (``time.time()``) went, from the tasks'
    times: ``all_busy`` (every worker running a task), ``partly_busy`` (some running, others
    idle: ``queued`` of it with a submitted task not started yet, the scheduler's or pool's
    latency; ``imbalance`` the rest, a batch's tail or a task submitted late), ``latency``
    (no task running but some under way: sent, or finished and not yet received), ``serial``
    (no task under way: the caller's own work, its surrogate fits and optimiser steps).
    ``task_s``: the tasks' summed run time, ``partly_task_s`` the part of it run while some
    workers were idle; ``idle_s``: the workers' idle share of ``partly_busy``
    (``partly_busy − partly_task_s / workers``), so that ``wall = serial + latency + idle_s +
    task_s / workers`` exactly; ``ideal_s``: ``serial + task_s / workers``. Seconds."""
    events = []
    for t in tasks:
        a, b = max(t.started, start), min(t.finished, end)
        if b > a:
            events += [(a, 0, 1), (b, 0, -1)]
        a, b = max(t.submitted, start), min(t.received, end)
        if b > a:
            events += [(a, 1, 1), (b, 1, -1)]
        a, b = max(t.submitted, start), min(t.started, end)
        if b > a:
            events += [(a, 2, 1), (b, 2, -1)]
    events.sort()
    names = ("all_busy", "queued", "imbalance", "latency", "serial", "partly_task_s")
    out = dict.fromkeys(names, 0.0)
    running = outstanding = waiting = 0
    last = start
    for when, kind, step in [*events, (end, 3, 0)]:
        span = when - last
        if span > 0:
            if running >= workers:
                out["all_busy"] += span
            elif running > 0:
                out["queued" if waiting > 0 else "imbalance"] += span
                out["partly_task_s"] += span * running
            elif outstanding > 0:
                out["latency"] += span
            else:
                out["serial"] += span
        last = when
        if kind == 0:
            running += step
        elif kind == 1:
            outstanding += step
        elif kind == 2:
            waiting += step
    out["partly_busy"] = out["queued"] + out["imbalance"]
    out["task_s"] = sum(t.seconds for t in tasks)
    out["idle_s"] = out["partly_busy"] - out["partly_task_s"] / max(1, workers)
    out["tasks"] = len(tasks)
    out["wall_s"] = end - start
    out["ideal_s"] = out["serial"] + out["task_s"] / max(1, workers)
    return out


def local_cluster(workers: int = 2, start_method: str | None = None, dashboard: bool = True):
    """A dask ``LocalCluster`` on this machine, the way the benchmarks and tests start one:
    ``workers`` processes of one thread each on 127.0.0.1 (the dashboard, when wanted, on a free
    port), forked or spawned by ``start_method`` (dask's default when None). ``close()`` it after
    use; ``make_executor(f"dask://{address}")`` connects to its scheduler."""
    import dask
    from distributed import LocalCluster

    config = {"distributed.worker.multiprocessing-method": start_method} if start_method else {}
    with dask.config.set(config):
        return LocalCluster(
            n_workers=workers,
            processes=True,
            threads_per_worker=1,
            host="127.0.0.1",
            dashboard_address=":0" if dashboard else None,
        )


def make_executor(spec: str | None, workers: int | None = None):
    """``local`` (default), ``serial`` or ``dask://HOST:PORT``."""
    spec = (spec or "local").strip()
    if spec == "serial" or (spec == "local" and workers == 1):
        return SerialExecutor()
    if spec == "local":
        return ProcessExecutor(workers)
    if spec.startswith("dask://"):
        address = spec[len("dask://") :]
        if not address or ":" not in address:
            raise CalibrationError(f"--executor {spec!r}: expected dask://HOST:PORT")
        return DaskExecutor(f"tcp://{address}")
    if spec.startswith("tcp://"):
        return DaskExecutor(spec)
    raise CalibrationError(f"--executor {spec!r}: expected local, serial or dask://HOST:PORT")
