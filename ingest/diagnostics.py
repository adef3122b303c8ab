"""What a pulse channel's speed can be trusted for: its spans, counts and trust figure.

:func:`ingest.speed.edges_to_speed` marks every span of a channel where the pulses were not
what the wheel should give, and ingest saves these with its output (``summary.json`` per file,
``runs/<run>.sensors.json`` per run: see ``docs/formats.md``). The kinds of span:

==================  ==========================================================================
``gap_not_found``   a missing-tooth wheel's revolution whose gap was not found: its teeth are
                    not numbered, its speed is left out (NaN)
``signal_lost``     more than ``max_fill`` pulses in a row missing: no speed there (NaN)
``dropout``         one to ``max_fill`` missing pulses bridged (speed kept)
``extra_pulse``     a noise pulse removed (speed kept)
``retimed``         a pulse distorted in time, placed by the tooth pitch (speed kept)
``irregular``       an interval more than the tolerance off its neighbours, left as measured
==================  ==========================================================================

The **trust** of a channel (or of a run's stretch of it) is the share of its revolutions whose
speed stands as measured: for a missing-tooth wheel the share whose gap was found, times the
share of the time with signal; for a plain wheel the share of the time with signal. A calibration
target from a channel of low trust (below :data:`WEAK_TRUST`) is suspect.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from .speed_kernels import kernel, numba_loaded

WEAK_TRUST = 0.95  # below this share of good revolutions a channel's targets are suspect
KINDS = ("gap_not_found", "signal_lost", "dropout", "extra_pulse", "retimed", "irregular")
NO_SPEED = ("gap_not_found", "signal_lost")  # kinds whose span has no speed (NaN)


@dataclass(frozen=True)
class Span:
    """A stretch ``start_s`` … ``end_s`` [s] of one ``kind`` (see the module doc)."""

    kind: str
    start_s: float
    end_s: float


@dataclass
class ChannelDiagnostics:
    """A pulse channel's diagnostics over ``start_s`` … ``end_s`` [s] (module doc).

    ``gaps_expected`` / ``gaps_found`` count a missing-tooth wheel's revolutions (None for a
    plain wheel); ``timing_snr_db`` is 20 log10 of the mean tooth interval over the RMS edge
    timing noise (estimated from the third difference of the edge times after the tooth-spacing
    compensation, whose variance is 20 times the noise's), None with too few edges.
    ``gap_times_s`` (not saved) holds the time of each found gap, for :meth:`within`.
    """

    channel: str
    wheel: str
    start_s: float
    end_s: float
    revolutions: float
    gaps_expected: int | None = None
    gaps_found: int | None = None
    timing_snr_db: float | None = None
    spans: list[Span] = field(default_factory=list)
    gap_times_s: np.ndarray | None = field(default=None, repr=False)

    def count(self, kind: str) -> int:
        return sum(1 for s in self.spans if s.kind == kind)

    @property
    def gap_found_fraction(self) -> float | None:
        if not self.gaps_expected:
            return None
        return self.gaps_found / self.gaps_expected

    @property
    def lost_s(self) -> float:
        """Time without speed (NaN) [s]: signal losses and revolutions without their gap."""
        return sum(s.end_s - s.start_s for s in self.spans if s.kind in NO_SPEED)

    @property
    def trust(self) -> float:
        """Share of the revolutions whose speed stands as measured (module doc), 0 … 1."""
        duration = self.end_s - self.start_s
        signal = 1.0 - min(1.0, self.lost_s / duration) if duration > 0 else 0.0
        found = self.gap_found_fraction
        return signal if found is None else signal * found

    def sentence(self) -> str:
        """The trust in words, e.g. ``gearbox_input: the 36-1 wheel's gap was found on 68 % of
        220 revolutions``."""
        parts = []
        if self.gaps_expected:
            parts.append(
                f"the {self.wheel} wheel's gap was found on {self.gap_found_fraction:.1%} of "
                f"{self.gaps_expected} revolutions"
            )
        lost = self.lost_s
        if lost > 0:
            parts.append(f"{lost:.3f} s without speed")
        for kind in ("dropout", "extra_pulse", "irregular"):
            if self.count(kind):
                parts.append(f"{self.count(kind)} {kind.replace('_', ' ')} spans")
        if not parts:
            parts.append(f"every pulse of the {self.wheel} wheel as expected")
        return f"{self.channel}: " + "; ".join(parts) + f" (trust {self.trust:.1%})"

    def within(self, start_s: float, end_s: float) -> ChannelDiagnostics:
        """The diagnostics of the stretch ``start_s`` … ``end_s`` (a run), spans clipped; the
        parts of it before the channel's first edge or after its last are ``signal_lost``
        spans (the run's speed is NaN there)."""
        spans = [
            Span(s.kind, max(s.start_s, start_s), min(s.end_s, end_s))
            for s in self.spans
            if s.end_s >= start_s and s.start_s <= end_s
        ]
        if start_s < self.start_s:
            spans.insert(0, Span("signal_lost", start_s, min(self.start_s, end_s)))
        if end_s > self.end_s:
            spans.append(Span("signal_lost", max(self.end_s, start_s), end_s))
        inside = max(0.0, min(end_s, self.end_s) - max(start_s, self.start_s))
        share = inside / (self.end_s - self.start_s) if self.end_s > self.start_s else 0.0
        expected = found = None
        if self.gaps_expected:
            marks = self.gap_times_s if self.gap_times_s is not None else np.empty(0)
            found = int(np.count_nonzero((marks >= start_s) & (marks <= end_s)))
            expected = found + sum(1 for s in spans if s.kind == "gap_not_found")
        return ChannelDiagnostics(
            channel=self.channel,
            wheel=self.wheel,
            start_s=start_s,
            end_s=end_s,
            revolutions=self.revolutions * max(share, 0.0),
            gaps_expected=expected,
            gaps_found=found,
            timing_snr_db=self.timing_snr_db,
            spans=spans,
            gap_times_s=None,
        )

    def to_dict(self) -> dict[str, Any]:
        """The saved form (``summary.json``, ``runs/<run>.sensors.json``): every field but
        ``gap_times_s``, with the derived ``trust``, ``gap_found_fraction``, ``lost_s`` and
        ``counts`` (spans per kind) and the ``sentence``."""
        out = asdict(self)
        out.pop("gap_times_s")
        out["spans"] = [asdict(s) for s in self.spans]
        out["counts"] = {kind: self.count(kind) for kind in KINDS}
        out["gap_found_fraction"] = self.gap_found_fraction
        out["lost_s"] = self.lost_s
        out["trust"] = self.trust
        out["sentence"] = self.sentence()
        return out

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ChannelDiagnostics:
        """Read back what :meth:`to_dict` wrote (the derived keys are recomputed)."""
        return cls(
            channel=str(data["channel"]),
            wheel=str(data["wheel"]),
            start_s=float(data["start_s"]),
            end_s=float(data["end_s"]),
            revolutions=float(data["revolutions"]),
            gaps_expected=data.get("gaps_expected"),
            gaps_found=data.get("gaps_found"),
            timing_snr_db=data.get("timing_snr_db"),
            spans=[
                Span(str(s["kind"]), float(s["start_s"]), float(s["end_s"])) for s in data["spans"]
            ],
        )


def timing_snr_db(times: np.ndarray, teeth: int, spacing: np.ndarray | None) -> float | None:
    """20 log10(mean interval / RMS edge-timing noise) of edges ``times`` (see
    :class:`ChannelDiagnostics`); the noise is the robust spread of the third difference of the
    pitch-normalised edge times over sqrt(20)."""
    if len(times) < 16:
        return None
    times = np.asarray(times)
    if numba_loaded() and times.dtype == np.float64 and times.ndim == 1:
        # the same numbers in one compiled pass (ingest.speed_kernels.snr_spread)
        intervals = np.empty(len(times) - 1)
        use = spacing is not None
        pitch = np.ascontiguousarray(spacing, dtype=np.float64) if use else np.ones(1)
        spread = kernel("snr_spread")(
            times, pitch, int(teeth), use, intervals, np.empty(len(times) - 3)
        )
        noise = 1.4826 * float(spread) / np.sqrt(20.0)
    else:
        intervals = np.diff(times)
        if spacing is not None:
            intervals = intervals / spacing[np.arange(len(intervals)) % teeth]
        third = np.diff(intervals, 2)
        noise = 1.4826 * float(np.median(np.abs(third - np.median(third)))) / np.sqrt(20.0)
    mean = float(np.mean(intervals))
    if not noise > 0:
        return None
    return float(20.0 * np.log10(mean / noise))


SIDECAR_FORMAT = "torsion run sensors 2"


def run_sensors(run, teeth: dict[str, int], diagnostics: dict, places: dict) -> dict[str, Any]:
    """The content of ``runs/<run>.sensors.json`` (docs/formats.md): the teeth of the run's pulse
    channels, each one's diagnostics over the run (:meth:`ChannelDiagnostics.within`), its trust,
    and the places measured twice (channel chosen, alternates, rule: :mod:`ingest.places`)."""
    end_s = float(run.metadata.get("end_s", run.time_s[-1] if len(run.time_s) else run.start_s))
    own = {
        name: diagnostics[name].within(run.start_s, end_s)
        for name in run.speeds_rpm
        if name in diagnostics
    }
    return {
        "format": SIDECAR_FORMAT,
        "teeth": teeth,
        "trust": {name: d.trust for name, d in own.items()},
        "diagnostics": {name: d.to_dict() for name, d in own.items()},
        "places": {p: c.to_dict() for p, c in places.items() if c.alternates},
    }


@dataclass
class RunSensors:
    """A run's sensors sidecar read back (``runs/<run>.sensors.json``)."""

    teeth: dict[str, int]
    diagnostics: dict[str, ChannelDiagnostics]
    places: dict[str, dict[str, Any]]

    @classmethod
    def load(cls, path) -> RunSensors:
        """Read a sidecar; one written before the diagnostics (teeth only) reads as no
        diagnostics. Errors name the file."""
        import json
        from pathlib import Path

        from .errors import IngestError

        path = Path(path)
        try:
            data = json.loads(path.read_text(encoding="utf-8"))
            return cls(
                teeth={str(k): int(v) for k, v in data.get("teeth", {}).items()},
                diagnostics={
                    str(k): ChannelDiagnostics.from_dict(v)
                    for k, v in data.get("diagnostics", {}).items()
                },
                places=dict(data.get("places", {})),
            )
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
            raise IngestError(f"{path}: not a run sensors file ({exc})") from None

    def weak(self, threshold: float = WEAK_TRUST) -> dict[str, str]:
        """Channels whose trust is below ``threshold``: channel -> the sentence saying why."""
        return {n: d.sentence() for n, d in self.diagnostics.items() if d.trust < threshold}
