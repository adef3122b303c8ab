"""Reading a campaign's results folder (``docs/results.md``) for the report and the recording.

Every part is optional: a missing file is a missing section, an unreadable one a warning carried
into the report (naming the file and what was wrong), never an error. Nothing here computes: the
numbers are the ones the other commands wrote.
"""

from __future__ import annotations

import csv
import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from torsion.ingest.folder import IngestFolder

from torsion.errors import InputError
from torsion.vocabulary import PLACES, THROTTLES, throttle_fraction

# The place whose 3rd-order resonance decides a case's verdict and the Table-1 view: the gearbox
# input carries the largest fluctuation of the clutch-damper mode (the study's Figures 9 and 15).
RESONANCE_PLACE = "gearbox_input"
# files of a stage folder that are not runs: torsion run's record of a finished stage
# (torsion.workflow.campaign)
STAGE_RECORDS = ("stage.json",)


class ReportError(InputError):
    """A results folder that cannot make a report; the message says what is missing."""


@dataclass
class Case:
    """One analysed run: a gear / load / throttle case, measured and (maybe) simulated."""

    run: str
    gear: int | None = None
    load: str | None = None
    throttle: str | None = None
    row: dict[str, str] = field(default_factory=dict)  # the runs.csv row, as text
    measured_csv: Path | None = None
    simulated_csv: Path | None = None
    measured: dict[str, Any] | None = None  # tracking JSON of the measured run
    simulated: dict[str, Any] | None = None  # tracking JSON of the simulated run
    measured_json: Path | None = None
    simulated_json: Path | None = None

    @property
    def label(self) -> str:
        parts = [f"gear {self.gear}" if self.gear is not None else "gear ?"]
        parts.append(f"{self.load} load" if self.load else "load ?")
        if not self.throttle:
            parts.append("throttle ?")
        elif self.throttle.lower() in THROTTLES:
            parts.append(self.throttle.upper())
        else:
            parts.append(f"throttle {self.throttle_fraction:.0%}")
        return ", ".join(parts)

    @property
    def throttle_fraction(self) -> float:
        """The throttle as a fraction (wot 1, pot 0.5, a number as written; 1 if unknown)."""
        try:
            return throttle_fraction(self.throttle or "wot")
        except ValueError:
            return 1.0

    @property
    def sort_key(self) -> tuple:
        return (
            self.gear if self.gear is not None else 99,
            str(self.load or ""),
            str(self.throttle or ""),
            self.run,
        )


@dataclass
class CampaignResults:
    """What a results folder holds; ``None`` / empty for the parts that do not exist."""

    root: Path
    cases: list[Case] = field(default_factory=list)
    summary: dict[str, Any] | None = None  # ingest/summary.json
    calibration: dict[str, Any] | None = None  # calibration/calibration.json
    calibration_cases: list[dict[str, str]] = field(default_factory=list)  # cases.csv
    convergence: dict[str, dict[str, list[float]]] = field(default_factory=dict)  # per fit
    calibrated_parameters: Path | None = None  # calibration/parameters.toml
    initial_parameters: Path | None = None  # parameters/preset.toml
    warnings: list[str] = field(default_factory=list)  # problems met reading the folder
    incomplete: list[str] = field(default_factory=list)  # stage folders whose run did not finish

    @property
    def calibration_dir(self) -> Path:
        return self.root / "calibration"

    @property
    def has_calibration(self) -> bool:
        return bool(
            self.calibration
            or self.calibration_cases
            or self.convergence
            or self.calibrated_parameters
        )


# the folder being read: every file read must resolve inside it (set by load_results)
_ROOT: list[Path] = []


def _inside(path: Path, warnings: list[str]) -> bool:
    """True for a regular file inside the results folder; a link or name out of it is a warning."""
    if not _ROOT:
        return path.is_file()
    if not (path.is_file() or path.is_symlink()):
        return False
    try:
        resolved = path.resolve(strict=True)
    except (OSError, RuntimeError):
        warnings.append(f"{path}: a broken link; not read")
        return False
    if not resolved.is_relative_to(_ROOT[-1]):
        warnings.append(f"{path}: points out of the results folder (to {resolved}); not read")
        return False
    if not resolved.is_file():
        return False
    return True


