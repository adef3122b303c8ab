"""Which channels carry which engine orders: closed forms of the two limits (issue 14).

Truth: an order o at engine speed n is at o·n/60 Hz, tracked up to 45 % of the channel's rate
(``ingest.tracking.track``); a wheel of N teeth on a shaft turning r× the engine resolves
engine orders up to (N/2)·r.
"""

from __future__ import annotations

import numpy as np
import pytest
from torsion.ingest.orders import order_reach, reach_summary, reach_warning, sample_rate


def test_can_engine_speed_carries_order_3_up_to_900_rpm():
    can = order_reach("engine_speed", 100.0, 2000.0)
    assert can.max_order == pytest.approx(0.45 * 100 * 60 / 2000)  # 1.35
    assert can.max_rpm(3.0) == pytest.approx(900.0)
    warning = reach_warning("drive.log", [can])
    assert warning is not None and "900 rpm" in warning and "pickup or encoder" in warning


def test_pickups_carry_what_their_wheels_resolve():
    gbi = order_reach("gearbox_input", 4096.0, 2000.0, teeth=60, shaft_ratio=1.0)
    assert gbi.max_order == pytest.approx(30.0)  # 60/2 teeth, below the rate's 55.3
    output = order_reach("gearbox_output", 4096.0, 2000.0, teeth=128, shaft_ratio=1 / 13.0)
    assert output.max_order == pytest.approx(64 / 13.0)
    assert output.max_rpm(6.0) == 0.0  # beyond the wheel's resolution at any speed
    assert reach_warning("g10.mcap", [gbi, output]) is None
    line = reach_summary("g10.mcap", [gbi, output])
    assert "gearbox_input 30 (60 teeth), gearbox_output 4.92 (128 teeth)" in line
    assert line.endswith("order 3: every channel")
    can = order_reach("engine_speed (CAN)", 100.0, 2000.0)
    assert reach_summary("d.log", [can]).endswith("order 3: engine_speed (CAN) only below 900 rpm")


def test_sample_rate_of_jittered_messages():
    rng = np.random.default_rng(3)
    t = np.cumsum(0.01 + rng.uniform(-0.002, 0.002, 5000))
    t = np.delete(t, np.arange(100, 200))  # a gap in the log
    assert sample_rate(t) == pytest.approx(100.0, rel=0.02)
    assert sample_rate([1.0]) == 0.0


def test_a_real_can_log_says_its_engine_speed_cannot_carry_order_3(truck_log, tmp_path):
    # second method: EEC1 (PGN 0xF004, engine speed) message interval read straight from the
    # candump text ("(time)  can0  ID  [n]  bytes") by a regular expression, against what
    # ingest reports for the file
    import json
    import re

    from torsion.cli.main import main

    line = re.compile(r"^\s*\(\s*([0-9.]+)\)\s+\S+\s+([0-9A-Fa-f]{8})\s")
    times = []
    for text in truck_log.read_text(encoding="ascii", errors="replace").splitlines():
        m = line.match(text)
        if m and (int(m.group(2), 16) >> 8) & 0x3FFFF == 0xF004:
            times.append(float(m.group(1)))
    rate = 1.0 / float(np.median(np.diff(times)))
    assert main(["ingest", str(truck_log), "--out", str(tmp_path / "out"), "--quiet"]) == 0
    summary = json.loads((tmp_path / "out" / "summary.json").read_text(encoding="utf-8"))
    (reach,) = summary["files"][0]["order_reach"]
    assert reach["channel"] == "engine_speed (CAN)"
    assert reach["rate_hz"] == pytest.approx(rate, rel=1e-6)
    assert reach["order_3_up_to_rpm"] == pytest.approx(0.45 * rate * 60 / 3, abs=0.06)
    top = summary["files"][0]["ranges"]["engine_speed [rpm]"][1]
    assert reach["top_rpm"] == pytest.approx(top)
    assert any("no speed channel carries engine order 3" in w for w in summary["warnings"])


def test_a_single_sample_has_no_rate_and_says_so():
    # a log holding one engine-speed value (the real pretty_j1939 candump holds one EEC1 frame)
    one = order_reach("engine_speed (CAN)", sample_rate([12.5]), 649.0)
    warning = reach_warning("candump.log", [one])
    assert warning is not None
    best = "best: engine_speed (CAN), fewer than two distinct time stamps: no sample rate"
    assert best in warning
    assert "0 Hz" not in warning
    assert "engine_speed (CAN) 0 (no sample rate)" in reach_summary("candump.log", [one])


def test_an_engine_that_did_not_run_has_no_order_reach():
    # below RUNNING_MIN_RPM (100 rpm) the order limit 0.45 f_s 60 / n has no meaning (n -> 0)
    stopped = order_reach("engine_speed (CAN)", 10.0, 0.0)
    assert stopped.to_dict()["max_order"] is None
    line = reach_summary("tp.MF4", [stopped])
    assert line == "tp.MF4: the engine did not run (top engine speed 0 rpm, below 100 rpm): " + (
        "no order reach"
    )
    assert reach_warning("tp.MF4", [stopped]) is None
    cranking = order_reach("engine_speed (CAN)", 10.0, 150.0)  # a starter's speed: a reach
    assert cranking.max_order == pytest.approx(0.45 * 10 * 60 / 150)


def test_a_real_log_of_a_stopped_engine_says_so(tp_mf4, tmp_path, capsys):
    # the CSS Electronics transport-protocol MF4 holds EEC1 at 10 Hz with 0 rpm throughout
    import json

    from torsion.cli.main import main

    assert main(["ingest", str(tp_mf4), "--out", str(tmp_path / "out")]) == 0
    assert "the engine did not run (top engine speed 0 rpm" in capsys.readouterr().err
    summary = json.loads((tmp_path / "out" / "summary.json").read_text(encoding="utf-8"))
    (reach,) = summary["files"][0]["order_reach"]
    assert summary["files"][0]["ranges"]["engine_speed [rpm]"] == [0.0, 0.0]
    assert reach["top_rpm"] == 0.0 and reach["max_order"] is None
