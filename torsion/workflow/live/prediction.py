"""The model beside the measurement: the predicted order cut of a detected gear and load.

For the gear, load and throttle of the run in progress, :func:`predicted_cut` builds the
calibration's :class:`~torsion.calib.target_types.Case` and simulates it like-for-like, as the
calibration's nonlinear predictions do (:func:`torsion.calib.predict.run_up_scenario` and the
same sensor chain and decimation), then tracks the simulated speeds with the session's
:class:`~torsion.ingest.tracking.settings.TrackingSettings`: the predicted cut of each order at
each place. :class:`PredictionWorker` runs it in a worker process (once per gear and load), so
the stream is never blocked; the session draws the cut when it is ready.
"""

from __future__ import annotations

import concurrent.futures
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Conditions:
    gear: int
    load: str
    load_kg: float
    throttle: float
    start_rpm: float
    teeth: tuple = ()


def predicted_cut(params_path: str, conditions: Conditions, settings) -> dict:
    """``{place: {order: (rpm, amplitude_rpm)}}`` of the like-for-like simulated run-up."""
    from torsion.calib import predict
    from torsion.calib.target_types import Case
    from torsion.ingest.tracking import track_speeds
    from torsion.model.params import load_parameters

    params = load_parameters(params_file=params_path)
    case = Case(
        name=f"live_g{conditions.gear}_{conditions.load}",
        gear=conditions.gear,
        load=conditions.load,
        load_kg=conditions.load_kg,
        throttle=conditions.throttle,
        start_rpm=conditions.start_rpm,
        rate_hz=2048.0,
        tracking=settings,
        teeth=conditions.teeth,
    )
    scenario, _ = predict.run_up_scenario(case, predict.MAX_SIMULATED_RPM)
    _, t, speeds = predict._simulate(predict.case_parameters(params, case), case, scenario)
    above = np.flatnonzero(speeds["flywheel"] >= conditions.start_rpm)
    i0 = int(above[0]) if len(above) else 0
    kwargs = settings.kwargs()
    kwargs.pop("channels", None)
    reference = kwargs.pop("reference", None) or "flywheel"
    tracked = track_speeds(
        t[i0:], {k: v[i0:] for k, v in speeds.items()}, reference=reference, **kwargs
    )
    out: dict = {}
    for place, channel in tracked.channels.items():
        for order, track in channel.orders.items():
            out.setdefault(place, {})[float(order)] = (
                np.asarray(track.rpm, dtype=float),
                np.asarray(track.amplitude_rpm, dtype=float),
            )
    return out


class PredictionWorker:
    """One worker process; one simulation per (gear, load, throttle), cached."""

    def __init__(self, params_path: str | None, settings):
        self.params_path, self.settings = params_path, settings
        self._pool = None
        self._futures: dict = {}
        self.results: dict = {}
        self.errors: list[str] = []

    def request(self, conditions: Conditions) -> None:
        if self.params_path is None:
            return
        key = (conditions.gear, conditions.load, conditions.throttle)
        if key in self._futures:
            return
        if self._pool is None:
            import multiprocessing

            self._pool = concurrent.futures.ProcessPoolExecutor(
                1, mp_context=multiprocessing.get_context("spawn")
            )
        self._futures[key] = self._pool.submit(
            predicted_cut, self.params_path, conditions, self.settings
        )

    @property
    def requested(self) -> list:
        """The (gear, load, throttle) keys asked for, in order."""
        return list(self._futures)

    def ready(self) -> list:
        """The keys whose prediction finished since the last call."""
        done = []
        for key, future in list(self._futures.items()):
            if key in self.results or not future.done():
                continue
            try:
                self.results[key] = future.result()
            except Exception as exc:  # a failed prediction is said, the stream goes on
                self.results[key] = None
                self.errors.append(f"prediction for gear {key[0]}, {key[1]}: {exc}")
            done.append(key)
        return done

    def wait(self, timeout_s: float) -> None:
        futures = [f for k, f in self._futures.items() if k not in self.results]
        if futures:
            concurrent.futures.wait(futures, timeout=timeout_s)

    def close(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=False, cancel_futures=True)