def safe_run_name(name: str) -> bool:
    """A run name that can be a file name: no folder separators, no '..', no control characters."""
    return bool(
        name
        and name not in (".", "..")
        and not name.startswith(".")
        and "/" not in name
        and "\\" not in name
        and not any(ord(c) < 32 for c in name)
        and len(name.encode("utf-8", "surrogateescape")) <= 200
    )


def _valid_tracking(data: dict[str, Any] | None, path: Path, warnings: list[str]):
    """A tracking JSON whose ``channels`` is an object of objects (else a warning, None)."""
    if data is None:
        return None
    channels = data.get("channels")
    if channels is None:
        return data
    if not isinstance(channels, dict):
        warnings.append(
            f"{path}: 'channels' must be an object of channel name to results, found a "
            f"{type(channels).__name__}; not used"
        )
        return None
    for name, entry in channels.items():
        orders = entry.get("orders") if isinstance(entry, dict) else None
        if not isinstance(entry, dict) or not isinstance(orders, dict | None):
            warnings.append(f"{path}: channel {name!r} is not a tracking result; not used")
            return None
        if any(not isinstance(v, dict) for v in (orders or {}).values()):
            warnings.append(f"{path}: channel {name!r}: an order is not an object; not used")
            return None
    return data


def read_json(path: Path, warnings: list[str]) -> dict[str, Any] | None:
    if not _inside(path, warnings):
        return None
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        warnings.append(f"{path}: not read ({exc})")
        return None
    except json.JSONDecodeError as exc:
        warnings.append(f"{path}: malformed JSON at line {exc.lineno}, column {exc.colno}")
        return None
    if not isinstance(data, dict):
        warnings.append(f"{path}: expected a JSON object, found {type(data).__name__}")
        return None
    return data


def read_csv_rows(path: Path, warnings: list[str]) -> list[dict[str, str]]:
    if not _inside(path, warnings):
        return []
    try:
        with open(path, encoding="utf-8-sig", newline="") as handle:
            return [
                {str(k).strip(): (v or "").strip() for k, v in row.items() if k is not None}
                for row in csv.DictReader(handle)
            ]
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        warnings.append(f"{path}: not read ({exc})")
        return []


def number(value: Any) -> float:
    """``value`` as a float, NaN when it is missing or not a number (JSON null, '', 'n/a')."""
    if value is None or isinstance(value, bool):
        return math.nan
    try:
        return float(value)
    except (TypeError, ValueError):
        return math.nan


def read_convergence(path: Path, warnings: list[str]) -> dict[str, dict[str, list[float]]]:
    """``convergence.csv`` as numeric columns per fit: ``{fit: {"iteration": […], "cost": […],
    "<parameter> [unit]": […]}}``.

    A ``fit`` column (one history per fit: each case, the joint fit) splits the rows; without
    one every row belongs to the fit ``""``. Text columns (``method``) are left out; a missing
    ``iteration`` column is the row number.
    """
    rows = read_csv_rows(path, warnings)
    if not rows:
        return {}
    names = list(rows[0])
    if "cost" not in names:
        warnings.append(f"{path}: no 'cost' column (columns: {', '.join(names)})")
    numeric = [
        n
        for n in names
        if n != "fit" and all(math.isfinite(number(r.get(n))) or not r.get(n) for r in rows)
    ]
    fits: dict[str, dict[str, list[float]]] = {}
    for row in rows:
        series = fits.setdefault(row.get("fit", ""), {n: [] for n in numeric})
        for n in numeric:
            series[n].append(number(row.get(n)))
    for series in fits.values():
        if "iteration" not in series:
            series["iteration"] = [float(i) for i in range(len(next(iter(series.values()), [])))]
    return fits


