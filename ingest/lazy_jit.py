"""Compiled kernels made on first use: numba is imported only when a pulse signal needs it, so
an ingest of counter-card edges or speed channels never loads it (0.5 s and 60 MB of a fresh
process, issue 29)."""

from __future__ import annotations

_COMPILED: dict = {}


def compiled(python_function, helpers=()):
    """The compiled (numba ``njit``, cached on disk, no GIL) form of ``python_function``.

    ``helpers``: the module-level functions it calls (each calling only those before it), put
    in its module compiled, under their names, so that the compiled function can call them."""
    if hasattr(python_function, "py_func"):  # compiled already, as an earlier kernel's helper
        return python_function
    key = (python_function.__module__, python_function.__qualname__)
    if key not in _COMPILED:
        from numba import njit

        namespace = python_function.__globals__
        for helper in helpers:
            if not hasattr(namespace[helper.__name__], "py_func"):
                namespace[helper.__name__] = njit(cache=True, nogil=True)(helper)
        _COMPILED[key] = njit(cache=True, nogil=True)(python_function)
    return _COMPILED[key]
