"""Targets: the TOML reader (strict), the shuffle estimator, targets from a campaign folder."""

from __future__ import annotations

import math

import numpy as np
import pytest
from torsion.calib.errors import TargetError
from torsion.calib.targets import (
    campaign_tracking,
    read_targets_toml,
    shuffle_frequency,
    targets_from_campaign,
)
from torsion.model.params import load_parameters

from .conftest import write_campaign


@pytest.fixture(scope="module")
def preset():
    return load_parameters()


def write(tmp_path, text, name="targets.toml"):
    path = tmp_path / name
    path.write_text(text, encoding="utf-8")
    return path


def test_targets_toml_with_defaults(tmp_path, preset):
    path = write(
        tmp_path,
        """
[[target]]
gear = 10
load = "full"
mode = "clutch"
frequency_hz = 40.0
location = "gearbox_input"
order = 3
peak_amplitude_rpm = 69.3

[[target]]
gear = 10
load = "full"
mode = "shuffle"
frequency_hz = 3.4
sigma_hz = 0.2

[[target]]
gear = 8
load_kg = 30000
throttle = "pot"
mode = "clutch"
frequency_hz = 45.0
critical_rpm = 900
""",
    )
    targets = read_targets_toml(path, preset)
    assert [c.name for c in targets.cases] == ["g10_full_wot", "g08_30000kg_pot"]
    full = targets.cases[0]
    assert full.load_kg == pytest.approx(48400.0) and full.throttle == 1.0
    assert targets.cases[1].load_kg == 30000.0 and targets.cases[1].throttle == 0.5
    obs = targets.observations
    assert [(o.quantity, o.mode) for o in obs] == [
        ("frequency", "clutch"),
        ("amplitude", "clutch"),
        ("frequency", "shuffle"),
        ("frequency", "clutch"),
        ("critical_speed", "clutch"),
    ]
    # default measurement sigmas: one 5 rpm tracking increment of the 3rd order = 0.25 Hz; 3 % of
    # a peak; each with the model floor added in quadrature (0.3 % of a clutch frequency, 3 % of
    # a peak, 1 % of a shuffle frequency)
    assert obs[0].sigma == pytest.approx(math.hypot(3 * 5 / 60, 0.003 * obs[0].value))
    assert dict(obs[0].sigma_parts)["measurement"] == pytest.approx(0.25)
    assert obs[1].sigma == pytest.approx(math.sqrt(2) * 0.03 * 69.3)
    assert obs[1].location == "gearbox_input"
    assert obs[2].sigma == pytest.approx(math.hypot(0.2, 0.01 * 3.4))
    assert obs[4].value == 900.0 and obs[4].sigma == pytest.approx(math.hypot(5.0, 2.7))
    # one measurement: the 8th-gear critical speed is that resonance's frequency again
    assert obs[4].derived and not obs[3].derived and not obs[0].derived


@pytest.mark.parametrize(
    "body, words",
    [
        ('load = "full"\nmode = "clutch"\nfrequency_hz = 40.0', ["target #1", "'gear'"]),
        (
            'gear = 10\nload = "full"\nmode = "clutch"\nfrequncy_hz = 40.0',
            ["target #1", "'frequncy_hz'", "did you mean 'frequency_hz'"],
        ),
        ('gear = 10\nload = "full"\nfrequency_hz = 40.0', ["target #1", "'mode'"]),
        ('gear = 17\nload = "full"\nmode = "clutch"\nfrequency_hz = 40.0', ["'gear'", "1-16"]),
        ('gear = 10\nload = "full"\nmode = "clutch"\nfrequency_hz = "40"', ["'frequency_hz'"]),
        ('gear = 10\nload = "full"\nmode = "clutch"\nfrequency_hz = -4.0', ["positive"]),
        ('gear = 10\nload = "heavy"\nmode = "clutch"\nfrequency_hz = 40.0', ["'load'"]),
        ('gear = 10\nload = "full"\nload_kg = 9000\nmode = "clutch"\nfrequency_hz = 4', ["one of"]),
        ('gear = 10\nload = "full"\nmode = "torsion"\nfrequency_hz = 40.0', ["'mode'", "shuffle"]),
        ('gear = 10\nload = "full"\nthrottle = "half"\nmode = "clutch"\nfrequency_hz = 4', ["wot"]),
        ('gear = 10\nload = "full"\npeak_amplitude_rpm = 69.3', ["'location'"]),
        ('gear = 10\nload = "full"\nlocation = "cab"\npeak_amplitude_rpm = 69.3', ["'cab'"]),
        ('gear = 10\nload = "full"', ["no target value"]),
    ],
)
def test_targets_toml_errors_name_file_target_and_field(tmp_path, preset, body, words):
    good = '[[target]]\ngear = 9\nload = "empty"\nmode = "clutch"\nfrequency_hz = 45.0\n\n'
    path = write(tmp_path, good + "[[target]]\n" + body.replace("target #1", ""))
    with pytest.raises(TargetError) as info:
        read_targets_toml(path, preset)
    message = str(info.value)
    assert str(path) in message and "target #2" in message
    for word in words:
        if word != "target #1":
            assert word in message