def load_results(root: str | Path) -> CampaignResults:
    """Read whatever parts of the results folder ``root`` exist.

    Only regular files inside ``root`` are read: a link or a run name pointing out of it is a
    warning. A stage folder whose run did not finish (``torsion.fileio`` journal) is reported.
    """
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(
            f"{root}: no such results folder; expected the folder written by 'torsion ingest "
            f"--out', 'torsion track --json', 'torsion calibrate --out' (see docs/results.md)"
        )
    _ROOT.append(root.resolve())
    try:
        return _load(root)
    finally:
        _ROOT.pop()


def incomplete_stages(root: Path) -> list[str]:
    """Messages for each stage folder of ``root`` whose last run did not finish."""
    from torsion.fileio import incomplete_stage

    found = []
    for folder in (root, *sorted(p for p in root.iterdir() if p.is_dir() and not p.is_symlink())):
        stage = incomplete_stage(folder)
        if stage:
            found.append(
                f"{folder}: INCOMPLETE — the '{stage}' run writing this folder did not finish "
                "(interrupted or failed); its files may mix two runs: re-run it"
            )
    return found


def _load(root: Path) -> CampaignResults:
    out = CampaignResults(root=root)
    w = out.warnings
    out.incomplete = incomplete_stages(root)
    w += out.incomplete
    out.summary = read_json(root / "ingest" / "summary.json", w)

    cases: dict[str, Case] = {}
    ingested = IngestFolder(root / "ingest")
    rows = ingested.read_runs(w) if _inside(ingested.runs_csv, w) else []
    for row in rows:
        name = row.run
        if not name:
            w.append(f"{ingested.runs_csv}: a row without a run name was skipped")
            continue
        if not safe_run_name(name):
            w.append(
                f"{ingested.runs_csv}: run name {name!r} is not a file name (folder "
                "separators, '..' or control characters); skipped"
            )
            continue
        cases[name] = Case(
            run=name, gear=row.gear, load=row.load, throttle=row.throttle, row=dict(row.text)
        )
    # Runs tracked or simulated but not in runs.csv are cases too (gear / load unknown).
    for folder in ("tracking", "simulation"):
        for path in sorted((root / folder).glob("*.json")):
            if path.name in STAGE_RECORDS:
                continue
            if safe_run_name(path.stem) and _inside(path, w):
                cases.setdefault(path.stem, Case(run=path.stem))
    for folder in ("ingest/runs", "simulation"):
        for path in sorted((root / folder).glob("*.csv")):
            if safe_run_name(path.stem) and _inside(path, w):
                cases.setdefault(path.stem, Case(run=path.stem))
    for case in cases.values():
        measured_csv = root / "ingest" / "runs" / f"{case.run}.csv"
        simulated_csv = root / "simulation" / f"{case.run}.csv"
        case.measured_csv = measured_csv if _inside(measured_csv, []) else None
        case.simulated_csv = simulated_csv if _inside(simulated_csv, []) else None
        measured_json = root / "tracking" / f"{case.run}.json"
        simulated_json = root / "simulation" / f"{case.run}.json"
        case.measured = _valid_tracking(read_json(measured_json, w), measured_json, w)
        case.simulated = _valid_tracking(read_json(simulated_json, w), simulated_json, w)
        case.measured_json = measured_json if case.measured is not None else None
        case.simulated_json = simulated_json if case.simulated is not None else None
    out.cases = sorted(cases.values(), key=lambda c: c.sort_key)

    calib = root / "calibration"
    out.calibration = read_json(calib / "calibration.json", w)
    out.calibration_cases = read_csv_rows(calib / "cases.csv", w)
    out.convergence = read_convergence(calib / "convergence.csv", w)
    if _inside(calib / "parameters.toml", w):
        out.calibrated_parameters = calib / "parameters.toml"
    if _inside(root / "parameters" / "preset.toml", w):
        out.initial_parameters = root / "parameters" / "preset.toml"
    return out


