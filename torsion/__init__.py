"""torsion — a torsional-vibration workbench: vehicle test logs to calibrated powertrain models.

The installed namespace (``docs/architecture.md``): :mod:`torsion.ingest` (logs, speeds, runs,
order tracking) and :mod:`torsion.model` (parameter sets, networks, linear and nonlinear models)
know nothing of each other; :mod:`torsion.calib` uses both; :mod:`torsion.reports` renders
everything; :mod:`torsion.workflow` composes a whole campaign and :mod:`torsion.cli` parses the
command line. :mod:`torsion.vocabulary` and :mod:`torsion.fileio` are shared by every layer.
"""

from importlib import metadata as _metadata

try:
    __version__ = _metadata.version("torsion-workbench")
except _metadata.PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0+unknown"

# numba's cache next to the package, or a writable folder in a read-only install (before numba)
from torsion.deploy import prepare_environment as _prepare

_prepare()
