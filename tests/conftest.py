"""Test-session setup shared by every test folder.

The tests must import the workbench the way users do, as the installed ``torsion`` namespace.
``python -m pytest`` puts the working directory on ``sys.path``; from the repository root that
would make the bare folders (``model``, ``ingest``, …) importable and hide a module that still
refers to one of them, so the repository root is taken off the path here.
"""

from __future__ import annotations

import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:] = [p for p in sys.path if Path(p or ".").resolve() != ROOT]
