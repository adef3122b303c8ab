"""Writing results atomically: kept for the importers not yet moved to :mod:`torsion.fileio`
(``calib/``, ``torsion/cli/model.py``, ``sample_data/generate.py``), where these now live."""

from __future__ import annotations

from torsion.fileio import write_atomic, write_json

__all__ = ["write_atomic", "write_json"]
