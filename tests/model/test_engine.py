"""Tests of the engine excitation (the model/engine/ package) against independent truths, on the
shipped preset's engine (its full-load curve and parameters).

Truths used: closed-form crank-slider geometry and numerical differentiation; the Lagrange form of
the reciprocating inertia torque; the first law integrated by an ODE solver; the work integral
(IMEP) against the torque integral; symmetry of the firing order; the full-load curve; the NumPy
reference against the compiled kernel; a CSV round trip.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from torsion.model import engine as eng
from torsion.model.params import ParameterSet

RPM = math.pi / 30.0
DEG = math.pi / 180.0
PRESET = ParameterSet.preset()
E = eng.EngineParameters.from_params(PRESET)
R, L = E.crank_radius_m, E.conrod_length_m
LAM = R / L


@pytest.fixture(scope="module")
def tables():
    return eng.build_engine_tables(E)


def cycle(samples=2880):
    return 4.0 * math.pi * np.arange(samples) / samples


# --- kinematics ------------------------------------------------------------------------------
def test_displacement_closed_form_points():
    x = eng.piston_displacement(np.array([0.0, math.pi / 2, math.pi, 3 * math.pi / 2]), R, L)
    expected = [
        0.0,
        R + L * (1 - math.sqrt(1 - LAM**2)),
        2 * R,
        R + L * (1 - math.sqrt(1 - LAM**2)),
    ]
    np.testing.assert_allclose(x, expected, atol=1e-15)
    # Law of cosines on the crank triangle: pin distance s = r cos(phi) + sqrt(l^2 - r^2 sin^2 phi)
    phi = np.linspace(-2 * math.pi, 2 * math.pi, 101)
    s = R * np.cos(phi) + np.sqrt(L**2 - (R * np.sin(phi)) ** 2)
    np.testing.assert_allclose(eng.piston_displacement(phi, R, L), L + R - s, atol=1e-15)


def test_kinematic_derivatives_match_numerical_differentiation():
    phi = np.linspace(-2 * math.pi, 2 * math.pi, 977)
    h = 1e-5
    dx_num = (eng.piston_displacement(phi + h, R, L) - eng.piston_displacement(phi - h, R, L)) / (
        2 * h
    )
    d1 = eng.piston_velocity_factor(phi, R, L)
    ddx_num = (
        eng.piston_velocity_factor(phi + h, R, L) - eng.piston_velocity_factor(phi - h, R, L)
    ) / (2 * h)
    # Central differences: truncation ~ h^2 x'''/6 ~ 1e-12 m, round-off ~ 1e-16/h ~ 1e-11 m.
    np.testing.assert_allclose(d1, dx_num, atol=1e-9)
    np.testing.assert_allclose(eng.piston_acceleration_factor(phi, R, L), ddx_num, atol=1e-9)


def test_first_order_series_of_velocity_factor():
    # x' = r (sin phi + lambda/2 sin 2 phi) + O(lambda^3 r) (Heywood eq. 2.6 expansion).
    phi = np.linspace(0, 2 * math.pi, 361)
    series = R * (np.sin(phi) + LAM / 2 * np.sin(2 * phi))
    assert np.max(np.abs(eng.piston_velocity_factor(phi, R, L) - series)) < R * LAM**3


def test_geometry_displacement_and_volumes():
    assert E.total_displacement_m3 == pytest.approx(11.05e-3, abs=0.01e-3)  # reconstruction 5
    assert E.piston_area_m2 == pytest.approx(0.011882, rel=1e-4)
    v = eng.cylinder_volume(np.array([0.0, math.pi]), E)
    assert v[0] / E.clearance_volume_m3 == pytest.approx(1.0, rel=1e-12)
    assert v[1] / v[0] == pytest.approx(E.compression_ratio, rel=1e-12)


# --- reciprocating inertia -------------------------------------------------------------------
def _section_sum(func, theta, *args):
    phi = eng.wrap_cycle_angle(theta[:, None] - eng.cylinder_phases(E))
    values = func(phi, *args)
    return values.sum(-1)


def test_inertia_third_order_and_cancellation():
    omega = 1000 * RPM
    theta = cycle(1440)
    total = _section_sum(lambda p: eng.reciprocating_inertia_torque(p, omega, 0.0, E), theta)
    spectrum = np.fft.rfft(total) * 2 / theta.size
    t3 = abs(spectrum[6])  # order 3 = 6th harmonic of the 720 deg cycle
    # Reconstruction section 5: 0.0425 omega^2 N m; first-order closed form 4.5 lambda m r^2.
    assert t3 / omega**2 == pytest.approx(0.0425, rel=0.01)
    first_order = 4.5 * LAM * E.reciprocating_mass_kg * R**2
    assert t3 / omega**2 == pytest.approx(first_order, rel=1.5 * LAM**2)
    # Orders 0.5 .. 5.5 except 3 cancel over six cylinders at 120 deg crank spacing (exactly).
    for harmonic in (1, 2, 3, 4, 5, 7, 8, 9, 10, 11):
        assert abs(spectrum[harmonic]) < 1e-9 * t3
    # The 6th order is small: 1-6 N m over 650-2000 rpm (reconstruction section 5).
    assert 0.5 < abs(spectrum[12]) < 3.0


def test_inertia_torque_is_lagrange_form_of_variable_inertia():
    # T_j = -J(phi) alpha - 1/2 dJ/dphi omega^2 with J = m x'^2 (energy-consistent form).
    phi = np.linspace(-2 * math.pi, 2 * math.pi, 501)
    h = 1e-5

    def inertia(p):
        return E.reciprocating_mass_kg * eng.piston_velocity_factor(p, R, L) ** 2

    d_inertia = (inertia(phi + h) - inertia(phi - h)) / (2 * h)
    omega, alpha = 150.0, 400.0
    expected = -inertia(phi) * alpha - 0.5 * d_inertia * omega**2
    got = eng.reciprocating_inertia_torque(phi, omega, alpha, E)
    np.testing.assert_allclose(got, expected, atol=1e-6 * np.abs(expected).max())


# --- heat release and pressure ---------------------------------------------------------------
def test_wiebe_end_value_and_rate_integral():
    args = (E.combustion_start, E.combustion_duration, E.wiebe_a, E.wiebe_m)
    end = E.combustion_start + E.combustion_duration
    assert eng.wiebe_burned_fraction(end, *args) == pytest.approx(1 - math.exp(-6.9), rel=1e-12)
    grid = np.linspace(E.combustion_start, end, 20001)
    integral = np.trapezoid(eng.wiebe_burn_rate(grid, *args), grid)
    assert integral == pytest.approx(1 - math.exp(-6.9), rel=1e-6)


def test_pressure_matches_first_law_ode():
    p_int, heat = 2.5e5, 8000.0
    gamma = E.polytropic_exponent
    args = (E.combustion_start, E.combustion_duration, E.wiebe_a, E.wiebe_m)

    def rhs(phi, p):
        v = eng.cylinder_volume(phi, E)
        dv = E.piston_area_m2 * eng.piston_velocity_factor(phi, R, L)
        return -gamma * p / v * dv + (gamma - 1) / v * heat * eng.wiebe_burn_rate(phi, *args)

    check = np.array([-100, -30, 0, 5, 10, 20, 40, 80, 129.9]) * DEG
    sol = solve_ivp(
        rhs,
        (E.intake_valve_closing, check[-1]),
        [p_int],
        t_eval=check,
        rtol=1e-10,
        atol=1.0,
        max_step=0.2 * DEG,
    )
    np.testing.assert_allclose(eng.cylinder_pressure(check, p_int, heat, E), sol.y[0], rtol=2e-5)


def test_motored_pressure_isentropic_at_tdc():
    v_ratio = eng.cylinder_volume(E.intake_valve_closing, E) / E.clearance_volume_m3
    expected = 1.0e5 * v_ratio**E.polytropic_exponent
    assert eng.cylinder_pressure(0.0, 1.0e5, 0.0, E) == pytest.approx(expected, rel=1e-12)


def test_motored_cycle_has_no_net_work():
    # No heat, no heat transfer, equal intake and exhaust pressure: the loop encloses only the
    # small blowdown area after EVO (reconstruction section 5). Tolerance 2 N m (0.1 % of 2100).
    theta = cycle()
    for speed in (650 * RPM, 1400 * RPM):
        gas = eng.engine_torque_components(theta, speed, 0.0, 0.0, E)["gas"]
        assert abs((gas[0] + gas[1]).mean()) < 2.0


@pytest.mark.parametrize("speed_rpm", [850, 1200, 2000])
def test_energy_imep_equals_mean_indicated_torque(speed_rpm):
    # Method 1: work integral W = closed integral p dV per cylinder -> IMEP = W / V_d,
    # mean indicated torque = IMEP V_D / (4 pi). Method 2: cycle mean of the summed gas torques.
    speed = speed_rpm * RPM
    p_int, heat = eng.full_load_charge(speed, E)
    phi = np.linspace(-2 * math.pi, 2 * math.pi, 72001)
    p = eng.cylinder_pressure(phi, p_int, heat, E)
    v = eng.cylinder_volume(phi, E)
    work = np.trapezoid(p, v)
    imep = work / E.displacement_m3
    torque_work = imep * E.total_displacement_m3 / (4 * math.pi)
    gas = eng.engine_torque_components(cycle(), speed, 0.0, 1.0, E)["gas"]
    torque_mean = (gas[0] + gas[1]).mean()
    assert torque_mean == pytest.approx(torque_work, rel=1e-3)
    # Method 3 (closed part, first law): W_closed = Q x_b(EVO) - (p V|EVO - p V|IVC)/(gamma - 1).
    closed = (phi >= E.intake_valve_closing) & (phi <= E.exhaust_valve_opening)
    w_closed = np.trapezoid(p[closed], v[closed])
    x_b = eng.wiebe_burned_fraction(
        phi[closed][-1], E.combustion_start, E.combustion_duration, E.wiebe_a, E.wiebe_m
    )
    du = (p[closed][-1] * v[closed][-1] - p[closed][0] * v[closed][0]) / (E.polytropic_exponent - 1)
    assert w_closed == pytest.approx(heat * x_b - du, rel=1e-3)


# --- full load, calibration, spectra ---------------------------------------------------------
def test_defaults_are_the_presets_values():
    # One key table (eng.KEYS); the defaults of EngineParameters are the shipped preset's values
    # for every key the preset holds (truth: the preset file, resolved to SI).
    defaults = eng.EngineParameters()
    held = [(field, key) for field, key, _, _ in eng.KEYS if key in PRESET]
    assert len(held) >= 30
    for field, key in held:
        assert np.allclose(getattr(defaults, field), getattr(E, field), rtol=1e-12), key


def test_the_presets_full_load_curve_is_met_at_wot():
    # Truth: the preset file's engine.full_load_speed [rpm] and engine.full_load_torque [N m];
    # the calibrated Wiebe model's mean brake torque at WOT meets it within 0.2 %.
    import tomllib
    from importlib.resources import files

    raw = tomllib.loads(files("torsion.model.presets").joinpath("heavy_truck_6x4.toml").read_text())
    speeds_rpm = np.asarray(raw["engine"]["full_load_speed"]["value"], float)
    torque_nm = np.asarray(raw["engine"]["full_load_torque"]["value"], float)
    assert np.allclose(np.asarray(E.full_load_speed) / RPM, speeds_rpm)
    np.testing.assert_allclose(
        eng.mean_brake_torque(speeds_rpm * RPM, 1.0, E), torque_nm, rtol=2e-3
    )


def test_full_load_mean_brake_torque_follows_curve(tables):
    speeds = np.array([600, 650, 850, 1000, 1200, 1400, 1650, 1900, 2000, 2100]) * RPM
    curve = eng.full_load_torque(speeds, E)
    np.testing.assert_allclose(eng.mean_brake_torque(speeds, 1.0, E), curve, rtol=2e-3)
    # The compiled kernel's cycle mean (0.5 deg tables, speed interpolation): within 1 %.
    theta = cycle(1440) + 0.1 * DEG
    for speed, target in zip(speeds, curve, strict=True):
        total = [sum(eng.engine_torque(t, speed, 0.0, 1.0, *tables.kernel_args)) for t in theta]
        assert np.mean(total) == pytest.approx(target, rel=0.01)
    assert curve.max() == pytest.approx(2100.0)
    plateau = speeds[curve == curve.max()] / RPM
    assert plateau.min() >= 1000 and plateau.max() <= 1400


def test_throttle_scales_linearly_between_motored_and_full_load():
    speeds = np.array([900, 1500]) * RPM
    motored = eng.mean_brake_torque(speeds, 0.0, E)
    full = eng.mean_brake_torque(speeds, 1.0, E)
    half = eng.mean_brake_torque(speeds, 0.5, E)
    np.testing.assert_allclose(half, 0.5 * (motored + full), rtol=1e-6)
    # Motored torque = -friction: FMEP 1.0-1.8 bar (Heywood 13.6 heavy-duty range)
    fmep = -motored * 4 * math.pi / E.total_displacement_m3
    assert np.all((fmep > 1.0e5) & (fmep < 1.8e5))


def test_calibrated_charge_is_realistic(tables):
    boost = tables.full_load_intake_pressure
    assert boost.min() >= E.motored_intake_pressure_pa
    assert boost.max() < 3.0e5  # 2.2-2.8 bar at peak torque, reconstruction section 5
    assert 1.6e7 < tables.full_load_peak_pressure.max() < 2.0e7  # 160-200 bar at full load
    peak = np.argmax(tables.full_load_intake_pressure)
    assert 1000 <= tables.speed_grid[peak] / RPM <= 1400
    low = tables.speed_grid <= 850 * RPM
    assert boost[low].max() < 2.1e5  # turbo lag region: low boost at low speed


def test_boost_schedule_calibrates_fuel_instead():
    speeds = np.array([700, 1000, 1300, 1800]) * RPM
    boost, heat = eng.full_load_charge(speeds, E)
    scheduled = dataclasses.replace(E, boost_speed=tuple(speeds), boost_pressure=tuple(boost * 1.1))
    p_int, q = eng.full_load_charge(speeds, scheduled)
    np.testing.assert_allclose(p_int, 1.1 * boost, rtol=1e-12)
    # The motored loop does no net work, so extra boost needs only the fuel for the extra
    # gas-loaded ring friction: slightly more heat, within 1 %.
    assert np.all(q > heat)
    np.testing.assert_allclose(q, heat, rtol=0.01)
    np.testing.assert_allclose(
        eng.mean_brake_torque(speeds, 1.0, scheduled), eng.full_load_torque(speeds, E), rtol=2e-3
    )


@pytest.mark.parametrize("speed_rpm", [850, 1400])
def test_gas_third_order_over_mean_at_full_load(speed_rpm):
    theta = cycle()
    gas = eng.engine_torque_components(theta, speed_rpm * RPM, 0.0, 1.0, E)["gas"]
    total = gas[0] + gas[1]
    t3 = abs(np.fft.rfft(total)[6]) * 2 / theta.size
    assert 1.3 < t3 / total.mean() < 1.8  # reconstruction section 5: 1.56 in its Wiebe model


def test_firing_order_phasing():
    # psi for 1-5-3-6-2-4: cylinders 1..6 fire at 0, 480, 240, 600, 120, 360 deg.
    np.testing.assert_allclose(eng.cylinder_phases(E) / DEG, [0, 480, 240, 600, 120, 360])
    orders = eng.engine_order_torques(850 * RPM, 1.0, E, orders=(0.5, 1.5, 3, 4.5, 6))
    front3, rear3 = orders[3]
    # Order 3: all six cylinders in phase -> both sections equal (each three cylinders).
    assert abs(front3 - rear3) < 1e-9 * abs(front3)
    # Order 1.5: the three front cylinders (0, 240, 480 deg) add in phase, the rear ones are in
    # antiphase with them -> the sum over the engine cancels. Same for 4.5 and 0.5.
    front15, rear15 = orders[1.5]
    assert abs(front15) > 0.2 * abs(front3)
    assert abs(front15 + rear15) < 1e-9 * abs(front15)
    for order in (0.5, 4.5):
        assert abs(sum(orders[order])) < 1e-9 * abs(front3)
    # Order 3 gas phase: peak firing torque shortly after each TDC -> C3 = |C3| exp(i phase)
    # with the torque maximum at theta = -phase/3 within the first 40 deg after TDC.
    gas_only = dataclasses.replace(E, reciprocating_mass_kg=0.0)
    c3 = sum(eng.engine_order_torques(850 * RPM, 1.0, gas_only, orders=(3,))[3])
    peak_deg = (-np.angle(c3) / 3 / DEG) % 120
    assert 0 < peak_deg < 40


def test_order_torques_vectorised_and_consistent():
    speeds = np.array([650, 850, 1400]) * RPM
    many = eng.engine_order_torques(speeds, 1.0, E)
    for i, speed in enumerate(speeds):
        one = eng.engine_order_torques(speed, 1.0, E)
        for order in (3, 6, 9):
            assert many[order][0][i] == pytest.approx(one[order][0], rel=1e-12)
    # Net 3rd order at 850 rpm WOT: gas minus the opposing reciprocating 3rd order.
    t3 = abs(sum(many[3]))[1]
    assert 1500 < t3 < 3500
    with pytest.raises(ValueError, match=r"multiple of 0\.5"):
        eng.engine_order_torques(1000 * RPM, 1.0, E, orders=(1.25,))


# --- compiled kernel -------------------------------------------------------------------------
def test_kernel_matches_numpy_reference(tables):
    rng = np.random.default_rng(7)
    n = 1500
    theta = rng.uniform(-8 * math.pi, 8 * math.pi, n)
    omega = rng.uniform(55, 235, n)  # includes speeds outside the grid (clamped in both)
    alpha = rng.uniform(-300, 300, n)
    throttle = rng.uniform(-0.1, 1.1, n)
    ref_front, ref_rear = eng.engine_torque_reference(theta, omega, alpha, throttle, E)
    got = np.array(
        [
            eng.engine_torque(*point, *tables.kernel_args)
            for point in zip(theta, omega, alpha, throttle, strict=True)
        ]
    )
    for ref, col in ((ref_front, 0), (ref_rear, 1)):
        scale = np.abs(ref).max()
        # Tolerance: 0.5 % of the peak section torque (table steps 0.5 deg and 25 rpm).
        assert np.max(np.abs(got[:, col] - ref)) < 5e-3 * scale
    inertia = np.array(
        [
            eng.engine_reciprocating_inertia(
                t, tables.angle_step, tables.kinematics, E.reciprocating_mass_kg
            )
            for t in theta[:50]
        ]
    )
    phi = eng.wrap_cycle_angle(theta[:50, None] - eng.cylinder_phases(E))
    j = E.reciprocating_mass_kg * eng.piston_velocity_factor(phi, R, L) ** 2
    mask = eng.front_cylinder_mask(E)
    np.testing.assert_allclose(inertia[:, 0], j[:, mask].sum(-1), rtol=1e-3, atol=1e-6)
    np.testing.assert_allclose(inertia[:, 1], j[:, ~mask].sum(-1), rtol=1e-3, atol=1e-6)


def test_idle_governor():
    creep, droop = E.creep_speed, E.governor_droop
    assert eng.idle_governor_load(0.3, creep + 1.0, creep, droop) == 0.3
    assert eng.idle_governor_load(0.0, creep - droop / 2, creep, droop) == pytest.approx(0.5)
    assert eng.idle_governor_load(0.0, creep - 2 * droop, creep, droop) == 1.0
    assert eng.idle_governor_load(0.2, 0.0, creep, 0.0) == 0.2


# --- parameters ------------------------------------------------------------------------------
class _Params:
    def __init__(self, values):
        self.values = values

    def get(self, key, default=None):
        return self.values.get(key, default)


def test_from_params_reads_keys_and_defaults():
    params = _Params(
        {
            "engine.bore": 0.125,
            "engine.firing_order": np.array([1.0, 5.0, 3.0, 6.0, 2.0, 4.0]),
            "engine.cylinders_front": 3.0,
            "engine.combustion_start": -4 * DEG,
            "engine.full_load_speed": np.array([100.0, 200.0]),
            "engine.full_load_torque": np.array([1800.0, 1500.0]),
            "engine.friction_valve_train": 12.0,
        }
    )
    p = eng.EngineParameters.from_params(params)
    assert p.bore_m == 0.125
    assert p.firing_order == (1, 5, 3, 6, 2, 4)
    assert p.cylinders_front == 3 and isinstance(p.cylinders_front, int)
    assert p.combustion_start == pytest.approx(-4 * DEG)
    assert p.full_load_torque == (1800.0, 1500.0)
    assert p.friction_valve_train == 12.0
    assert p.crank_radius_m == E.crank_radius_m
    assert eng.EngineParameters.from_params(_Params({})) == eng.EngineParameters()
    with pytest.raises(ValueError, match="firing_order"):
        eng.EngineParameters.from_params(_Params({"engine.firing_order": [1, 2, 3, 4, 5, 5]}))


def test_cylinders_front_moves_torque_between_sections():
    two_front = dataclasses.replace(E, cylinders_front=2)
    theta = cycle(720)
    default = eng.engine_torque_reference(theta, 100.0, 0.0, 1.0, E)
    moved = eng.engine_torque_reference(theta, 100.0, 0.0, 1.0, two_front)
    np.testing.assert_allclose(default[0] + default[1], moved[0] + moved[1], rtol=1e-9, atol=1e-6)
    assert not np.allclose(default[0], moved[0])


# --- pressure table CSV ----------------------------------------------------------------------
def _write_table(path, speeds_rpm=(1000, 1400), loads=(0, 100), step_deg=0.5, unit="bar"):
    angles = np.arange(-360, 360, step_deg)
    header = ["crank angle [deg]"]
    columns = []
    for speed in speeds_rpm:
        for load in loads:
            header.append(f"p [{unit}] @ {speed} rpm {load} %")
            p_int, heat = eng.operating_charge(speed * RPM, load / 100, E)
            factor = {"bar": 1e5, "kPa": 1e3, "Pa": 1.0, "MPa": 1e6}[unit]
            columns.append(eng.cylinder_pressure(angles * DEG, p_int, heat, E) / factor)
    lines = ["# synthetic table from the Wiebe model", ",".join(header)]
    for i, angle in enumerate(angles):
        lines.append(",".join([f"{angle:g}"] + [f"{c[i]:.10g}" for c in columns]))
    path.write_text("\n".join(lines) + "\n")
    return path


def test_pressure_table_round_trip(tmp_path, tables):
    path = _write_table(tmp_path / "pressure.csv", unit="kPa")
    table = eng.load_pressure_table(path)
    assert table.pressure.shape == (2, 2, 1440)
    np.testing.assert_allclose(table.speed / RPM, [1000, 1400])
    np.testing.assert_allclose(table.load, [0.0, 1.0])
    from_table = eng.build_engine_tables(E, pressure_table=table)
    # Same gas torque as the Wiebe model at the table's speeds (0.5 % of the peak).
    for speed in (1000 * RPM, 1400 * RPM):
        for thr in (0.0, 0.6, 1.0):
            theta = cycle(360) + 0.3 * DEG
            a = np.array(
                [eng.engine_torque(t, speed, 0.0, thr, *from_table.kernel_args) for t in theta]
            )
            b = np.array(
                [eng.engine_torque(t, speed, 0.0, thr, *tables.kernel_args) for t in theta]
            )
            assert np.max(np.abs(a - b)) < 5e-3 * np.abs(b).max()
    mean = eng.mean_brake_torque(1000 * RPM, 1.0, E, pressure_table=table)
    assert mean == pytest.approx(eng.full_load_torque(1000 * RPM, E), rel=2e-3)


def _set_cell(line, index, text):
    cells = line.split(",")
    cells[index] = text
    return ",".join(cells)


@pytest.mark.parametrize(
    ("mutate", "message"),
    [
        (lambda lines: ["angle,p [bar] @ 1000 rpm 0 %", *lines[2:]], r"line 1: column 1"),
        (
            lambda lines: [*lines[:1], lines[1].replace("1400 rpm 100 %", "1400 rpm"), *lines[2:]],
            r"line 2: column 5: expected a header like",
        ),
        (
            lambda lines: [*lines[:10], lines[10].replace(",", ",x", 1), *lines[11:]],
            r"line 11: column 2 \('p \[bar\] @ 1000 rpm 0 %'\): expected a number, found 'x",
        ),
        (
            lambda lines: [*lines[:7], lines[7] + ",3", *lines[8:]],
            r"line 8: expected 5 cells like the header \(line 2\), found 6",
        ),
        (
            lambda lines: [*lines[:20], lines[21], lines[20], *lines[22:]],
            r"line 22: column 1 .*increase strictly",
        ),
        (
            lambda lines: (
                [*lines[:1], lines[1].replace("1400 rpm 0 %", "1200 rpm 0 %"), *lines[2:]]
            ),
            r"line 2: the \(speed, load\) grid is incomplete",
        ),
        (
            lambda lines: (
                [*lines[:1], lines[1].replace("1400 rpm 0 %", "1000 rpm 0 %"), *lines[2:]]
            ),
            r"line 2: column 4 .* repeats the operating point of column 2",
        ),
        (lambda lines: lines[:400], r"line 400: column 1: the angles cover"),
        (
            lambda lines: [*lines[:8], _set_cell(lines[8], 1, "nan"), *lines[9:]],
            r"line 9: column 2 .*expected a finite number, found 'nan'",
        ),
        (
            lambda lines: [*lines[:5], lines[5].replace(",", ",-", 1), *lines[6:]],
            r"line 6: column 2 .*absolute pressure > 0",
        ),
    ],
)
def test_pressure_table_errors_name_file_line_column(tmp_path, mutate, message):
    good = _write_table(tmp_path / "good.csv").read_text().splitlines()
    bad = tmp_path / "bad_table.csv"
    bad.write_text("\n".join(mutate(good)) + "\n")
    with pytest.raises(eng.PressureTableError, match=message) as info:
        eng.load_pressure_table(bad)
    assert "bad_table.csv" in str(info.value)


def test_pressure_table_missing_file(tmp_path):
    with pytest.raises(eng.PressureTableError, match=r"nothere\.csv"):
        eng.load_pressure_table(tmp_path / "nothere.csv")
