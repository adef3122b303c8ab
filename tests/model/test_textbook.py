"""The generic network solver against closed forms and published torsional systems."""

from __future__ import annotations

import math

import numpy as np
import pytest

from tests.model.helpers import EMPTY, modes, network, shaft

TWO_PI = 2.0 * math.pi


def flexible_hz(result) -> np.ndarray:
    return result.frequencies_hz[~result.rigid]


def test_two_inertias_closed_form():
    # ω² = k (J1 + J2) / (J1 J2)
    j1, j2, k = 211.4, 8.3, 9.775e6
    result = modes(network({"A": j1, "B": j2}, [shaft("A", "B", k)]))
    expected = math.sqrt(k * (j1 + j2) / (j1 * j2)) / TWO_PI
    assert result.rigid.sum() == 1
    assert flexible_hz(result) == pytest.approx([expected], rel=1e-9)
    # the same published case in openTorsion's tests: 176.1 Hz
    assert flexible_hz(result)[0] == pytest.approx(176.1, abs=0.05)


def test_three_inertia_chain_closed_form():
    # free-free chain J1-k1-J2-k2-J3: ω⁴ − ω²(k1/J1 + k1/J2 + k2/J2 + k2/J3)
    #   + k1 k2 (J1 + J2 + J3)/(J1 J2 J3) = 0
    j1, j2, j3, k1, k2 = 2.0, 0.5, 3.0, 1.0e5, 4.0e4
    b = k1 / j1 + k1 / j2 + k2 / j2 + k2 / j3
    c = k1 * k2 * (j1 + j2 + j3) / (j1 * j2 * j3)
    roots = np.sqrt([(b - math.sqrt(b * b - 4 * c)) / 2, (b + math.sqrt(b * b - 4 * c)) / 2])
    result = modes(network({"A": j1, "B": j2, "C": j3}, [shaft("A", "B", k1), shaft("B", "C", k2)]))
    assert flexible_hz(result) == pytest.approx(roots / TWO_PI, rel=1e-9)


def test_uniform_free_free_chain_closed_form():
    # N equal inertias and springs: ω_r = 2 sqrt(k/J) sin(r π / (2N)), r = 0 … N−1
    n, j, k = 12, 0.3, 2.5e5
    names = [f"J{i}" for i in range(n)]
    elements = [shaft(names[i], names[i + 1], k) for i in range(n - 1)]
    result = modes(network(dict.fromkeys(names, j), elements))
    expected = [2 * math.sqrt(k / j) * math.sin(r * math.pi / (2 * n)) / TWO_PI for r in range(n)]
    assert result.frequencies_hz == pytest.approx(expected, rel=1e-9, abs=1e-9)


def test_ground_spring_single_inertia():
    result = modes(
        network(
            {"A": 0.5, "B": 0.25},
            [
                {"type": "ground_spring", "name": "g", "at": "A", "stiffness": "2e4 Nm/rad"},
                {"type": "rigid_gear", "name": "r", "from": "A", "to": "B", "ratio": 2.0},
            ],
        )
    )
    # B turns at half speed: J_eq = 0.5 + 0.25/4 at A
    assert result.rigid.sum() == 0
    assert result.frequencies_hz == pytest.approx([math.sqrt(2e4 / 0.5625) / TWO_PI], rel=1e-12)


def test_friswell_example_9_7_1_chain():
    # Friswell, Penny, Garvey, Lees, "Dynamics of Rotating Machines", CUP 2010, Example 9.7.1
    # (also openTorsion's test): 0, 81.21, 141.21, 378.95, 536.36 Hz.
    inertias = {"1": 3.5e-3, "2": 3.5e-3, "3": 3.5e-3, "4": 0.15, "5": 0.05}
    ks = [12e3, 12e3, 14e3, 10e3]
    result = modes(network(inertias, [shaft(str(i + 1), str(i + 2), k) for i, k in enumerate(ks)]))
    assert result.frequencies_hz == pytest.approx(
        [0, 81.21, 141.21, 378.95, 536.36], rel=1e-3, abs=0.01
    )


