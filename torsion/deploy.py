"""The install's environment: a writable numba cache wherever the package is installed.

numba's ``cache=True`` writes next to the compiled module. In a read-only install (a system
site-packages, a container image) without a writable home that fails; :func:`prepare_environment`
then points ``NUMBA_CACHE_DIR`` at the first writable folder of ``$XDG_CACHE_HOME/torsion/numba``,
``~/.cache/torsion/numba`` and the temporary folder, before numba is imported. When none is
writable the kernels run uncached (compiled again in each process) and a warning says so.
Cached kernels older than any of their sources are removed first (:func:`drop_stale_kernels`:
numba itself checks only the file of the function it caches).

This module is of the shared bottom layer and imports none above it: the warm-ups that compile
the kernels live with the chains that use them (:mod:`torsion.workflow.warm`).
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
    """Set ``NUMBA_CACHE_DIR`` when the package folder is read-only; returns the folder chosen.
    Compiled kernels older than their sources are removed (:func:`drop_stale_kernels`)."""
    if os.environ.get("NUMBA_CACHE_DIR"):
        drop_stale_kernels()
        return os.environ["NUMBA_CACHE_DIR"]
    try:
        if _package_cache_writable():
            drop_stale_kernels()
            return None
    except Exception:
        pass
    for folder in numba_cache_candidates():
        if _writable(folder):
            os.environ["NUMBA_CACHE_DIR"] = str(folder)
            drop_stale_kernels()
            return str(folder)
    disable_numba_cache()
    warnings.warn(
        "no writable folder for numba's cache (package folder read-only, no writable HOME or "
        "temporary folder): the kernels are compiled again in every process",
        RuntimeWarning,
        stacklevel=2,
    )
    return None


def generated_kernel_dir() -> Path | None:
    """The folder of the kernels generated per network (:mod:`torsion.model.specialised_kernel`):
    ``generated/<install>`` in ``NUMBA_CACHE_DIR`` when set, else in the first writable folder
    of :func:`numba_cache_candidates`; None when none is writable or caching is off.

    ``<install>`` is a hash of this package's folder: two installs (a release and a checkout,
    two venvs) share the user's cache folder but never each other's generated files, so the
    removal of a topology's older kernels (generated from other sources) cannot remove a file
    another install's process is loading."""
    if _CACHE_DISABLED:
        return None
    import hashlib

    install = hashlib.sha256(str(Path(__file__).resolve().parent).encode()).hexdigest()[:12]
    roots = [Path(os.environ["NUMBA_CACHE_DIR"])] if os.environ.get("NUMBA_CACHE_DIR") else []
    for root in roots or numba_cache_candidates():
        if _writable(root / "generated" / install):
            return root / "generated" / install
    return None


# The sources of every cached kernel: numba checks only the file of the function it caches, but
# a kernel inlines the element and engine functions (and freezes the constants) of these files.
KERNEL_SOURCES = (
    ("torsion.model", "**/*.py"),
    ("torsion.ingest", "speed.py"),
    ("torsion.ingest", "tracking/*.py"),
    ("torsion", "dsp.py"),
)
STAMP_NAME = "torsion-kernel-sources.sha256"
# beside the stamp: each source's path, size and modification time when the stamp was last
# found right; while they are the same, no source is read or hashed at start-up
SIGNATURE_NAME = "torsion-kernel-sources.stat"


def _package_folders(package: str) -> list[Path]:
    import importlib.util

    if package == "torsion":
        return [Path(__file__).resolve().parent]
    spec = importlib.util.find_spec(package)
    return [Path(p) for p in (spec.submodule_search_locations or [])] if spec else []


def kernel_sources() -> list[Path]:
    """The source files of the cached kernels (:data:`KERNEL_SOURCES`), sorted."""
    found: set[Path] = set()
    for package, pattern in KERNEL_SOURCES:
        for folder in _package_folders(package):
            found.update(p for p in folder.glob(pattern) if "__pycache__" not in p.parts)
    return sorted(found)


def kernel_fingerprint(sources: list[Path] | None = None) -> str:
    import hashlib

    digest = hashlib.sha256()
    for path in kernel_sources() if sources is None else sources:
        digest.update(path.name.encode())
        digest.update(path.read_bytes())
    return digest.hexdigest()


def source_signature(sources: list[Path]) -> str:
    """The sources' paths, sizes and modification times (ns), one line each: what a start-up
    compares before it reads and hashes them (:data:`SIGNATURE_NAME`)."""
    lines = []
    for path in sources:
        st = path.stat()
        lines.append(f"{path}\t{st.st_size}\t{st.st_mtime_ns}")
    return "\n".join(lines) + "\n"


