"""Writing results: atomically (a temporary file in the target folder, then a rename)."""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any


def _clean(value: Any) -> Any:
    """JSON has no NaN or infinity: write them as null."""
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if hasattr(value, "tolist"):
        return _clean(value.tolist())
    return value


def write_atomic(path: str | Path, data: bytes) -> Path:
    """Write ``data`` atomically (see :func:`torsion.fileio.write_atomic`)."""
    from torsion.fileio import write_atomic as _write

    return _write(path, data)


def write_json(path: str | Path, payload: Any) -> Path:
    text = json.dumps(_clean(payload), indent=2, allow_nan=False)
    return write_atomic(path, (text + "\n").encode("utf-8"))
