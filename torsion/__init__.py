"""torsion — a torsional-vibration workbench: vehicle test logs to calibrated powertrain models.

The installed namespace (``docs/architecture.md``): :mod:`torsion.ingest` (logs, speeds, runs,
order tracking) and :mod:`torsion.model` (parameter sets, networks, linear and nonlinear models)
know nothing of each other; :mod:`torsion.calib` uses both; :mod:`torsion.reports` renders
everything; :mod:`torsion.workflow` composes a whole campaign and :mod:`torsion.cli` parses the
command line. :mod:`torsion.vocabulary` and :mod:`torsion.fileio` are shared by every layer.
"""

# numba's cache next to the package, or a writable folder in a read-only install (before numba)
from torsion.deploy import prepare_environment as _prepare

_prepare()


def __getattr__(name: str):
    """``__version__``, read from the installed metadata when first asked (importlib.metadata
    costs ~30 ms, which every command would pay at start)."""
    if name != "__version__":
        raise AttributeError(f"module 'torsion' has no attribute {name!r}")
    from importlib import metadata

    try:
        version = metadata.version("torsion-workbench")
    except metadata.PackageNotFoundError:  # running from a source tree that was not installed
        version = "0+unknown"
    globals()["__version__"] = version
    return version