def _write_text(path: Path, text: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    partial = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    partial.write_text(text, encoding="utf-8")
    os.replace(partial, path)


def drop_stale_kernels() -> int:
    """Remove numba's cached kernels when any of their sources changed since they were made
    (an upgrade or an edit of an element file, which numba itself does not see); returns how
    many cache files went. The fingerprint of the sources is kept beside the cache
    (:data:`STAMP_NAME`); only numba's index and data files of the kernel sources' modules are
    removed. A cache that cannot be written is left alone. The sources are read and hashed only
    when their paths, sizes or modification times differ from the last check's
    (:data:`SIGNATURE_NAME`): a start-up with nothing changed stats them and reads one file."""
    try:
        sources = kernel_sources()
        root = os.environ.get("NUMBA_CACHE_DIR")
        if root:
            stamp = Path(root) / STAMP_NAME
            folders = [Path(root)]
            pattern = "**/{stem}.*.nb[ic]"
        else:
            stamp = Path(__file__).resolve().parent / "__pycache__" / STAMP_NAME
            folders = sorted({p.parent / "__pycache__" for p in sources})
            pattern = "{stem}.*.nb[ic]"
        signature_file = stamp.with_name(SIGNATURE_NAME)
        signature = source_signature(sources)
        if stamp.is_file() and signature_file.is_file():
            if signature_file.read_text(encoding="utf-8") == signature:
                return 0
        stamp_text = kernel_fingerprint(sources)
        if stamp.is_file() and stamp.read_text(encoding="ascii").strip() == stamp_text:
            _write_text(signature_file, signature)  # touched, not changed
            return 0
        stems = {p.stem for p in sources}
        removed = 0
        for folder in folders:
            if not folder.is_dir():
                continue
            for stem in stems:
                for cached in folder.glob(pattern.format(stem=stem)):
                    cached.unlink(missing_ok=True)
                    removed += 1
        _write_text(stamp, stamp_text + "\n")
        _write_text(signature_file, signature)
        return removed
    except OSError:  # a read-only cache: numba's own checks still apply
        return 0


_CACHE_DISABLED = False


def disable_numba_cache() -> None:
    """Make ``@njit(cache=True)`` compile without caching (nothing written)."""
    global _CACHE_DISABLED
    try:
        import numba.core.dispatcher as dispatcher
    except ImportError:  # pragma: no cover - numba absent
        return
    dispatcher.Dispatcher.enable_caching = lambda self: None
    _CACHE_DISABLED = True


def numba_cache_enabled() -> bool:
    """False when :func:`prepare_environment` found no writable folder for numba's cache."""
    return not _CACHE_DISABLED


def die_with_parent(parent_pid: int | None = None) -> None:
    """In a worker process: end when the parent process dies (Linux ``PR_SET_PDEATHSIG``).

    A pool's workers otherwise outlive a command killed with ``kill -9`` and wait forever.
    ``parent_pid``: the pid of the process that started this one; when the parent is no
    longer it (it died before the call, and this process was handed to a reaper, which need
    not be pid 1 in a container), the process ends at once.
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
    if os.getppid() == 1 or (parent_pid is not None and os.getppid() != parent_pid):
        os._exit(1)  # the parent died before the call


def pool_worker_start(parent_pid: int | None = None) -> None:
    """A process pool worker's start-up: it ignores SIGINT and dies with its parent.

    Ctrl-C in a terminal sends SIGINT to every process of the group; a worker that took it
    could die inside the pool's queue lock, and the parent, joining its workers, would wait
    forever. The parent decides instead (:func:`close_pool`)."""
    import signal

    signal.signal(signal.SIGINT, signal.SIG_IGN)
    die_with_parent(parent_pid)


POOL_GRACE_S = 2.0  # how long an interrupted command waits for its workers before ending them


def close_pool(pool, interrupted: bool, grace_s: float = POOL_GRACE_S) -> None:
    """Shut down a :class:`concurrent.futures.ProcessPoolExecutor`.

    Normally: wait for the running tasks (pending ones are cancelled). ``interrupted`` (a
    KeyboardInterrupt): cancel the pending tasks, give the running ones ``grace_s`` seconds,
    then terminate (SIGTERM, then SIGKILL) the workers still alive, so that no exit handler
    waits on a stuck worker and no worker outlives the command."""
    if not interrupted:
        pool.shutdown(wait=True, cancel_futures=True)
        return
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    end_processes(processes, grace_s)


def end_processes(processes, grace_s: float = POOL_GRACE_S) -> None:
    """Wait up to ``grace_s`` seconds in all for ``processes`` (multiprocessing processes) to
    end, then terminate (SIGTERM, then SIGKILL) those still alive."""
    import time

    deadline = time.monotonic() + grace_s
    for process in processes:
        process.join(max(0.0, deadline - time.monotonic()))
    for ending in ("terminate", "kill"):
        alive = [p for p in processes if p.is_alive()]
        for process in alive:
            getattr(process, ending)()
        for process in alive:
            process.join(1.0)
