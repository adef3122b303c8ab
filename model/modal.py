"""Modal analysis of a linear model: frequencies, shapes, strain energy, damping, FRF, Campbell.

- Each mode once, in every inertia's own-shaft coordinate, normalized to a largest component of
  +1 (mass-normalized shapes are kept for the FRF).
- Strain-energy fraction of every spring in every mode, E_jr = ½ k_j (b_j·φ_r)² / Σ_j (the
  study's Figure 17, section "Modal energy analysis").
- Modal damping by the modal strain energy method, ζ_r = ½ Σ_j E_jr η_j(ω_r) (Johnson & Kienholz,
  AIAA J. 20 (1982) 1284): exact for proportional viscous damping, and the way the damper's
  hysteresis and the tyres' relaxation damping enter.
- Modes are identified by physics, not by index: the rigid modes have zero frequency, the clutch
  mode stores the largest share of its strain energy in the clutch damper, the shuffle mode is the
  lowest non-rigid mode; the others are named after the group of their dominant spring.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np

from .linear import LinearModel

RIGID_TOLERANCE = 1e-10  # ω² below this fraction of the largest ω² is a rigid-body mode


@dataclass
class ModalResult:
    model: LinearModel
    frequencies_hz: np.ndarray  # (n_modes,)
    shapes: np.ndarray  # (n_inertias, n_modes), own-shaft coordinates, max component +1
    mass_normalized: np.ndarray  # (n_coordinates, n_modes), φᵀ M φ = I
    energy: np.ndarray  # (n_springs, n_modes), fractions summing to 1 per non-rigid mode
    damping_ratios: np.ndarray  # (n_modes,)
    kinds: list[str]
    rigid: np.ndarray  # bool (n_modes,)

    @property
    def inertia_names(self) -> list[str]:
        return self.model.inertia_names

    @property
    def spring_names(self) -> list[str]:
        return self.model.spring_names

    def index_of(self, kind: str) -> int | None:
        """0-based index of the first mode of ``kind`` (``shuffle``, ``clutch`` …)."""
        return next((i for i, k in enumerate(self.kinds) if k == kind), None)

    def frequency_of(self, kind: str) -> float:
        i = self.index_of(kind)
        return float(self.frequencies_hz[i]) if i is not None else math.nan

    def energy_of(self, mode: int) -> dict[str, float]:
        return {name: float(self.energy[j, mode]) for j, name in enumerate(self.spring_names)}

    def shape_of(self, mode: int) -> dict[str, float]:
        return {name: float(self.shapes[i, mode]) for i, name in enumerate(self.inertia_names)}

    def damper_share(self, mode: int) -> float:
        """Share of the mode's strain energy stored in the clutch damper(s)."""
        rows = [j for j, s in enumerate(self.model.springs) if s.type == "damper"]
        return float(self.energy[rows, mode].sum()) if rows else math.nan

    def dominant_spring(self, mode: int) -> tuple[str, float]:
        if self.rigid[mode]:
            return "", 0.0
        j = int(np.argmax(self.energy[:, mode]))
        return self.spring_names[j], float(self.energy[j, mode])

    def to_dict(self) -> dict[str, Any]:
        net = self.model.network
        op = self.model.operating_point
        modes = []
        for r in range(len(self.frequencies_hz)):
            dominant, share = self.dominant_spring(r)
            modes.append(
                {
                    "index": r + 1,
                    "frequency_hz": float(self.frequencies_hz[r]),
                    "kind": self.kinds[r],
                    "damping_ratio": float(self.damping_ratios[r]),
                    "dominant_spring": dominant,
                    "dominant_share": share,
                    "energy": self.energy_of(r) if not self.rigid[r] else {},
                    "shape": self.shape_of(r),
                }
            )
        return {
            "network": net.name,
            "gear": net.gear,
            # 12 digits: the rpm the user gave back as given (1000, not 999.9999999999999 from
            # its round trip through rad/s)
            "engine_speed_rpm": float(f"{op.engine_speed * 60.0 / (2.0 * math.pi):.12g}"),
            "torque_nm": op.torque,
            "vehicle_speed_kmh": self.model.vehicle_speed * 3.6,
            "states": dict(self.model.states),
            "modes": modes,
        }


class _SpringArrays:
    """The springs of a linear model as arrays, built once per model (a sweep of one model over
    speeds or a repeated solve does not rebuild them)."""

    def __init__(self, model: LinearModel):
        springs = model.springs
        self.coupling_full = model.coupling_matrix() @ model.transform  # springs x coordinates
        self.stiffness = np.array([s.stiffness for s in springs], dtype=float)
        self.eta = np.array([s.loss_factor for s in springs], dtype=float)
        self.c_over_k = np.array([s.damping for s in springs], dtype=float) / self.stiffness
        series = np.array([s.series_damping for s in springs], dtype=float)
        self.maxwell = np.isfinite(series)
        with np.errstate(divide="ignore"):
            self.k_over_cs = np.where(self.maxwell, self.stiffness / series, 0.0)
        self.damper_rows = np.array([j for j, s in enumerate(springs) if s.type == "damper"], int)
        self.groups = [s.group for s in springs]
        self.is_damper = [s.type == "damper" for s in springs]
        mass = np.diag(model.mass)
        if np.any(np.abs(model.mass - np.diag(mass)) > 0):
            raise ValueError("the reduced mass matrix is not diagonal")
        self.scale = 1.0 / np.sqrt(mass)
        self.scale2 = self.scale[:, None] * self.scale[None, :]
        self.columns = np.arange(len(mass))

    @classmethod
    def of(cls, model: LinearModel) -> _SpringArrays:
        cached = model.__dict__.get("_spring_arrays")
        if cached is None:
            cached = model.__dict__["_spring_arrays"] = cls(model)
        return cached


