"""What a calibration returns: :class:`CalibrationResult`, the typed face of ``calibration.json``.

:func:`calib.campaign.calibrate` writes ``calibration.json`` (its layout is docs/results.md) and
returns this object; :meth:`CalibrationResult.load` reads it back from a results folder. The
command line, the campaign workflow, the demo and the report use the attributes (SI values,
display values in the parameter set's units, the fit quality), never the JSON keys. The whole
JSON document stays available as :meth:`to_json_dict` (and ``result["key"]`` reads one of its
entries) for tools that want every detail.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

# the columns that say which target a row of calibration.json's "cases" (and cases.csv) is
CASE_KEYS = (
    "case",
    "gear",
    "load",
    "load_kg",
    "throttle",
    "quantity",
    "mode",
    "location",
    "order",
    "unit",
)


def _number(value: Any) -> float:
    return math.nan if value is None else float(value)


@dataclass(frozen=True)
class ParameterEstimate:
    """One parameter after the fit. ``value``/``stderr``/``initial`` in SI (``unit``), the same
    in the parameter set's own unit in ``display_*``; ``derived_from`` names the free factor a
    key was set by (``halfshafts`` for the four half-shaft stiffnesses)."""

    name: str
    value: float
    stderr: float
    initial: float
    unit: str
    display_value: float
    display_stderr: float
    display_initial: float
    display_unit: str
    at_bound: bool = False
    derived_from: str | None = None
    # the standard error's parts (display unit): the targets' sigmas (and the free parameters'
    # priors), and the unfreed parameters' priors (calib.nuisance); total² = their squares' sum
    display_stderr_measurement: float = math.nan
    display_stderr_model: float = math.nan
    model_sources: tuple = ()  # ({"parameter", "shift"}, ...): the largest model parts, SI

    @property
    def relative_change(self) -> float:
        """``value / initial − 1``."""
        return self.value / self.initial - 1.0 if self.initial else math.nan

    @classmethod
    def from_json_dict(cls, name: str, d: dict) -> ParameterEstimate:
        shown = d.get("display") or d
        return cls(
            name=name,
            value=_number(d.get("value")),
            stderr=_number(d.get("stderr")),
            initial=_number(d.get("initial")),
            unit=str(d.get("unit", "")),
            display_value=_number(shown.get("value")),
            display_stderr=_number(shown.get("stderr")),
            display_initial=_number(shown.get("initial")),
            display_unit=str(shown.get("unit", d.get("unit", ""))),
            at_bound=bool(d.get("at_bound", False)),
            derived_from=d.get("derived_from"),
            display_stderr_measurement=_number(shown.get("stderr_measurement")),
            display_stderr_model=_number(shown.get("stderr_model")),
            model_sources=tuple(d.get("model_sources") or ()),
        )


@dataclass(frozen=True)
class FitQuality:
    """χ²/dof against its limit, the worst targets (``residual_sigma`` each), the parameters
    that ended at a bound; ``warning`` is the text shown when the fit is not trustworthy."""

    chi2_per_dof: float
    limit: float
    warning: str | None
    worst: tuple[dict, ...] = ()
    at_bound: tuple[str, ...] = ()

    @property
    def acceptable(self) -> bool:
        return math.isfinite(self.chi2_per_dof) and self.chi2_per_dof <= self.limit

    @classmethod
    def from_json_dict(cls, d: dict | None) -> FitQuality:
        d = d or {}
        return cls(
            chi2_per_dof=_number(d.get("chi2_per_dof")),
            limit=_number(d.get("limit", 3.0)),
            warning=d.get("warning"),
            worst=tuple(d.get("worst") or ()),
            at_bound=tuple(d.get("at_bound") or ()),
        )


@dataclass
class CalibrationResult:
    """The outcome of :func:`calib.campaign.calibrate` (see the module doc)."""

    status: str
    method: str
    fidelity: str
    cost_before: float
    cost: float
    chi2_per_dof: float
    parameters: dict[str, ParameterEstimate]
    free: tuple[str, ...]
    quality: FitQuality
    warnings: list[str] = field(default_factory=list)
    cases: list[dict] = field(default_factory=list)  # one row per target (docs/results.md)
    case_fits: list[dict] = field(default_factory=list)
    folder: Path | None = None
    _json: dict = field(default_factory=dict, repr=False)

    @property
    def fitted(self) -> dict[str, ParameterEstimate]:
        """The free parameters (not the keys a common factor set)."""
        return {k: v for k, v in self.parameters.items() if v.derived_from is None}

    def value(self, name: str) -> float:
        """The fitted SI value of parameter ``name`` (a key or a free factor)."""
        try:
            return self.parameters[name].value
        except KeyError:
            raise KeyError(
                f"{name!r} is not a calibrated parameter; these are: {', '.join(self.parameters)}"
            ) from None

    @property
    def parameters_toml(self) -> Path | None:
        """The calibrated parameter set (loadable with ``--params``), when written."""
        return self.folder / "parameters.toml" if self.folder is not None else None

    def to_json_dict(self) -> dict:
        """The full ``calibration.json`` document."""
        return self._json

    def __getitem__(self, key: str) -> Any:
        """``result["key"]``: the ``calibration.json`` entry (scripts written against the file)."""
        return self._json[key]

    def get(self, key: str, default: Any = None) -> Any:
        return self._json.get(key, default)

    @classmethod
    def from_json_dict(cls, d: dict, folder: str | Path | None = None) -> CalibrationResult:
        return cls(
            status=str(d.get("status", "")),
            method=str(d.get("method", "")),
            fidelity=str(d.get("fidelity", "")),
            cost_before=_number(d.get("cost_before")),
            cost=_number(d.get("cost")),
            chi2_per_dof=_number(d.get("chi2_per_dof")),
            parameters={
                name: ParameterEstimate.from_json_dict(name, p)
                for name, p in (d.get("parameters") or {}).items()
            },
            free=tuple(d.get("free") or ()),
            quality=FitQuality.from_json_dict(d.get("quality")),
            warnings=list(d.get("warnings") or ()),
            cases=list(d.get("cases") or ()),
            case_fits=list(d.get("case_fits") or ()),
            folder=Path(folder) if folder is not None else None,
            _json=d,
        )

    @property
    def misfit(self) -> list[str]:
        """The misfit warnings (calib.diagnostics): targets beyond 3 sigma, one-sided residuals,
        per-case fits that disagree, fits at a bound; each with the likeliest unfreed causes."""
        return list(self._json.get("misfit") or [])

    def write(self, folder: str | Path) -> Path:
        """Write ``calibration.json`` into ``folder`` (atomically)."""
        from torsion.fileio import write_json

        return write_json(Path(folder) / "calibration.json", self.to_json_dict())

    @classmethod
    def load(cls, folder: str | Path) -> CalibrationResult:
        """Read ``calibration.json`` from a calibration folder (or the file itself)."""
        path = Path(folder)
        if path.is_dir():
            path = path / "calibration.json"
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, ValueError) as exc:
            from .errors import CalibrationError

            raise CalibrationError(f"{path}: not a readable calibration result ({exc})") from exc
        return cls.from_json_dict(data, path.parent)
