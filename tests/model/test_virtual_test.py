"""The virtual test chain's streamed writers and the test log's raw payload.

Truths: the whole-run writers (write_simulation_csv / write_simulation_testlog of a full
SimulationResult) for the same run, sample for sample; the pickup law applied to the whole angle
record; a format-version-1 (JSON payload) file written by the JSON writer, read back exactly.
"""

from __future__ import annotations

import numpy as np
import pytest
from torsion.ingest.testlog import read_testlog, write_testlog
from torsion.ingest.types import EdgeChannel, SampledChannel, TestLog
from torsion.model.nonlinear import Scenario, Simulator
from torsion.model.params import ParameterSet
from torsion.model.sensors import DEFAULT_TEETH, pickup_signal

from torsion.workflow.virtual_test import (
    _PulseStream,
    stream_simulation,
    write_simulation_csv,
    write_simulation_testlog,
)


@pytest.fixture(scope="module")
def sim():
    return Simulator(ParameterSet.preset().with_load("full"), 10)


def test_pulse_stream_equals_the_whole_record():
    rng = np.random.default_rng(1)
    angle = np.cumsum(rng.uniform(0.01, 0.02, 5000))
    whole = pickup_signal(angle, 51200.0, 60)
    stream = _PulseStream(51200.0, 60)
    pieces = [stream.feed(angle[a:b]) for a, b in ((0, 1), (1, 2), (2, 1000), (1000, 4999))]
    pieces.append(stream.feed(angle[4999:], final=True))
    assert np.array_equal(np.concatenate(pieces), whole)


def test_streamed_csv_and_test_log_equal_the_whole_run(tmp_path, sim):
    scenario = Scenario(end_rpm=760.0)
    places = [p for p in DEFAULT_TEETH if p in sim.net.places]
    record = [sim.net.inertias[sim.net.places[p]].name for p in places]
    whole = sim.run(scenario, record_angles=record)
    write_simulation_csv(tmp_path / "whole.csv", whole)
    write_simulation_testlog(tmp_path / "whole.mcap", whole, sim.params, pulses=True)
    summary = stream_simulation(tmp_path / "s.csv", sim, scenario, sim.params)
    assert summary.time_s[-1] == whole.time_s[-1]
    assert (tmp_path / "s.csv").read_text() == (tmp_path / "whole.csv").read_text()
    stream_simulation(tmp_path / "s.mcap", sim, scenario, sim.params, pulses=True)
    a, b = read_testlog(tmp_path / "s.mcap"), read_testlog(tmp_path / "whole.mcap")
    assert set(a.channels) == set(b.channels)
    for name, channel in b.channels.items():
        assert a.channels[name].rate_hz == channel.rate_hz, name
        assert a.channels[name].meta == channel.meta, name
        np.testing.assert_array_equal(a.channels[name].data, channel.data, err_msg=name)
    assert a.metadata == b.metadata
    assert b.channels["flywheel"].rate_hz == 51200.0  # from the dense output, not the step


def test_json_payload_of_format_version_1_is_still_read(tmp_path):
    data = np.sin(np.arange(70000) * 0.01).astype(np.float32)  # two chunks
    log = TestLog(
        source="x",
        channels={"flywheel": SampledChannel("flywheel", "V", 0.5, 51200.0, data, {"teeth": 60})},
        edges={"rear_axle": EdgeChannel("rear_axle", np.linspace(0, 1, 40000), {"teeth": 40})},
        metadata={"gear": 10},
    )
    for payload in ("json", "raw"):
        path = write_testlog(tmp_path / f"{payload}.mcap", log, payload=payload)
        back = read_testlog(path)
        assert np.array_equal(back.channels["flywheel"].data, data)
        assert back.channels["flywheel"].start_s == 0.5
        assert back.channels["flywheel"].meta == {"teeth": 60}
        assert np.array_equal(
            back.edges["rear_axle"].edge_times_s, log.edges["rear_axle"].edge_times_s
        )
        assert back.metadata == {"gear": 10}
    # the raw file is the smaller one: no base64 (4/3) and no JSON around the samples
    assert (tmp_path / "raw.mcap").stat().st_size < (tmp_path / "json.mcap").stat().st_size