def modal_analysis(model: LinearModel) -> ModalResult:
    """Undamped modes of ``model`` with energy fractions, kinds and modal damping."""
    arrays = _SpringArrays.of(model)
    scale = arrays.scale
    omega2, vectors = np.linalg.eigh(model.stiffness * arrays.scale2)
    rigid = omega2 < RIGID_TOLERANCE * max(omega2.max(), 1e-300)
    omega2[rigid] = 0.0
    mass_normalized = vectors * scale[:, None]
    full = model.transform @ mass_normalized
    # normalize each shape to a largest component of +1
    peak = full[np.argmax(np.abs(full), axis=0), arrays.columns]
    shapes = full / peak
    deformation = arrays.coupling_full @ mass_normalized
    strain = 0.5 * arrays.stiffness[:, None] * deformation * deformation
    total = strain.sum(axis=0)
    total[total <= 0] = 1.0
    energy = strain / total
    energy[:, rigid] = 0.0
    omega = np.sqrt(omega2)
    # the loss factor of every spring at every mode's frequency (vectorised loss_factor_at; the
    # rigid modes' columns do not matter: their energy is zero)
    safe = np.where(rigid, 1.0, omega)
    eta = (
        arrays.eta[:, None]
        + arrays.c_over_k[:, None] * safe[None, :]
        + arrays.k_over_cs[:, None] / safe[None, :]
    )
    damping = 0.5 * (energy * eta).sum(axis=0)
    kinds = _classify(arrays, energy, rigid)
    return ModalResult(
        model=model,
        frequencies_hz=omega / (2.0 * math.pi),
        shapes=shapes,
        mass_normalized=mass_normalized,
        energy=energy,
        damping_ratios=damping,
        kinds=kinds,
        rigid=rigid,
    )


def loss_factors(springs, omega: np.ndarray) -> np.ndarray:
    """Total loss factor of every spring at every ω, (n_springs, n_omega): the vectorised
    :meth:`~torsion.model.linear.Spring.loss_factor_at` (hysteretic η, viscous c ω/k and the
    Maxwell part k/(ω c_s); only η at ω = 0)."""
    omega = np.asarray(omega, dtype=float)
    eta = np.array([s.loss_factor for s in springs], dtype=float)[:, None]
    k = np.array([s.stiffness for s in springs], dtype=float)[:, None]
    c = np.array([s.damping for s in springs], dtype=float)[:, None]
    cs = np.array([s.series_damping for s in springs], dtype=float)[:, None]
    moving = omega[None, :] > 0
    safe = np.where(moving, omega[None, :], 1.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        viscous = c * safe / k
        maxwell = np.where(np.isinf(cs), 0.0, k / (safe * cs))
    return eta + np.where(moving, viscous + maxwell, 0.0)


def _classify(arrays: _SpringArrays, energy: np.ndarray, rigid: np.ndarray) -> list[str]:
    n_modes = energy.shape[1]
    kinds = ["rigid" if rigid[r] else "" for r in range(n_modes)]
    flexible = [r for r in range(n_modes) if not rigid[r]]
    if not flexible:
        return kinds
    if len(arrays.damper_rows):
        share = energy[arrays.damper_rows].sum(axis=0)
        clutch = max(flexible, key=lambda r: share[r])
        kinds[clutch] = "clutch"
    shuffle = min(flexible)  # eigh sorts ascending
    if kinds[shuffle] == "":
        kinds[shuffle] = "shuffle"
    # the others after the group of their dominant spring; the names the identification gives
    # (one clutch, one shuffle mode) are not handed out twice: another damper-dominated mode is
    # a "damper" mode, never a second "clutch" mode
    dominant = np.argmax(energy, axis=0)
    for r in flexible:
        if kinds[r] == "":
            j = int(dominant[r])
            group = arrays.groups[j]
            if group in ("clutch", "shuffle", "rigid"):
                group = "damper" if arrays.is_damper[j] else f"{group}_other"
            kinds[r] = group
    return kinds


def receptance(
    model: LinearModel,
    frequencies_hz: np.ndarray,
    inputs: dict[str, complex],
    outputs: list[str] | None = None,
) -> np.ndarray:
    """Angle response [rad] per N m of the torques ``inputs`` (place or inertia -> amplitude).

    Solved directly from the dynamic stiffness Z(ω) = −ω²M + Σ_j k_j*(ω) b_j b_jᵀ (viscous,
    hysteretic and tyre Maxwell damping included). Returns (n_freq, n_outputs) complex, in the
    outputs' own-shaft coordinates (all inertias when ``outputs`` is None).
    """
    net = model.network
    f_full = np.zeros(len(net.inertias), dtype=complex)
    for name, amplitude in inputs.items():
        f_full[net.index(name)] += amplitude
    f = model.transform.T @ f_full
    rows = [net.index(o) for o in outputs] if outputs else list(range(len(net.inertias)))
    out = np.empty((len(frequencies_hz), len(rows)), dtype=complex)
    for n, fr in enumerate(np.asarray(frequencies_hz, dtype=float)):
        omega = 2.0 * math.pi * fr
        q = np.linalg.solve(model.dynamic_stiffness(omega), f)
        out[n] = (model.transform @ q)[rows]
    return out