def test_malformed_and_empty_files(tmp_path, preset):
    with pytest.raises(TargetError, match="malformed TOML"):
        read_targets_toml(write(tmp_path, "[[target]\ngear = 1"), preset)
    with pytest.raises(TargetError, match="no \\[\\[target\\]\\]"):
        read_targets_toml(write(tmp_path, "# nothing\n"), preset)
    with pytest.raises(TargetError, match="does not exist"):
        read_targets_toml(tmp_path / "missing.toml", preset)


def shuffle_run(frequency_hz=3.4, amplitude_rpm=3.0, rate_hz=512.0, seed=1):
    """A run-up start whose driveline carries a decaying shuffle oscillation."""
    t = np.arange(int(4.0 * rate_hz)) / rate_hz
    trend = 650.0 + 60.0 * t + 8.0 * t**2
    rng = np.random.default_rng(seed)
    shuffle = amplitude_rpm * np.exp(-0.4 * t) * np.sin(2 * np.pi * frequency_hz * t + 0.3)
    return t, {"gearbox_output": trend / 3 + shuffle + rng.normal(0, 0.05, len(t))}


@pytest.mark.parametrize("frequency", [2.6, 3.4, 4.7])
def test_shuffle_frequency_of_an_analytic_oscillation(frequency):
    t, speeds = shuffle_run(frequency)
    found = shuffle_frequency(t, speeds)
    assert found is not None
    value, sigma = found
    assert value == pytest.approx(frequency, abs=0.05)
    assert sigma == pytest.approx(1.0 / (4 * 3.0))


def test_no_shuffle_in_a_smooth_run():
    t, speeds = shuffle_run(amplitude_rpm=0.0)
    assert shuffle_frequency(t, speeds) is None


def test_targets_from_a_campaign_folder(tmp_path, preset):
    folder = tmp_path / "results" / "ingest"
    write_campaign(
        folder,
        [("a", 10, "full", 800.0), ("b", 10, "full", 812.0), ("c", 12, "empty", 760.0)],
        tip_ins=[("t1", 10, "full", 3.3, 0.12)],
    )
    with open(folder / "runs.csv", "a", encoding="utf-8") as handle:
        handle.write("d,log.mcap,0,8,,full,wot,650,1500,100,run_up,\n")  # no gear: skipped
    targets = targets_from_campaign(tmp_path / "results", preset)
    names = [c.name for c in targets.cases]
    assert names == ["g10_full_wot", "g12_empty_wot", "g10_full_wot_tipin"]
    assert targets.cases[0].runs == ("a", "b")
    assert any("no gear" in w for w in targets.warnings)
    by = {(o.case, o.quantity, o.mode, o.location): o for o in targets.observations}
    clutch = by[("g10_full_wot", "frequency", "clutch", "")]
    assert clutch.value == pytest.approx(3 * 806.0 / 60, abs=0.1)
    # two repeats 12 rpm apart: the spread (0.3 Hz / sqrt 2 of the mean) adds in quadrature to
    # the quantisation of two 5 rpm grids (5 / sqrt 12 rpm each, over sqrt 2), the fit's own
    # scatter and the 0.3 % model floor (calib.measurement)
    parts = dict(clutch.sigma_parts)
    spread = np.std([3 * 800 / 60, 3 * 812 / 60], ddof=1) / math.sqrt(2)
    assert parts["repeats"] == pytest.approx(spread, rel=0.15)
    assert parts["resolution"] == pytest.approx(3 * 5 / math.sqrt(12) / 60 / math.sqrt(2))
    assert parts["model floor"] == pytest.approx(0.003 * clutch.value)
    assert clutch.sigma == pytest.approx(math.sqrt(sum(v * v for v in parts.values())))
    assert clutch.sigma < math.hypot(0.25, spread)  # sharper than the old fixed increment
    critical = by[("g12_empty_wot", "critical_speed", "clutch", "")]
    assert critical.value == pytest.approx(760.0, abs=5.0)
    # one measurement: the critical speed is 20 x the frequency, derived, not counted
    assert critical.derived and not by[("g12_empty_wot", "frequency", "clutch", "")].derived
    assert critical.sigma == pytest.approx(
        20 * by[("g12_empty_wot", "frequency", "clutch", "")].sigma, rel=0.02
    )
    peak = by[("g12_empty_wot", "amplitude", "clutch", "gearbox_input")]
    assert peak.value == pytest.approx(60.0, rel=0.05)
    # the shuffle comes from the tip-in (the damped oscillation written by write_campaign),
    # never from a run-up's start (issue 11)
    assert ("g10_full_wot", "frequency", "shuffle", "") not in by
    shuffle = by[("g10_full_wot_tipin", "frequency", "shuffle", "")]
    assert shuffle.value == pytest.approx(3.3, rel=0.01)
    damping = by[("g10_full_wot_tipin", "damping", "shuffle", "")]
    assert damping.value == pytest.approx(0.12, rel=0.10)
    tip = targets.case("g10_full_wot_tipin")
    assert tip.kind == "tip_in" and tip.ramp_s == pytest.approx(0.2)
    assert tip.rate_hz == pytest.approx(1024.0)
    # the run-up cases carry the tracking settings that tracked them (reused for predictions)
    assert targets.case("g10_full_wot").tracking.method == "map"
    assert targets.case("g10_full_wot").rate_hz == pytest.approx(1024.0)
    assert ("g10_full_wot", "clutch_rms", "", "") in by


