"""Compiled element laws, compiled by numba only when the simulation needs them.

An element module holds its schema, NumPy law and linearisation beside its compiled law, and
the light paths (a network read and validated, the linear model, ``torsion modes``) import it
without numba (its import alone costs about a quarter of a second: issue 16's light start).
:func:`compiled_law` marks a compiled law; it stays a :class:`CompiledLaw` (the Python function,
with ``py_func``) until :func:`compile_laws` -- called by :mod:`torsion.model.nonlinear_kernel`
at its import, or by the first call of a law from Python -- makes every marked law a numba
dispatcher and puts the dispatchers in place of the markers in the element modules' namespaces.
numba resolves a compiled function's globals when it types it, not when it is decorated, so the
kernel and the laws calling each other see the dispatchers. The options are numba's ``njit``
options; ``cache=True``, ``error_model="numpy"`` and ``_nrt=False`` are the default.
"""

from __future__ import annotations

import functools
import sys
from typing import Any

DEFAULT_OPTIONS = {"cache": True, "error_model": "numpy", "_nrt": False}
_LAWS: list[CompiledLaw] = []
_COMPILED = [False]


class CompiledLaw:
    """A compiled law before numba is loaded: ``py_func`` is the law; a call or any dispatcher
    attribute (``signatures``, ...) compiles every law first (:func:`compile_laws`)."""

    def __init__(self, py_func, options: dict[str, Any]):
        self.py_func = py_func
        self.options = options
        self.dispatcher = None
        functools.update_wrapper(self, py_func)

    def __call__(self, *args):
        return self.compiled()(*args)

    def __getattr__(self, name: str):
        if name.startswith("__") or name in ("py_func", "options", "dispatcher"):
            raise AttributeError(name)
        return getattr(self.compiled(), name)

    def compiled(self):
        if self.dispatcher is None:
            compile_laws()
        return self.dispatcher


def compiled_law(**options):
    """Decorator: a numba-compiled law (njit with ``options`` over :data:`DEFAULT_OPTIONS`),
    compiled when the simulation first needs it."""

    def decorate(py_func):
        merged = {**DEFAULT_OPTIONS, **options}
        if _COMPILED[0]:  # a module imported after the laws were compiled: compile it now
            from numba import njit

            return njit(**merged)(py_func)
        law = CompiledLaw(py_func, merged)
        _LAWS.append(law)
        return law

    return decorate


def compile_laws() -> None:
    """Every marked law a numba dispatcher, in place of its marker in every module of
    ``torsion.model`` (the laws are imported by name across element modules)."""
    from numba import njit

    for law in _LAWS:
        if law.dispatcher is None:
            law.dispatcher = njit(**law.options)(law.py_func)
    _COMPILED[0] = True
    for name, module in list(sys.modules.items()):
        if not name.startswith("torsion.model") or module is None:
            continue
        namespace = vars(module)
        for key, value in list(namespace.items()):
            if isinstance(value, CompiledLaw):
                namespace[key] = value.compiled()
