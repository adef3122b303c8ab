"""J1939 decoding against the known content of real truck logs and hand-decoded bytes."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from torsion.ingest import j1939
from torsion.ingest.runs import gear_shifts

from .conftest import external_file


def test_pgn_from_id_pdu1_and_pdu2():
    # PDU2 (PF >= 240): PS is part of the PGN; EEC1 from source 0x00 and from 0x31
    assert j1939.pgn_from_id(0x0CF00400) == 61444
    assert j1939.pgn_from_id(0x0CF00431) == 61444
    # PDU1 (PF < 240): PS is a destination address; TP.DT to global 0xFF
    assert j1939.pgn_from_id(0x1CEBFF00) == 60160
    assert j1939.pgn_from_id(0x18EA0017) == 59904


def test_truck_drive_gear_sequence_and_shift_times(truck_signals):
    _, signals = truck_signals
    shifts = gear_shifts(signals)
    # ETC2 frames 0x18F00503 in the log: byte 4 = 0x7F, 0x80, 0x81 (gear = byte - 125)
    assert shifts["from_gear"].tolist() == [2, 3]
    assert shifts["to_gear"].tolist() == [3, 4]
    np.testing.assert_allclose(shifts["time_s"], [5.890849, 10.190923], atol=0.1)


def test_truck_drive_speed_ranges(truck_signals):
    _, signals = truck_signals
    engine = signals.loc[signals.role == "engine_speed", "value"]
    vehicle = signals.loc[(signals.role == "vehicle_speed"), "value"].dropna()
    # EEC1 bytes 4-5 extremes in the log: 0x23DA (1147.25 rpm) and 0x37D1 (1786.125 rpm)
    assert engine.min() == pytest.approx(1147.25)
    assert engine.max() == pytest.approx(1786.125)
    # CCVS1 bytes 2-3 from source 0x00: 0x1734 (23.203 km/h) to 0x36E8 (54.906 km/h)
    assert vehicle.min() == pytest.approx(0x1734 / 256)
    assert vehicle.max() == pytest.approx(0x36E8 / 256)


def test_second_source_not_available_values_are_missing(truck_signals):
    log, signals = truck_signals
    # 0x0CF00331 (EEC2 from source 0x31) sends FF bytes: pedal not available, not 102 %
    frames = log.can_frames
    sent = int((frames.arbitration_id == 0x0CF00331).sum())
    pedal_31 = signals[(signals.role == "pedal") & (signals.source_address == 0x31)]
    assert sent == 600
    assert len(pedal_31) == sent
    assert pedal_31["value"].isna().all()
    vehicle_31 = signals[(signals.role == "vehicle_speed") & (signals.source_address == 0x31)]
    assert len(vehicle_31) == 300 and vehicle_31["value"].isna().all()
    # the pedal of source 0x00 is present and within 0..100 %
    pedal_00 = signals[(signals.role == "pedal") & (signals.source_address == 0)]["value"]
    assert pedal_00.notna().all() and pedal_00.between(0, 100).all()


def test_table_columns_and_roles(truck_signals):
    _, signals = truck_signals
    assert list(signals.columns) == list(j1939.SIGNAL_COLUMNS)
    roles = signals.drop_duplicates("spn").set_index("spn")["role"]
    assert roles[190] == "engine_speed" and roles[523] == "gear" and roles[84] == "vehicle_speed"
    assert roles[91] == "pedal" and roles[513] == "engine_torque"
    assert roles[524] == ""  # selected gear: decoded, but not a workbench role


def test_idle_mf4_with_the_dbc_beside_it(idle_mf4):
    from torsion.ingest.mf4 import read_mf4

    log = read_mf4(idle_mf4)
    dbc = external_file("css-electronics/CSS-Electronics-SAE-J1939-DEMO.dbc")
    signals = j1939.decode(log.can_frames, dbc)
    engine = signals[signals.role == "engine_speed"]["value"]
    # 127 s of idling: 12,719 EEC1 frames, 646.5 ... 653.75 rpm, median 650 rpm
    assert len(engine) == 12719
    assert engine.median() == pytest.approx(650.0, abs=0.5)
    assert engine.min() >= 646.0 and engine.max() <= 654.0


def test_transport_protocol_reassembly(tp_mf4):
    from torsion.ingest.mf4 import read_mf4

    log = read_mf4(tp_mf4)
    dbc = external_file("css-electronics/tp_j1939.dbc")
    warnings: list[str] = []
    signals = j1939.decode(log.can_frames, dbc, warnings=warnings)
    point5 = signals[signals.signal == "EngineSpeedAtPoint5"].reset_index(drop=True)
    # 13 BAM sessions announce PGN 0xFEE3 (EC1, 28 bytes in 4 packets); 3 more carry 0xFEEC.
    assert len(point5) == 13
    assert (point5.pgn == 0xFEE3).all()
    # first session at 2.7356 s: packet 2 = 02 0F A7 4A 20 DD F4 30, so payload bytes 12-13 are
    # F4 30 -> 0x30F4 * 0.125 rpm = 1566.5 rpm, completed with packet 4 at 2.9357 s
    assert point5.loc[0, "value"] == pytest.approx(0x30F4 * 0.125)
    assert point5.loc[0, "time_s"] == pytest.approx(2.9357, abs=1e-3)
    # the session at 170.40 s: packet 2 = 02 0F AF D0 20 EF 00 32 -> 0x3200 * 0.125 = 1600 rpm
    assert 1600.0 in point5["value"].tolist()
    assert warnings == []


def _frames(rows):
    return pd.DataFrame(
        {
            "time_s": [r[0] for r in rows],
            "arbitration_id": [r[1] for r in rows],
            "is_extended": True,
            "dlc": [len(r[2]) for r in rows],
            "data": [bytes(r[2]) for r in rows],
            "channel": "can0",
        }
    )


def test_not_available_and_error_codes_are_nan():
    frames = _frames(
        [
            (0.0, 0x0CF00300, [0xFF, 0xFF, 0, 0, 0, 0, 0, 0]),  # pedal byte 0xFF: not available
            (0.1, 0x0CF00300, [0xFF, 0xFE, 0, 0, 0, 0, 0, 0]),  # 0xFE: error
            (0.2, 0x0CF00300, [0xFF, 250, 0, 0, 0, 0, 0, 0]),  # 250 * 0.4 = 100 %
            (0.3, 0x0CF00400, [0, 0, 0, 0x00, 0xFF, 0, 0, 0]),  # engine speed 0xFF00: n/a
            (0.4, 0x0CF004AB, [0, 0, 0, 0x40, 0x1F, 0, 0, 0]),  # 0x1F40 * 0.125 = 1000 rpm
        ]
    )
    signals = j1939.decode(frames)
    pedal = signals[signals.spn == 91]["value"].tolist()
    assert np.isnan(pedal[0]) and np.isnan(pedal[1]) and pedal[2] == pytest.approx(100.0)
    engine = signals[signals.spn == 190]
    assert np.isnan(engine["value"].iloc[0])
    assert engine["value"].iloc[1] == pytest.approx(1000.0)
    assert engine["source_address"].tolist() == [0x00, 0xAB]


def test_short_frame_signals_are_missing():
    # a 4-byte EEC1 frame cannot carry engine speed (bytes 4-5)
    frames = _frames([(0.0, 0x0CF00400, [0, 0, 125, 0x40])])
    signals = j1939.decode(frames)
    assert np.isnan(signals[signals.spn == 190]["value"].iloc[0])
    assert signals[signals.spn == 513]["value"].iloc[0] == pytest.approx(0.0)


def test_user_dbc_without_spn_attributes_gets_roles_by_layout(tmp_path):
    dbc = tmp_path / "user.dbc"
    dbc.write_text(
        'VERSION ""\n\nBS_:\n\nBU_:\n\n'
        "BO_ 2364540158 MotorData: 8 Vector__XXX\n"
        ' SG_ RevolutionsPerMinute : 24|16@1+ (0.125,0) [0|8031.875] "rpm" Vector__XXX\n'
    )
    frames = _frames([(0.0, 0x0CF00400, [0, 0, 0, 0x40, 0x1F, 0, 0, 0])])
    signals = j1939.decode(frames, dbc)
    assert signals["signal"].tolist() == ["RevolutionsPerMinute"]
    assert signals["spn"].tolist() == [190]
    assert signals["role"].tolist() == ["engine_speed"]


def test_broken_transport_session_is_reported():
    # BAM announces 3 packets of PGN 0xFEE3; packet 2 is lost
    frames = _frames(
        [
            (0.00, 0x1CECFF00, [0x20, 20, 0, 3, 0xFF, 0xE3, 0xFE, 0x00]),
            (0.05, 0x1CEBFF00, [1, 1, 2, 3, 4, 5, 6, 7]),
            (0.10, 0x1CEBFF00, [3, 1, 2, 3, 4, 5, 6, 7]),
            (0.15, 0x1CEBFF01, [1, 1, 2, 3, 4, 5, 6, 7]),  # source 0x01 announced nothing
        ]
    )
    messages, warnings = j1939.reassemble_transport(frames, "x.log")
    assert messages == []
    assert any("TP.DT packets without a TP.CM" in w for w in warnings)
    assert any("sequence" in w or "incomplete" in w for w in warnings)