def test_a_maximum_at_the_start_of_a_run_is_no_resonance(tmp_path, preset):
    # 3rd-order peak at 670 rpm, -3 dB width 120 rpm, in a run from 650 rpm: its lower
    # half-power point lies before the run, so the maximum is the run's start, not a crossing
    folder = tmp_path / "ingest"
    write_campaign(folder, [("a", 14, "full", 670.0), ("b", 10, "full", 900.0)])
    targets = targets_from_campaign(folder, preset)
    clutch = {
        o.case for o in targets.observations if o.quantity == "frequency" and o.mode == "clutch"
    }
    assert clutch == {"g10_full_wot"}
    assert any("not a resonance inside the run" in w for w in targets.warnings)
    # issue 11: the channel is there, its maximum merely sits at the start of the run
    assert not any("no gearbox_input channel" in w for w in targets.warnings)
    assert any("g14_full_wot: the gearbox_input order 3 maximum" in w for w in targets.warnings)


def test_not_a_campaign_folder(tmp_path, preset):
    with pytest.raises(TargetError, match=r"runs\.csv"):
        targets_from_campaign(tmp_path, preset)


def test_a_can_only_campaign_names_the_runs_and_what_is_missing(tmp_path):
    """Issue 14 pt 4: order 3 at 1000-1700 rpm is 50-85 Hz, above 45 % of a 100 Hz CAN engine
    speed (the tracking's limit): every run is named with the reason, and the error says which
    channels order tracking needs."""
    import numpy as np
    from torsion.calib.targets import TargetError, targets_from_campaign
    from torsion.ingest.sampled import write_sampled_csv
    from torsion.model.params import load_parameters

    (tmp_path / "runs").mkdir()
    t = np.arange(0.0, 8.0, 0.01)
    write_sampled_csv(
        tmp_path / "runs" / "can_r01.csv", t, {"engine_speed [rpm]": 1000.0 + 87.5 * t}
    )
    (tmp_path / "runs.csv").write_text(
        "run,file,start_s,end_s,gear,load,throttle,start_rpm,end_rpm\n"
        "can_r01,drive.log,0,7.99,10,full,wot,1000,1699\n",
        encoding="utf-8",
    )
    with pytest.raises(TargetError) as caught:
        targets_from_campaign(tmp_path, load_parameters())
    text = str(caught.value)
    assert "run can_r01" in text and "100 Hz" in text and "pickup or encoder" in text


def test_targets_of_several_orders(tmp_path, preset):
    # order 3 resonant at 900 rpm (45.0 Hz), order 1.5 at 1300 rpm (32.5 Hz): each order's
    # clutch-mode frequency and critical speed is the synthetic resonance put into the run
    folder = tmp_path / "ingest"
    write_campaign(folder, [("a", 10, "full", 900.0)], extra=(1.5, 1300.0))
    targets = targets_from_campaign(folder, preset, campaign_tracking((1.5, 3.0)))
    found = {
        (o.order, o.quantity): o.value
        for o in targets.observations
        if o.mode == "clutch" and o.quantity in ("frequency", "critical_speed")
    }
    assert found[(3.0, "critical_speed")] == pytest.approx(900.0, abs=5.0)
    assert found[(3.0, "frequency")] == pytest.approx(45.0, abs=0.25)
    assert found[(1.5, "critical_speed")] == pytest.approx(1300.0, abs=5.0)
    assert found[(1.5, "frequency")] == pytest.approx(32.5, abs=0.125)
    # the case is tracked once, with both orders, and its predictions are tracked alike
    assert targets.case("g10_full_wot").tracking.orders == (1.5, 3.0)
    only3 = targets_from_campaign(folder, preset)
    assert {o.order for o in only3.observations if o.mode == "clutch"} == {3.0}