def campaign_facts(summary: dict[str, Any] | None) -> dict[str, Any]:
    """The manifest's ``[campaign]`` table as ingest recorded it (``summary.json``), whichever
    form it has: a table, or a bare name."""
    campaign = (summary or {}).get("campaign")
    if isinstance(campaign, dict):
        return dict(campaign)
    if isinstance(campaign, str) and campaign.strip():
        return {"name": campaign.strip()}
    return {}


def campaign_name(results: CampaignResults) -> str | None:
    """The campaign's name: the manifest's ``[campaign] name`` (via the ingest summary), else the
    manifest file's name; ``None`` when the folder records neither."""
    name = campaign_facts(results.summary).get("name")
    if isinstance(name, str) and name.strip():
        return name.strip()
    manifest = (results.summary or {}).get("manifest")
    if isinstance(manifest, str) and manifest.strip():
        return Path(manifest).stem
    return None


def no_case_reason(results: CampaignResults) -> str:
    """Why a results folder holds no case (for the error of a report with none)."""
    root = results.root
    runs_csv = root / "ingest" / "runs.csv"
    if results.summary is not None and runs_csv.is_file():
        files = len(results.summary.get("files") or [])
        failed = len(results.summary.get("failures") or [])
        why = (
            f"ingest found no run in its {files} file(s)"
            + (f" ({failed} could not be read)" if failed else "")
            + f": {root / 'ingest' / 'summary.json'} lists the warnings (a run is a held pedal "
            "with a rising engine speed)"
        )
    else:
        looked = ["ingest/runs.csv", "ingest/runs/*.csv", "tracking/*.json", "simulation/*.csv"]
        why = (
            f"none of {', '.join(looked)} is there; write them with 'torsion run CAMPAIGN.toml "
            f"--out {root}' or 'torsion ingest … --out {root / 'ingest'}' (docs/results.md)"
        )
    skipped = [w for w in results.warnings if "skipped" in w or "not read" in w]
    if skipped:
        why += f"; {len(skipped)} entries were skipped, first: {skipped[0]}"
    return f"{root}: no case to report: {why}"


def resonance(tracking: dict[str, Any] | None, place: str, order: str = "3") -> dict[str, float]:
    """``critical_rpm``, ``frequency_hz``, ``peak_amplitude_rpm`` of one place and order (NaN if
    absent) from a tracking JSON."""
    entry = (((tracking or {}).get("channels") or {}).get(place) or {}).get("orders") or {}
    entry = entry.get(order) or {}
    return {
        "critical_rpm": number(entry.get("critical_rpm")),
        "frequency_hz": number(entry.get("frequency_hz")),
        "peak_amplitude_rpm": number(entry.get("peak_amplitude_rpm")),
    }


def order_cut(
    tracking: dict[str, Any] | None, place: str, order: str = "3"
) -> tuple[list[float], list[float]] | None:
    """The order cut (rpm, amplitude rpm) of one place from a tracking JSON, or ``None``."""
    entry = (((tracking or {}).get("channels") or {}).get(place) or {}).get("orders") or {}
    cut = (entry.get(order) or {}).get("cut") or {}
    rpm, amp = cut.get("rpm"), cut.get("amplitude_rpm")
    if not isinstance(rpm, list) or not isinstance(amp, list) or len(rpm) != len(amp):
        return None
    return [number(v) for v in rpm], [number(v) for v in amp]


def places_of(*trackings: dict[str, Any] | None) -> list[str]:
    """Channels of the tracking JSONs, the study's places first, in the study's order."""
    names: list[str] = []
    for tracking in trackings:
        for name in (tracking or {}).get("channels") or {}:
            if name not in names:
                names.append(str(name))
    return [p for p in PLACES if p in names] + [n for n in names if n not in PLACES]


def deviation_pct(simulated: float, measured: float) -> float:
    """(simulated − measured) / measured in %, as the study states its validation (+6.25 %)."""
    if not (math.isfinite(simulated) and math.isfinite(measured)) or measured == 0:
        return math.nan
    return 100.0 * (simulated - measured) / measured
