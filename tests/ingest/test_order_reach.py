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
    assert "gearbox_input (60-tooth wheel, 4096 Hz): up to order 30, order 3 throughout" in line


def test_sample_rate_of_jittered_messages():
    rng = np.random.default_rng(3)
    t = np.cumsum(0.01 + rng.uniform(-0.002, 0.002, 5000))
    t = np.delete(t, np.arange(100, 200))  # a gap in the log
    assert sample_rate(t) == pytest.approx(100.0, rel=0.02)
    assert sample_rate([1.0]) == 0.0
