"""The install's environment: a writable numba cache wherever the package is installed.

numba's ``cache=True`` writes next to the compiled module. In a read-only install (a system
site-packages, a container image) without a writable home that fails; :func:`prepare_environment`
then points ``NUMBA_CACHE_DIR`` at the first writable folder of ``$XDG_CACHE_HOME/torsion/numba``,
``~/.cache/torsion/numba`` and the temporary folder, before numba is imported. When none is
writable the kernels run uncached (compiled again in each process) and a warning says so.
"""

from __future__ import annotations

import os
import tempfile
import warnings
from pathlib import Path


def _writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / f".probe-{os.getpid()}"
        probe.write_bytes(b"")
        probe.unlink()
        return True
    except OSError:
        return False


def _package_cache_writable() -> bool:
    import importlib.util

    spec = importlib.util.find_spec("torsion.model")
    for base in (spec.submodule_search_locations or []) if spec else []:
        folder = Path(base)
        cache = folder / "__pycache__"
        target = cache if cache.exists() else folder
        if not os.access(target, os.W_OK):
            return False
    return True


def numba_cache_candidates() -> list[Path]:
    found = []
    if os.environ.get("XDG_CACHE_HOME"):
        found.append(Path(os.environ["XDG_CACHE_HOME"]) / "torsion" / "numba")
    home = os.environ.get("HOME")
    if home:
        found.append(Path(home) / ".cache" / "torsion" / "numba")
    found.append(Path(tempfile.gettempdir()) / f"torsion-numba-{os.getuid()}")
    return found


def prepare_environment() -> str | None:
    """Set ``NUMBA_CACHE_DIR`` when the package folder is read-only; returns the folder chosen."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        return os.environ["NUMBA_CACHE_DIR"]
    try:
        if _package_cache_writable():
            return None
    except Exception:
        pass
    for folder in numba_cache_candidates():
        if _writable(folder):
            os.environ["NUMBA_CACHE_DIR"] = str(folder)
            return str(folder)
    disable_numba_cache()
    warnings.warn(
        "no writable folder for numba's cache (package folder read-only, no writable HOME or "
        "temporary folder): the kernels are compiled again in every process",
        RuntimeWarning,
        stacklevel=2,
    )
    return None


def disable_numba_cache() -> None:
    """Make ``@njit(cache=True)`` compile without caching (nothing written)."""
    try:
        import numba.core.dispatcher as dispatcher
    except ImportError:  # pragma: no cover - numba absent
        return
    dispatcher.Dispatcher.enable_caching = lambda self: None


def die_with_parent() -> None:
    """In a worker process: end when the parent process dies (Linux ``PR_SET_PDEATHSIG``).

    A pool's workers otherwise outlive a command killed with ``kill -9`` and wait forever.
    """
    import ctypes
    import signal
    import sys

    if not sys.platform.startswith("linux"):
        return
    try:
        libc = ctypes.CDLL("libc.so.6", use_errno=True)
        pr_set_pdeathsig = 1
        libc.prctl(pr_set_pdeathsig, signal.SIGKILL, 0, 0, 0)
    except OSError:  # pragma: no cover - no libc: workers end when their queue closes
        return
    if os.getppid() == 1:  # the parent died before the call
        os._exit(1)