def test_friswell_geared_branch_rigid_mesh():
    # Friswell et al. 2010, geared system with a 1:1 rigid gear pair and two branches (motor
    # 400e-6, gears 25e-6, two rotors 700e-6; k_m = 10 kN m/rad, k_R = 5 kN m/rad):
    # 0, 425.4, 634.1, 3247.2 Hz (the values openTorsion tests against).
    net = network(
        {"motor": 400e-6, "g1": 25e-6, "g2": 25e-6, "r1": 700e-6, "r2": 700e-6},
        [
            shaft("motor", "g1", 1e4),
            {
                "type": "rigid_gear",
                "name": "pair",
                "from": "g1",
                "to": "g2",
                "base_radius_from": "1 m",
                "base_radius_to": "1 m",
            },
            shaft("g2", "r1", 5e3),
            shaft("g1", "r2", 5e3),
        ],
    )
    result = modes(net)
    assert result.frequencies_hz == pytest.approx([0, 425.4, 634.1, 3247.2], rel=1e-3, abs=0.05)


def _friswell_963(mesh: str = "rigid", mesh_stiffness: float = 0.0):
    # Friswell et al. 2010, Example 9.6.3: a 3200 kg m² machine drives, through a shaft
    # (2.5 m, Ø0.2 m, G = 68 GPa) a gear (200 kg m², R 0.5 m) meshing with a second 0.5 m gear
    # and a 0.8 m gear (800 kg m²); the second drives another 0.8 m gear; each 0.8 m gear drives
    # a 450 kg m² load through a 3.5 m, Ø0.25 m shaft. Published: 0, 10.304, 20.479, 24.423 Hz.
    g = 68e9
    k1 = g * math.pi * 0.2**4 / 32 / 2.5
    k2 = g * math.pi * 0.25**4 / 32 / 3.5

    def pair(name, a, b, ra, rb):
        if mesh == "rigid":
            return {
                "type": "rigid_gear",
                "name": name,
                "from": a,
                "to": b,
                "base_radius_from": f"{ra} m",
                "base_radius_to": f"{rb} m",
            }
        return {
            "type": "mesh",
            "name": name,
            "from": a,
            "to": b,
            "stiffness": f"{mesh_stiffness} N/m",
            "base_radius_from": f"{ra} m",
            "base_radius_to": f"{rb} m",
        }

    return network(
        {"machine": 3200, "g1": 200, "g2": 200, "g3": 800, "g4": 800, "load1": 450, "load2": 450},
        [
            shaft("machine", "g1", k1),
            pair("m12", "g1", "g2", 0.5, 0.5),
            pair("m13", "g1", "g3", 0.5, 0.8),
            pair("m24", "g2", "g4", 0.5, 0.8),
            shaft("g3", "load1", k2),
            shaft("g4", "load2", k2),
        ],
    )


def test_friswell_example_9_6_3_branched_gear_train():
    result = modes(_friswell_963())
    assert result.frequencies_hz == pytest.approx([0, 10.304, 20.479, 24.423], rel=1e-3, abs=1e-3)


def test_compliant_meshes_converge_to_rigid_gears():
    # Second method: very stiff compliant meshes reproduce the rigid-gear constraint solution.
    rigid = modes(_friswell_963()).frequencies_hz
    stiff = modes(_friswell_963("mesh", 1e13)).frequencies_hz
    assert stiff[: len(rigid)] == pytest.approx(rigid, rel=1e-5, abs=1e-6)


def test_compliant_mesh_two_gears_closed_form():
    # J1 -mesh k [N/m], radii r1, r2- J2: ω² = k (r1²/J1 + r2²/J2)
    j1, j2, r1, r2, k = 0.2, 0.6, 0.0382, 0.1146, 6.73e8
    net = network(
        {"A": j1, "B": j2},
        [
            {
                "type": "mesh",
                "name": "kg",
                "from": "A",
                "to": "B",
                "stiffness": f"{k} N/m",
                "base_radius_from": f"{r1} m",
                "base_radius_to": f"{r2} m",
            }
        ],
    )
    result = modes(net)
    expected = math.sqrt(k * (r1**2 / j1 + r2**2 / j2)) / TWO_PI
    assert flexible_hz(result) == pytest.approx([expected], rel=1e-9)
    # rigid mode: B turns at r1/r2 of A's speed, so its own-shaft amplitude is r1/r2 of A's
    rigid = result.shapes[:, 0]
    assert rigid[1] / rigid[0] == pytest.approx(r1 / r2, rel=1e-9)