@pytest.mark.parametrize("bad", ["abc", "0", "-3", "3,x", ""])
def test_bad_orders_are_an_error_naming_them(tmp_path, preset, bad):
    folder = tmp_path / "ingest"
    write_campaign(folder, [("a", 10, "full", 900.0)])
    with pytest.raises(TargetError, match="orders"):
        targets_from_campaign(folder, preset, campaign_tracking(bad))


@pytest.mark.parametrize(
    ("row", "expected"),
    [
        ({"throttle": "wot", "pedal_held_pct": "99.2"}, 1.0),
        ({"throttle": "pot", "pedal_held_pct": "70.0"}, 0.7),  # the held pedal, to 5 %
        ({"throttle": "pot", "pedal_held_pct": "68.4", "pedal_mean_pct": "60"}, 0.7),
        ({"throttle": "pot", "pedal_mean_pct": "41.0"}, 0.4),  # older folders: the mean
        ({"throttle": "pot"}, 0.5),  # no pedal recorded: the word's value
        ({"throttle": "0.65", "pedal_held_pct": "30"}, 0.65),  # a number as written
    ],
)
def test_run_throttle_is_the_pedal_the_driver_held(row, expected):
    from torsion.calib.targets import run_throttle

    assert run_throttle(row, "runs.csv") == pytest.approx(expected)


class _Ingest:
    """The part of an ingest folder ``usable_runs`` reads."""

    def __init__(self, rows, folder):
        self.runs, self.runs_csv = rows, folder / "runs.csv"

    def run_csv(self, run):
        return self.runs_csv.parent / "runs" / f"{run}.csv"


def test_every_run_skipped_says_why_and_how_to_give_it(tmp_path):
    """A campaign whose runs all lack the load: the error names each run, its line and the
    missing condition, and how to give a load (the warnings are not lost with the error)."""
    from torsion.calib.errors import TargetError
    from torsion.calib.targets import usable_runs
    from torsion.ingest.folder import RunRow
    from torsion.model.params import load_parameters

    rows = [RunRow(run=f"log_r0{k}", gear=10, throttle="wot", line=k + 1) for k in (1, 2)]
    warnings: list[str] = []
    with pytest.raises(TargetError) as err:
        usable_runs(_Ingest(rows, tmp_path), load_parameters(), None, warnings)
    text = str(err.value)
    assert "(2 of 2 skipped)" in text
    assert "line 2 (run 'log_r01'): no load" in text and "line 3 (run 'log_r02'): no load" in text
    assert 'load = "full"' in text and "no gear" not in text
    assert len(warnings) == 2


def test_no_run_at_all_is_said(tmp_path):
    from torsion.calib.errors import TargetError
    from torsion.calib.targets import usable_runs
    from torsion.model.params import load_parameters

    with pytest.raises(TargetError, match="found no acceleration run"):
        usable_runs(_Ingest([], tmp_path), load_parameters(), None, [])


def test_a_missing_or_wrong_campaign_folder_is_named_for_what_it_is(tmp_path):
    from torsion.calib.errors import TargetError
    from torsion.calib.targets import targets_from_campaign
    from torsion.model.params import load_parameters

    with pytest.raises(TargetError, match="nope: no such folder"):
        targets_from_campaign(tmp_path / "nope", load_parameters())
    log = tmp_path / "log.mcap"
    log.write_bytes(b"x")
    with pytest.raises(TargetError, match=r"log\.mcap: a file, not a folder"):
        targets_from_campaign(log, load_parameters())
    with pytest.raises(TargetError, match="not a campaign folder"):
        targets_from_campaign(tmp_path, load_parameters())


def test_the_worst_targets_leave_out_derived_ones():
    """A resonance's critical speed is its frequency again (60 f / order): the fit quality's
    worst targets list the frequency, not both."""
    from torsion.calib.writing import fit_quality

    def row(case, quantity, residual, derived=False):
        return {"case": case, "quantity": quantity, "mode": "clutch", "order": 3.0,
                "location": "", "target": 1.0, "after": 1.0, "unit": "Hz",
                "residual_after": residual, "derived": derived}  # fmt: skip

    rows = [
        row("g08", "frequency", 1.4),
        row("g08", "critical_speed", 1.4, derived=True),
        row("g10", "frequency", -0.9),
        row("g12", "frequency", 0.2),
    ]
    worst = fit_quality(rows, 0.5, {})["worst"]
    assert [(w["case"], w["residual_sigma"]) for w in worst] == [
        ("g08", 1.4), ("g10", -0.9), ("g12", 0.2)
    ]  # fmt: skip
