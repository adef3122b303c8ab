"""The 16-DOF nonlinear model: the issue's acceptance figures, energy balance, step halving,
its linearization against the linear model, a solve_ivp cross-check, divergence, the command."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from torsion.model.linear import RPM, OperatingPoint, linearize
from torsion.model.modal import modal_analysis
from torsion.model.nonlinear import Scenario, SimulationError, Simulator, simulate, simulate_batch
from torsion.model.params import ParameterSet

from torsion.cli.main import main
from torsion.vocabulary import PLACES


@pytest.fixture(scope="module")
def preset():
    return ParameterSet.preset().with_load("full")


@pytest.fixture(scope="module")
def run_up(preset):
    return Simulator(preset, 10).run(Scenario(kind="run_up", throttle=1.0))


@pytest.fixture(scope="module")
def tracked(run_up):
    from torsion.ingest.tracking import track_speeds

    return track_speeds(run_up.time_s, run_up.place_speeds(), orders=(3,), method="vkf")


def test_run_up_reaches_2000_rpm_with_clutch_engaged(run_up):
    engine = run_up.place("engine_front")
    assert engine[0] == pytest.approx(650.0, abs=0.5)
    assert engine[-1] >= 2000.0
    assert 5.0 < run_up.time_s[-1] < 20.0
    # WOT reached after the 1.5 s ramp
    assert run_up.throttle[np.searchsorted(run_up.time_s, 1.6)] == pytest.approx(1.0)


def test_third_order_resonance_at_the_gearbox_input(tracked):
    gbi = tracked.order("gearbox_input", 3).resonance
    assert 800.0 <= gbi.critical_rpm <= 920.0
    assert 40.0 <= gbi.frequency_hz <= 46.0
    assert gbi.frequency_hz == pytest.approx(3 * gbi.critical_rpm / 60, rel=1e-6)
    assert 10.0 < gbi.peak_amplitude_rpm < 100.0  # tens of rpm, not units or hundreds
    for place in ("gearbox_output", "middle_axle", "rear_axle"):
        ratio = gbi.peak_amplitude_rpm / tracked.order(place, 3).resonance.peak_amplitude_rpm
        assert 2.5 <= ratio <= 3.5, (place, ratio)


def test_flywheel_and_wheels_are_not_amplified(run_up, tracked):
    from torsion.ingest.tracking import track_speeds

    gbi = tracked.order("gearbox_input", 3)
    cut_rpm = np.asarray(gbi.rpm)
    at = np.argmin(np.abs(cut_rpm - gbi.resonance.critical_rpm))
    fly = np.asarray(tracked.order("flywheel", 3).amplitude_rpm)
    # the flywheel does not resonate with the gearbox input: no peak at the critical speed
    assert fly[at] < 1.25 * np.median(fly)
    assert fly[at] < 0.8 * gbi.resonance.peak_amplitude_rpm
    wheels = track_speeds(
        run_up.time_s,
        {"flywheel": run_up.place("flywheel"), "wheel": run_up.speeds_rpm["J10"]},
        orders=(3,),
        method="vkf",
    )
    assert wheels.order("wheel", 3).resonance.peak_amplitude_rpm < 0.05 * (
        gbi.resonance.peak_amplitude_rpm
    )


def test_damper_twist_peaks_at_the_resonance(run_up, tracked):
    from torsion.ingest.tracking import track_speeds

    # the 3rd-order component of the damper twist (deg), tracked like a speed channel
    twist = track_speeds(
        run_up.time_s,
        {"flywheel": run_up.place("flywheel"), "twist": run_up.damper_twist_deg},
        orders=(3,),
        method="vkf",
    )
    at = twist.order("twist", 3).resonance.critical_rpm
    gbi = tracked.order("gearbox_input", 3).resonance
    # inside the resonance's half-power band (the twist is the relative motion of flywheel and
    # gearbox input, whose phase turns through the resonance, so its peak sits a little later)
    assert gbi.lower_3db_rpm <= at <= gbi.upper_3db_rpm
    # about ±2 deg, inside the main stage (reconstruction 1.3: ±1.9 deg at 71.9 rpm)
    assert 0.5 < twist.order("twist", 3).resonance.peak_amplitude_rpm < 4.0


def test_decaying_shuffle_near_3_3_hz_at_the_start(run_up):
    # the throttle ramp sets the whole driveline ringing against the vehicle at the shuffle
    # frequency; the oscillation decays (tyre relaxation damping) while the run-up goes on
    from scipy.signal import butter, sosfiltfilt

    t = run_up.time_s
    sos = butter(2, [1.5, 6.0], btype="band", fs=run_up.rate_hz, output="sos")
    x = sosfiltfilt(sos, run_up.place("gearbox_output"))
    start = (t > 0.2) & (t < 2.0)
    y = x[start] * np.hanning(start.sum())
    spectrum = np.abs(np.fft.rfft(y, 16 * len(y)))
    freqs = np.fft.rfftfreq(16 * len(y), 1 / run_up.rate_hz)
    band = (freqs > 1.0) & (freqs < 10.0)
    dominant = freqs[band][np.argmax(spectrum[band])]
    assert 2.8 <= dominant <= 3.8
    early = np.abs(x[(t > 0.1) & (t < 1.0)]).max()
    late = np.abs(x[(t > 4.0) & (t < 5.0)]).max()
    assert early > 0.5  # rpm: a visible oscillation
    assert late < 0.5 * early


def test_energy_balance_over_the_run(run_up):
    balance = run_up.energy_balance
    assert balance["engine_work_j"] > 1e6
    assert abs(balance["relative_residual"]) < 0.01
    # and every dissipation is positive
    for key in (
        "clutch_friction",
        "viscous_damping",
        "damper_hysteresis",
        "driving_resistance",
        "tyre_relaxation",
    ):
        assert run_up.energy_j[key] >= 0.0, key


def test_halving_the_step_changes_the_peak_by_less_than_2_percent(preset):
    from torsion.ingest.tracking import track_speeds

    scenario = Scenario(end_rpm=1150.0)
    peaks = []
    for step in (1 / 51200, 1 / 102400):
        result = Simulator(preset, 10, step).run(scenario)
        tracked = track_speeds(result.time_s, result.place_speeds(), orders=(3,), method="vkf")
        peaks.append(tracked.order("gearbox_input", 3).resonance.peak_amplitude_rpm)
    assert peaks[1] == pytest.approx(peaks[0], rel=0.02)


@pytest.mark.slow  # 10 s or more on 2 shared cores (issue 27's quick tier)
def test_linearization_of_the_elements_reproduces_the_linear_modes():
    # Jacobian of the compiled right-hand side at a loaded steady state (damping switched off,
    # constant mesh stiffness) against the linear model's natural frequencies: within 1 %.
    from torsion.model import nonlinear_kernel as k

    params = (
        ParameterSet.preset()
        .with_load("full")
        .with_overrides(
            [
                "driveline.shaft_damping_ratio=0",
                "gearbox.mesh_damping_ratio=0",
                "transfer.mesh_damping_ratio=0",
                "damper.viscous_damping=0 Nm s/rad",
                "damper.pre_hysteresis=0 Nm",
                "damper.main_hysteresis=0 Nm",
                "damper.stop_hysteresis=0 Nm",
                "gearbox.total_contact_ratio=3",
                "mesh.oil_viscosity=0 Pa s",
                # a 12 % grade loads the driveline (about 2 kN m at the engine): the meshes sit well
                # past the knee of their smoothed backlash, the damper in its main stage
                "vehicle.road_grade=12 %",
            ]
        )
    )
    sim = Simulator(params, 10)
    speed = 0.5 * RPM  # nearly at rest: the tyres' relaxation and air drag vanish
    y0, torque = sim.initial_state(speed)
    c = sim.compiled
    n, nt = len(c.inertia), len(c.tyre_idx)
    m = 2 * n + nt

    def f(y):
        dy = np.zeros(len(y0))
        k.rhs(
            0.0,
            y,
            dy,
            c.kernel_net(),
            sim.tables.kernel_args,
            0.0,
            0.0,
            False,
            np.zeros(n),
            0.0,
            np.zeros(3),
            np.zeros(n),
        )
        return dy[:m]

    jac = np.zeros((m, m))
    for j in range(m):
        h = 1e-7 * max(1.0, abs(y0[j]))
        yp, ym = y0.copy(), y0.copy()
        yp[j] += h
        ym[j] -= h
        jac[:, j] = (f(yp) - f(ym)) / (2 * h)
    lam = np.linalg.eigvals(jac)
    nonlinear_hz = np.sort(lam.imag[lam.imag > 2 * math.pi * 1.0]) / (2 * math.pi)
    linear = modal_analysis(linearize(sim.net, OperatingPoint(speed, torque, 0.0)))
    linear_hz = linear.frequencies_hz[~linear.rigid]
    assert len(nonlinear_hz) == len(linear_hz) == 14
    assert nonlinear_hz == pytest.approx(linear_hz, rel=0.01)


def test_rk4_kernel_against_solve_ivp_with_a_plain_python_rhs(preset):
    # Cross-check: the same model as a plain Python right-hand side (the kernel's .py_func)
    # integrated by scipy's adaptive RK45 over a short span, clutch stuck.
    from scipy.integrate import solve_ivp
    from torsion.model import nonlinear_kernel as k

    sim = Simulator(preset, 10)
    y0, _ = sim.initial_state(900 * RPM)
    c = sim.compiled
    n = len(c.inertia)
    span = 0.01

    def f(t, y):
        dy = np.zeros_like(y)
        k.rhs.py_func(
            t,
            y,
            dy,
            c.kernel_net(),
            sim.tables.kernel_args,
            0.0,
            0.5,
            True,
            np.zeros(n),
            sim.charge_lag_s,
            np.zeros(3),
            np.zeros(n),
        )
        return dy

    reference = solve_ivp(f, (0.0, span), y0, method="RK45", rtol=1e-9, atol=1e-9)
    rows, *_ = k.integrate_all(
        y0,
        sim.step_s,
        span,
        c.kernel_net(),
        sim.tables.kernel_args,
        throttle=(np.array([0.0]), np.array([0.5])),
        engine_on=True,
        charge_lag=sim.charge_lag_s,
    )
    final = reference.y[n : 2 * n, -1]
    kernel = rows[-1, 1 : n + 1]
    assert rows[-1, 0] == pytest.approx(span, abs=sim.step_s)
    assert kernel == pytest.approx(final, rel=1e-6, abs=1e-6)


def test_divergence_names_the_time_and_the_element(preset):
    with pytest.raises(SimulationError, match=r"diverged at t = .* s: J\d+ .*elements attached"):
        Simulator(preset, 10, step_s=6e-4).run(Scenario(end_time_s=0.5))


def test_steady_speed_and_tip_in_out(preset):
    steady = simulate(preset, 10, Scenario(kind="steady", start_rpm=1200.0, end_time_s=3.0))
    engine = steady.place("engine_front")
    late = steady.time_s > 2.0
    assert abs(engine[late].mean() - 1200.0) < 10.0
    tip = simulate(
        preset,
        10,
        Scenario(
            kind="tip_in_out", throttle=1.0, tip_in_s=0.2, tip_out_s=3.0, ramp_s=0.1, end_time_s=5.0
        ),
    )
    # the charge follows the throttle with the turbocharger's lag (1 s)
    torque = tip.engine_torque_nm
    on = (tip.time_s > 2.0) & (tip.time_s < 3.0)
    off = tip.time_s > 4.5
    assert torque[on].mean() > 1000.0 > torque[off].mean()
    assert abs(tip.energy_balance["relative_residual"]) < 0.01


def test_batch_in_parallel_equals_serial(preset):
    cases = [
        (preset, 10, Scenario(end_rpm=800.0)),
        (preset.with_load("empty"), 10, Scenario(end_rpm=800.0)),
    ]
    parallel = simulate_batch(cases, workers=2)
    serial = [simulate(p, g, s) for p, g, s in cases]
    for a, b in zip(parallel, serial, strict=True):
        assert np.array_equal(a.place("gearbox_input"), b.place("gearbox_input"))
    # the empty truck accelerates faster
    assert parallel[1].time_s[-1] < parallel[0].time_s[-1]


def test_simulate_command_csv_and_test_log_with_pulses(tmp_path):
    from torsion.ingest.speed import channel_to_speed
    from torsion.ingest.testlog import read_testlog
    from torsion.ingest.tracking.io import read_speed_csv

    csv = tmp_path / "run.csv"
    assert (
        main(
            [
                "simulate",
                "--gear",
                "10",
                "--load",
                "full",
                "--throttle",
                "wot",
                "--end-rpm",
                "900",
                "--out",
                str(csv),
            ]
        )
        == 0
    )
    header = csv.read_text().splitlines()[0]
    assert header == "time [s]," + ",".join(f"{p} [rpm]" for p in PLACES)
    run = read_speed_csv(csv)
    assert run.speeds_rpm["flywheel"][0] == pytest.approx(650.0, abs=0.5)
    mcap = tmp_path / "run.mcap"
    assert main(["simulate", "--end-rpm", "800", "--pulses", "--out", str(mcap)]) == 0
    log = read_testlog(mcap)
    assert log.metadata["gear"] == 10
    pulses = log.channels["flywheel"]
    assert pulses.unit == "V" and pulses.rate_hz == 51200.0 and pulses.meta["teeth"] == 132
    speed = channel_to_speed(pulses, keep_orders=(3,))
    truth = log.channels["flywheel_speed"]
    estimate = np.interp(truth.time_s, speed.time_s, speed.speed_rpm)
    inside = (truth.time_s > 0.2) & (truth.time_s < truth.time_s[-1] - 0.2)
    assert np.max(np.abs(estimate[inside] / truth.data[inside] - 1)) < 2e-3
    assert main(["simulate", "--pulses", "--out", str(tmp_path / "x.csv")]) == 2
    json.dumps(log.metadata)


def test_order_cut_agrees_with_the_linear_forced_response_near_resonance(preset, run_up, tracked):
    # Second method: the steady-state forced response of the linearized model, driven by the
    # engine's 3rd-order torques at the load the run-up actually had there (its mean engine
    # torque over two revolutions; the charge lags the throttle), against the Vold-Kalman cut of
    # the simulated run-up: within 10 % through the resonance (issue 5's model check).
    from scipy.optimize import brentq
    from torsion.model.engine import EngineParameters, engine_order_torques, mean_brake_torque
    from torsion.model.modal import receptance
    from torsion.model.powertrain import Powertrain

    engine = EngineParameters.from_params(preset)
    train = Powertrain(preset)
    cut = tracked.order("gearbox_input", 3)
    fly = run_up.place("flywheel")
    for rpm in np.arange(780.0, 1160.0, 40.0):
        # where the run-up first reaches rpm (the engine lingers near some speeds while the
        # boost builds, so the closest sample would be an arbitrary one of several)
        at = int(np.argmax(fly >= rpm))
        half = int(run_up.rate_hz * 60.0 / rpm)  # two revolutions around it
        torque = float(run_up.engine_torque_nm[max(0, at - half) : at + half].mean())
        full = float(mean_brake_torque(rpm * RPM, 1.0, engine))
        throttle = (
            1.0
            if torque >= full
            else brentq(
                lambda x, t=torque, r=rpm: float(mean_brake_torque(r * RPM, x, engine)) - t,
                0.0,
                1.0,
            )
        )
        model = train.linear_model(10, train.operating_point(rpm * RPM, torque=torque))
        front, rear = engine_order_torques(rpm * RPM, throttle, engine, orders=(3.0,))[3.0]
        x = receptance(
            model,
            np.array([3 * rpm / 60]),
            {"engine_front": complex(front), "engine_rear": complex(rear)},
            ["J5"],
        )
        linear = abs(x[0, 0]) * 2 * math.pi * 3 * rpm / 60 / RPM
        measured = cut.amplitude_rpm[int(np.argmin(np.abs(np.asarray(cut.rpm) - rpm)))]
        assert measured == pytest.approx(linear, rel=0.10), rpm


def test_a_measured_pressure_table_drives_the_simulation(tmp_path, preset):
    # A user-supplied pressure table (here tabulated from the Wiebe model every 200 rpm) gives the
    # same run-up as the Wiebe model itself: the table path is a real alternative excitation.
    from torsion.ingest.tracking import track_speeds

    from tests.model.test_engine import _write_table

    table = _write_table(tmp_path / "pressure.csv", speeds_rpm=tuple(range(600, 2201, 200)))
    scenario = Scenario(end_rpm=1050.0)
    wiebe = Simulator(preset, 10).run(scenario)
    measured = Simulator(preset, 10, pressure_table=str(table)).run(scenario)
    assert measured.time_s[-1] == pytest.approx(wiebe.time_s[-1], rel=0.02)
    peaks = []
    for result in (wiebe, measured):
        tracked = track_speeds(result.time_s, result.place_speeds(), orders=(3,), method="vkf")
        peaks.append(tracked.order("gearbox_input", 3).resonance.peak_amplitude_rpm)
    assert peaks[1] == pytest.approx(peaks[0], rel=0.05)
    assert (
        main(
            [
                "simulate",
                "--end-rpm",
                "700",
                "--pressure-table",
                str(table),
                "--out",
                str(tmp_path / "t.csv"),
            ]
        )
        == 0
    )


def test_a_diverged_simulation_is_a_one_line_command_error(tmp_path, capsys):
    # A step far above the RK4 stability limit (5e-4 s against about 1.7e-4 s) diverges: the
    # command prints one line naming the time and the inertia's elements, no traceback.
    code = main(
        [
            "simulate",
            "--step",
            "5e-4",
            "--rate",
            "1000",
            "--end-time",
            "0.5",
            "--out",
            str(tmp_path / "x.csv"),
        ]
    )
    assert code == 2
    err = [line for line in capsys.readouterr().err.splitlines() if "error" in line]
    assert len(err) == 1
    assert "diverged at t = " in err[0] and "elements attached" in err[0]
    assert "Traceback" not in capsys.readouterr().err
    assert issubclass(SimulationError, ValueError)