def test_energy_fractions_sum_to_one_and_rayleigh_quotient():
    result = modes(_friswell_963("mesh", 5e9))
    flexible = ~result.rigid
    assert result.energy[:, flexible].sum(axis=0) == pytest.approx(
        np.ones(flexible.sum()), abs=1e-12
    )
    # Rayleigh: φᵀKφ / φᵀMφ = ω² for every mode (an independent check of the shapes)
    model = result.model
    for r in np.nonzero(flexible)[0]:
        q = result.mass_normalized[:, r]
        assert q @ model.stiffness @ q == pytest.approx(
            (2 * math.pi * result.frequencies_hz[r]) ** 2, rel=1e-9
        )


def test_each_mode_once():
    result = modes(_friswell_963("mesh", 5e9))
    assert len(result.frequencies_hz) == len(result.model.coordinate_names)
    assert np.all(np.diff(result.frequencies_hz) > 0)


def test_modal_damping_matches_state_space_eigenvalues():
    # Stiffness-proportional damping c_j = β k_j on every shaft: ζ_r = β ω_r / 2 exactly, and the
    # complex eigenvalues of the first-order system give the same (second method).
    beta = 2e-4
    ks = [12e3, 12e3, 14e3, 10e3]
    inertias = {"1": 3.5e-3, "2": 3.5e-3, "3": 3.5e-3, "4": 0.15, "5": 0.05}
    elements = [
        shaft(str(i + 1), str(i + 2), k, damping=f"{beta * k} Nm s/rad") for i, k in enumerate(ks)
    ]
    result = modes(network(inertias, elements))
    m, c, k = result.model.mass, result.model.damping, result.model.stiffness
    n = len(m)
    a = np.block([[np.zeros((n, n)), np.eye(n)], [-np.linalg.solve(m, k), -np.linalg.solve(m, c)]])
    lam = np.linalg.eigvals(a)
    # the rigid-body pair sits at λ ≈ 0 with round-off imaginary parts: keep the oscillating modes
    lam = lam[(lam.imag > 1e-6) & (np.abs(lam) > 1e-3 * np.abs(lam).max())]
    lam = lam[np.argsort(np.abs(lam))]
    zeta_state_space = -lam.real / np.abs(lam)
    flexible = ~result.rigid
    assert result.damping_ratios[flexible] == pytest.approx(
        beta * 2 * math.pi * result.frequencies_hz[flexible] / 2, rel=1e-9
    )
    assert result.damping_ratios[flexible] == pytest.approx(zeta_state_space, rel=2e-3)


def test_receptance_single_dof_and_modal_superposition():
    from torsion.model.linear import OperatingPoint, linearize
    from torsion.model.modal import modal_analysis, receptance

    # grounded 1-DOF with viscous damping: X/T = 1/(k − ω²J + iωc)
    j, k, c = 0.4, 3e4, 5.0
    net = network(
        {"A": j},
        [
            {
                "type": "ground_spring",
                "name": "g",
                "at": "A",
                "stiffness": f"{k} Nm/rad",
                "damping": f"{c} Nm s/rad",
            }
        ],
    )
    model = linearize(net.resolve(EMPTY), OperatingPoint(0.0, 0.0, 0.0))
    freqs = np.array([5.0, 30.0, 43.6, 80.0])
    h = receptance(model, freqs, {"A": 1.0})[:, 0]
    w = TWO_PI * freqs
    assert h == pytest.approx(1.0 / (k - w**2 * j + 1j * w * c), rel=1e-12)

    # undamped branched gear train: direct solve = Σ φ_r φ_rᵀ / (ω_r² − ω²) (modal superposition)
    train = _friswell_963("mesh", 5e9)
    model = linearize(train.resolve(EMPTY), OperatingPoint(0.0, 0.0, 0.0))
    result = modal_analysis(model)
    f = np.array([3.0, 15.0, 22.0])
    direct = receptance(model, f, {"machine": 1.0}, ["load1", "g3"])
    phi = model.transform @ result.mass_normalized
    w2 = (TWO_PI * result.frequencies_hz) ** 2
    names = model.inertia_names
    i_in, outs = names.index("machine"), [names.index("load1"), names.index("g3")]
    for n, fr in enumerate(f):
        superposed = [np.sum(phi[o] * phi[i_in] / (w2 - (TWO_PI * fr) ** 2)) for o in outs]
        assert direct[n].real == pytest.approx(superposed, rel=1e-8)
