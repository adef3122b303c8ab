"""The kernel generated per network topology (``model/specialised_kernel.py``) against the generic
kernel it specialises: the same runs to rounding on the study's truck in several gears and loads,
at full load and in a tip-in, with the clutch stuck and slipping, the engine on and off; one
topology for every gear and load; the generated file written once and loaded by name."""

from __future__ import annotations

import numpy as np
import pytest
from torsion.model import nonlinear_kernel as k
from torsion.model import specialised_kernel as sk
from torsion.model.linear import RPM
from torsion.model.nonlinear import Scenario, Simulator
from torsion.model.params import ParameterSet

# relative to each output column's largest magnitude (the two kernels round differently: the
# generated one reads its state into locals, the compiler schedules its sums differently): the
# speeds and states to 1e-11; the throttle (a governor's acts on a speed error) and the engine
# and clutch torque to 1e-10, the torques of the larger one's scale (the clutch's stuck torque
# is a difference of two sums of torques)
RTOL = 1e-11
RTOL_TORQUE = 1e-10


@pytest.fixture(scope="module")
def simulators():
    return {
        (load, gear): Simulator(ParameterSet.preset().with_load(load), gear)
        for load, gear in (("full", 10), ("empty", 1), ("full", 16), ("empty", 6))
    }


def _both(sim, scenario, t_end):
    """(rows, final state) of the generic and of the specialised integrator, one prepared run."""
    out = []
    for kernel in (k.integrate, sk.integrator(sim.compiled.kernel_net())):
        run = sim._prepare(scenario, 5120.0, ("flywheel",), 51200.0, 2 * t_end)
        kernel(run.y, run.carry, run.ints, run.scratch, *run.settings)
        assert run.ints[k.STATUS] == k.FINISHED_TIME
        out.append((run.rows[: run.ints[k.N_ROWS]].copy(), run.angles.copy(), run.y.copy()))
    return out


def _assert_close(generic, specialised):
    (rows_g, angles_g, y_g), (rows_s, angles_s, y_s) = generic, specialised
    assert rows_g.shape == rows_s.shape
    n = rows_g.shape[1] - k.ROW_EXTRA
    scale = np.maximum(np.max(np.abs(rows_g), axis=0), 1e-300)
    scale[n + 2 : n + 4] = np.max(scale[n + 2 : n + 4])  # both torques on the larger's scale
    error = np.max(np.abs(rows_s - rows_g) / scale, axis=0)
    assert np.max(error[: n + 1]) < RTOL  # time, speeds
    # the throttle (a governor's: a gain times a speed error), the engine and clutch torque
    assert np.max(error[n + 1 : n + 4]) < RTOL_TORQUE
    assert error[n + 4] < RTOL  # damper twist
    assert np.max(np.abs(angles_s - angles_g)) <= RTOL * np.max(np.abs(angles_g))
    assert np.max(np.abs(y_s - y_g) / np.maximum(np.abs(y_g), 1.0)) < RTOL
    # the clutch's flag and the run's length bit for bit
    np.testing.assert_array_equal(rows_s[:, 0], rows_g[:, 0])
    np.testing.assert_array_equal(rows_s[:, -1], rows_g[:, -1])


@pytest.mark.parametrize(
    "case",
    [
        (("full", 10), Scenario(kind="run_up", throttle=1.0, ramp_s=0.05, end_time_s=0.3)),
        (("empty", 1), Scenario(kind="tip_in_out", tip_in_s=0.05, tip_out_s=0.2, ramp_s=0.02,
                                end_time_s=0.3)),
        (("full", 16), Scenario(kind="steady", start_rpm=1400.0, end_time_s=0.2)),
        (("empty", 6), Scenario(kind="run_up", throttle=0.5, ramp_s=0.1, end_time_s=0.2)),
    ],
    ids=["10th-full-WOT", "1st-empty-tip-in", "16th-full-governor", "6th-empty-POT"],
)  # fmt: skip
def test_the_same_runs_as_the_generic_kernel(simulators, case):
    key, scenario = case
    generic, specialised = _both(simulators[key], scenario, scenario.end_time_s)
    _assert_close(generic, specialised)


