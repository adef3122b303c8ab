"""MF4 bus frames in bulk (issue 29): the same data bytes and channels as the per-frame loop the
reader had, on the real CANedge logs."""

from __future__ import annotations

import numpy as np
import pytest
from torsion.ingest import mf4

from .conftest import external_file


def _per_frame(mdf, index):
    """The former per-frame loop of ingest.mf4._bus_frames: (data bytes, channels)."""
    names = {channel.name for channel in mdf.groups[index].channels}

    def samples(name):
        return np.asarray(mdf.get(name, group=index, samples_only=True)[0])

    dlc = samples("CAN_DataFrame.DLC").astype(np.int64)
    if "CAN_DataFrame.DataLength" in names:
        length = samples("CAN_DataFrame.DataLength").astype(np.int64)
    else:
        length = dlc
    payload = samples("CAN_DataFrame.DataBytes")
    bus = samples("CAN_DataFrame.BusChannel")
    count = min(len(np.asarray(mdf.get_master(index))), len(dlc), len(length), len(payload))
    payload = payload.astype(np.uint8, copy=False)
    data = [payload[i, : length[i]].tobytes() for i in range(count)]
    return data, [str(c) for c in bus[:count]]


@pytest.mark.parametrize(
    "relative",
    ["css-electronics/truck_idle_j1939.MF4", "css-electronics/j1939_transport_protocol.MF4"],
)
def test_bus_frames_as_the_per_frame_loop(relative):
    asammdf = pytest.importorskip("asammdf")
    mdf = asammdf.MDF(external_file(relative))
    groups = [
        i for i, g in enumerate(mdf.groups) if "CAN_DataFrame.ID" in [c.name for c in g.channels]
    ]
    assert groups
    for index in groups:
        frames = mf4._bus_frames(mdf, index)
        data, channels = _per_frame(mdf, index)
        assert len(data) > 1000
        assert frames["data"] == data
        assert all(type(d) is bytes for d in frames["data"])
        assert frames["channel"] == channels
