"""Warming the compiled kernels: compile (first run after an install) or load from numba's cache
every kernel the demo uses, so that a background process fills the cache while the foreground
ingests (:func:`start_warm_kernels`). The cache itself (where it is, stale kernels) is
:mod:`torsion.deploy`'s, in the shared layer; the warm-ups run kernels of ingest and the model,
so they live here, above both.
"""

from __future__ import annotations

from torsion import deploy

KERNELS = ("tracking", "edges", "simulate", "canlogs")  # the order :func:`warm_kernels` takes


def warm_kernels(kernels: tuple[str, ...] = KERNELS) -> dict[str, float]:
    """Compile, or load from numba's cache, every compiled kernel the demo uses; returns the
    seconds each group took (about 9 s of CPU on the first run after an install, 0.4 s for
    numba's start when cached).

    - ``"tracking"``: the Vold-Kalman banded solver (``ingest.tracking.vkf``) and the compiled
      low-pass recursion of its path (``torsion.dsp``);
    - ``"edges"``: the pulse edge detectors (``ingest.speed``), fixed and adaptive thresholds,
      for float32 and float64 samples (whichever the logs hold);
    - ``"canlogs"``: the line scanners of the ASC, TRC and CSV logs (``ingest.textscan``);
    - ``"simulate"``: the nonlinear integrator generated for the preset's network topology
      (``model.specialised_kernel``: every gear and load of the study's truck), with the element
      and engine functions it calls, through a 10 ms run of the preset in 10th gear.

    Safe in a background process while another uses the same cache: numba writes its cache
    files whole (write, then rename), and a process that finds no entry compiles for itself.
    When the cache is disabled (:func:`torsion.deploy.prepare_environment` found no writable
    folder) a warm-up serves no other process: nothing is compiled and an empty dict is returned.
    """
    import time

    unknown = set(kernels) - set(KERNELS)
    if unknown:
        raise ValueError(f"unknown kernel group(s) {sorted(unknown)}; known: {list(KERNELS)}")
    deploy.prepare_environment()
    if not deploy.numba_cache_enabled():
        return {}
    seconds: dict[str, float] = {}
    for name in kernels:
        t0 = time.perf_counter()
        _WARM_UPS[name]()
        seconds[name] = time.perf_counter() - t0
    return seconds


def _warm_tracking() -> None:
    import numpy as np

    from torsion.ingest.tracking import vkf

    rate = 1000.0
    t = np.arange(2000) / rate
    angle = 10.0 * t + 2.0 * t * t
    vkf.vold_kalman(np.cos(2 * np.pi * 3 * angle), rate, angle, (3.0, 6.0), bandwidth_hz=2.0)
    from torsion import dsp

    with dsp.compiled_filters():  # the low-passes of the Vold-Kalman path
        dsp.sosfiltfilt(dsp.butter(4, 2.0, fs=rate, output="sos"), angle)


def _warm_edges() -> None:
    import numpy as np

    from torsion.ingest import speed

    wave = np.sin(np.linspace(0.0, 60.0, 3000))
    for dtype in (np.float32, np.float64):
        for limits in ({}, {"lower": -0.5, "upper": 0.5}):
            speed.EdgeDetector(1000.0, **limits).feed(wave.astype(dtype))
    # the edge repair's compiled running median (numba is loaded now)
    speed.edges_to_speed(np.cumsum(np.full(200, 0.01)), 10)


def _warm_simulate() -> None:
    from torsion.model.nonlinear import warm_kernel

    warm_kernel()


def _warm_canlogs() -> None:
    from torsion.ingest import textblocks

    textblocks.warm_scanners()


_WARM_UPS = {
    "tracking": _warm_tracking,
    "edges": _warm_edges,
    "simulate": _warm_simulate,
    "canlogs": _warm_canlogs,
}


def start_warm_kernels(kernels: tuple[str, ...] = KERNELS):
    """Start :func:`warm_kernels` in a background process (``subprocess.Popen``, output
    discarded, lower priority); ``.wait()`` on it before the first command that needs the
    kernels, or leave it: a process that needs a kernel before it is cached compiles it itself.
    Returns None when the cache is disabled (a warm-up would help no one)."""
    import subprocess
    import sys

    deploy.prepare_environment()
    if not deploy.numba_cache_enabled():
        return None
    import os

    # the warm-up ends with the command, even when it is killed (kill -9)
    code = (
        "import os\n"
        "from torsion.deploy import die_with_parent\n"
        f"die_with_parent({os.getpid()})\n"
        "os.nice(5) if hasattr(os, 'nice') else None\n"
        "from torsion.workflow.warm import warm_kernels\n"
        f"warm_kernels({tuple(kernels)!r})\n"
    )
    return subprocess.Popen(
        [sys.executable, "-c", code],
        stdin=subprocess.DEVNULL,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
    )