@pytest.mark.parametrize("engine_on", [True, False], ids=["engine-on", "engine-off"])
def test_clutch_slipping_then_stuck_and_the_engine_off(simulators, engine_on):
    """The flywheel 300 rpm ahead of the disc with the clutch open at the start: it slips,
    is captured and sticks (both kernels in the same steps); with the engine off, too."""
    sim = simulators[("full", 10)]
    c = sim.compiled
    y0, _ = sim.initial_state(900 * RPM)
    a = c.clutch_idx[0, 0]
    n = len(c.inertia)
    y0[n + a] += 300 * RPM
    runs = []
    for specialised in (False, True):
        rows, status, _, y_last = k.integrate_all(
            y0,
            sim.step_s,
            0.25,
            c.kernel_net(),
            sim.tables.kernel_args,
            out_dt=1 / 5120,
            clutch_stuck0=False,
            throttle=(np.array([0.0]), np.array([0.3])),
            engine_on=engine_on,
            charge_lag=sim.charge_lag_s,
            specialised=specialised,
        )
        assert status == k.FINISHED_TIME
        runs.append((rows, np.zeros(1), y_last))
    stuck = runs[0][0][:, -1]
    assert stuck[0] == 0.0 and stuck[-1] == 1.0  # slipping at first, stuck at the end
    _assert_close(*runs)


def test_one_topology_for_every_gear_and_load():
    keys = {
        sk.topology(Simulator(ParameterSet.preset().with_load(load), gear).compiled.kernel_net())
        for load in ("empty", "full")
        for gear in range(1, 17)
    }
    assert len(keys) == 1


def test_the_statics_keep_the_topology(simulators):
    """The statics switch the clutch and the road load off by zeroed rows: the same kernel."""
    c = simulators[("full", 10)].compiled
    statics = c.kernel_net(without=("clutch", "road_load"))
    assert sk.topology(statics) == sk.topology(c.kernel_net())
    assert not statics.clutch.par.any() and not statics.road_load.par.any()


def test_the_generated_file_is_written_once(tmp_path):
    path = tmp_path / "torsion_kernel_x.py"
    sk._write_once(path, "A = 1\n")
    stamp = path.stat().st_mtime_ns
    sk._write_once(path, "A = 2\n")  # a second process: the first file stays, untouched
    assert path.read_text() == "A = 1\n"
    assert path.stat().st_mtime_ns == stamp
    assert not list(tmp_path.glob(".*.tmp"))


def test_an_older_kernel_of_the_topology_is_dropped(tmp_path):
    """A kernel generated from older sources (same topology, another source hash) goes, with
    numba's cache of it; other topologies' kernels stay."""
    family, other = "torsion_kernel_aaaaaaaaaaaa", "torsion_kernel_bbbbbbbbbbbb"
    cache = tmp_path / "__pycache__"
    cache.mkdir()
    files = [
        tmp_path / f"{family}_old.py",
        cache / f"{family}_old.integrate-1.py312.nbi",
        tmp_path / f"{family}_new.py",
        cache / f"{family}_new.integrate-1.py312.nbi",
        tmp_path / f"{other}_old.py",
    ]
    for path in files:
        path.write_text("")
    sk._drop_older(tmp_path, family, f"{family}_new")
    assert [p.exists() for p in files] == [False, False, True, True, True]


def test_a_source_that_does_not_define_the_integrator_is_refused():
    net = Simulator(ParameterSet.preset().with_load("full"), 10).compiled.kernel_net()
    assert sk._defines_integrate(sk.module_source(sk.topology(net)))
    assert not sk._defines_integrate("def integrate(:\n")
    assert not sk._defines_integrate("def rhs():\n    pass\n")


def test_two_installs_never_share_a_generated_folder(tmp_path, monkeypatch):
    """Two installs (two venvs, a release and a checkout) share the user's cache but not its
    generated kernels: one dropping its older kernels cannot remove the other's."""
    import torsion.deploy as deploy

    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    here = deploy.generated_kernel_dir()
    assert here.parent == tmp_path / "generated" and here.is_dir()
    monkeypatch.setattr(deploy, "__file__", str(tmp_path / "elsewhere" / "torsion" / "deploy.py"))
    other = deploy.generated_kernel_dir()
    assert other.parent == here.parent and other != here


def test_a_generated_file_that_cannot_be_read_leaves_the_generic_kernel(tmp_path, monkeypatch):
    """A generated file that vanishes or cannot be imported (a folder cleaned under the process,
    a full disk): the generic integrator runs, with the same numbers."""
    import torsion.deploy as deploy

    net = Simulator(ParameterSet.preset().with_load("empty"), 3).compiled.kernel_net()
    monkeypatch.setattr(sk, "_MODULES", {})
    monkeypatch.setattr(deploy, "generated_kernel_dir", lambda: tmp_path)

    def lost(path, text):  # written, then removed before it is read
        raise FileNotFoundError(path)

    monkeypatch.setattr(sk, "_write_once", lost)
    assert sk.kernel_module(net) is None
    assert sk.integrator(net) is k.integrate
