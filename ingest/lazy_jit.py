"""Compiled kernels made on first use: numba is imported only when a pulse signal needs it, so
an ingest of counter-card edges or speed channels never loads it (0.5 s and 60 MB of a fresh
process, issue 29)."""

from __future__ import annotations

_COMPILED: dict = {}


def compiled(python_function):
    """The compiled (numba ``njit``, cached on disk, no GIL) form of ``python_function``."""
    key = (python_function.__module__, python_function.__qualname__)
    if key not in _COMPILED:
        from numba import njit

        _COMPILED[key] = njit(cache=True, nogil=True)(python_function)
    return _COMPILED[key]
