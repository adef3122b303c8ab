"""Every bad-input case of the issue, on real files made broken in tmp_path."""

from __future__ import annotations

import re
import shutil

import numpy as np
import pytest
from torsion.ingest import canlogs
from torsion.ingest.errors import CorruptFileError, IngestError, MalformedLineError

from torsion import ingest

from .conftest import external_file


def _truck_frames(count: int | None = None):
    log = canlogs.read_candump(external_file("systemscyber/truck_drive_normal.log"))
    frames = log.can_frames
    return frames if count is None else frames.iloc[:count].reset_index(drop=True)


def _write_blf(path, frames, container_bytes=4096):
    import can

    writer = can.BLFWriter(str(path), max_container_size=container_bytes)
    for row in frames.itertuples():
        writer.on_message_received(
            can.Message(
                timestamp=1_600_000_000.0 + row.time_s,
                arbitration_id=row.arbitration_id,
                is_extended_id=row.is_extended,
                data=row.data,
                channel=0,
            )
        )
    writer.stop()


# --- ASC ----------------------------------------------------------------------------------------


def test_asc_error_frames_and_status_lines_are_reported_not_fatal():
    log = ingest.read(external_file("python-can/logfile.asc"))
    text = "\n".join(log.warnings)
    assert "4 error frames" in text  # 2.501000, 2.501010, 2.501020 (CAN) and 30.806898 (CAN FD)
    assert "3 controller status lines" in text
    # data frames: 8 x 18EBFF00, 6F9, 6F8 and the two CAN FD data frames 300 and 4EE
    assert len(log.can_frames) == 12
    assert (log.can_frames.arbitration_id == 0x18EBFF00).sum() == 8


def test_asc_malformed_lines_skipped_with_line_numbers_or_strict_error(tmp_path):
    lines = external_file("python-can/logfile_errorframes.asc").read_text().splitlines()
    # line 14 gets a non-hex identifier (python-can would stop with a bare ValueError),
    # line 15 becomes garbage (python-can would skip it silently)
    lines[13] = "   3.098426 1  18EBFZ00x       Rx d 8 01 A0 0F A6 60 3B D1 40"
    lines[14] = "this is not an ASC line"
    broken = tmp_path / "broken.asc"
    broken.write_text("\n".join(lines) + "\n")
    log = ingest.read(broken)
    warning = next(w for w in log.warnings if "malformed lines skipped" in w)
    assert "2 malformed lines skipped, first at line 14, 15" in warning
    assert str(broken) in warning
    # the 7 data frames of the original file minus those on lines 14 and 15
    assert len(log.can_frames) == 5
    assert any("3 error frames" in w for w in log.warnings)
    with pytest.raises(MalformedLineError, match=r"line 14"):
        ingest.read(broken, strict=True)


def test_asc_dlc_disagreeing_with_data_is_reported(tmp_path):
    lines = external_file("python-can/logfile_errorframes.asc").read_text().splitlines()
    lines[13] = "   3.098426 1  18EBFF00x       Rx d 8 01 A0 0F"  # line 14: DLC 8, 3 bytes
    broken = tmp_path / "short.asc"
    broken.write_text("\n".join(lines) + "\n")
    log = ingest.read(broken)
    assert any("1 frames whose DLC disagrees" in w and "3.098426" in w for w in log.warnings)


# --- candump ------------------------------------------------------------------------------------


def test_candump_malformed_non_monotonic_and_duplicates(tmp_path):
    lines = external_file("systemscyber/truck_drive_normal.log").read_text().splitlines()
    lines[99] = " (000.300000)  can0  18FEF1ZZ   [8]  FF 34 17 FC FF 68 00 CF"  # line 100
    lines[200], lines[201] = lines[201], lines[200]  # lines 201/202 out of time order
    lines.insert(300, lines[299])  # line 301 repeats line 300
    broken = tmp_path / "drive.log"
    broken.write_text("\n".join(lines) + "\n")
    log = ingest.read(broken)
    text = "\n".join(log.warnings)
    assert "1 malformed lines skipped, first at line 100" in text
    assert "1 frames with a timestamp earlier" in text
    assert "1 duplicate frames" in text
    assert len(log.can_frames) == 19957 - 1 + 1
    assert np.all(np.diff(log.can_frames.time_s) >= 0)
    with pytest.raises(MalformedLineError, match="line 100"):
        ingest.read(broken, strict=True)


def test_candump_l_format_real_file():
    log = ingest.read(external_file("pretty_j1939/candump.log"))
    assert log.can_frames.arbitration_id.tolist() == [0x10FDA300, 0x18FEE000, 0x0CF00400]
    assert log.can_frames.time_s.iloc[0] == pytest.approx(1543509533.000838)
    assert log.can_frames.data.iloc[2] == bytes.fromhex("207D87481400F087")


# --- BLF ----------------------------------------------------------------------------------------


def test_blf_truncated_reads_intact_part_and_warns(tmp_path):
    whole = tmp_path / "drive.blf"
    _write_blf(whole, _truck_frames(3000))
    data = whole.read_bytes()
    cut = tmp_path / "cut.blf"
    cut.write_bytes(data[: len(data) * 2 // 3])
    log = ingest.read(cut)
    warning = next(w for w in log.warnings if "truncated at" in w or "truncated after" in w)
    assert str(cut) in warning and "last good timestamp" in warning
    assert f"of {len(data) * 2 // 3}" in warning
    frames = log.can_frames
    assert 1000 < len(frames) < 3000
    # what was read is exactly the start of the original
    original = _truck_frames(len(frames))
    assert frames.arbitration_id.tolist() == original.arbitration_id.tolist()
    assert frames.data.tolist() == original.data.tolist()
    with pytest.raises(CorruptFileError, match="truncated"):
        ingest.read(cut, strict=True)


def test_blf_real_file_truncated(tmp_path):
    real = external_file("python-can/test_CanMessage.blf")
    cut = tmp_path / "cut.blf"
    cut.write_bytes(real.read_bytes()[:300])
    log = ingest.read(cut)
    (warning,) = [w for w in log.warnings if "truncated at byte" in w]
    # issue 14: the time once, in the log's own time base (was printed twice)
    import re

    assert len(re.findall(r"\d+\.\d+ s\b", warning)) == 1, warning


def test_blf_corrupted_compressed_block_names_the_block(tmp_path):
    whole = tmp_path / "drive.blf"
    _write_blf(whole, _truck_frames(3000))
    structure = canlogs._blf_structure(whole)
    offset, size, _ = structure["containers"][2]  # third log container
    data = bytearray(whole.read_bytes())
    middle = offset + size // 2
    data[middle : middle + 16] = bytes(16)
    broken = tmp_path / "broken.blf"
    broken.write_bytes(bytes(data))
    with pytest.raises(CorruptFileError, match=rf"block 3 \(log container at byte {offset}\)"):
        ingest.read(broken)


def test_blf_bad_signature(tmp_path):
    broken = tmp_path / "not.blf"
    broken.write_bytes(b"XXXX" + external_file("python-can/test_CanMessage.blf").read_bytes()[4:])
    with pytest.raises(CorruptFileError, match="LOGG"):
        ingest.read(broken)


# --- MF4 ----------------------------------------------------------------------------------------


def test_mf4_truncated_reads_intact_part_and_warns(tmp_path, idle_mf4):
    data = idle_mf4.read_bytes()
    cut = tmp_path / "cut.MF4"
    cut.write_bytes(data[: len(data) // 2])
    log = ingest.read(cut)
    warning = next(w for w in log.warnings if "truncated at" in w or "truncated after" in w)
    assert "last good timestamp" in warning and str(cut) in warning
    frames = log.can_frames
    whole = ingest.read(idle_mf4).can_frames
    assert 0.3 * len(whole) < len(frames) < 0.7 * len(whole)
    assert frames.data.tolist() == whole.data.iloc[: len(frames)].tolist()
    last = float(warning.split("last good timestamp ")[1].split(" s")[0])
    assert last == pytest.approx(frames.time_s.max(), abs=1e-6)


def test_mf4_corrupted_records_are_an_error_naming_the_byte(tmp_path, idle_mf4):
    data = bytearray(idle_mf4.read_bytes())
    data[1_000_000:1_000_200] = bytes(200)
    broken = tmp_path / "broken.MF4"
    broken.write_bytes(bytes(data))
    with pytest.raises(CorruptFileError, match=r"byte \d+: unknown record ID"):
        ingest.read(broken)


def test_mf4_corrupted_compressed_block_names_the_block(tmp_path, idle_mf4):
    from asammdf import MDF

    compressed = tmp_path / "compressed.mf4"
    MDF(str(idle_mf4)).save(str(compressed), compression=2, overwrite=True)
    from torsion.ingest.mf4 import _data_block_addresses

    size = compressed.stat().st_size
    with open(compressed, "rb") as handle:
        mdf = MDF(str(compressed))
        address = mdf.groups[0].data_group.data_block_addr
        mdf.close()
        blocks = _data_block_addresses(handle, address, size)
    data = bytearray(compressed.read_bytes())
    data[blocks[0] + 200 : blocks[0] + 232] = bytes(32)
    broken = tmp_path / "broken.mf4"
    broken.write_bytes(bytes(data))
    with pytest.raises(CorruptFileError, match=r"compressed data block 1 \(DZ block at byte "):
        ingest.read(broken)


def test_mf4_one_corrupted_block_loses_that_block_not_the_file(tmp_path, idle_mf4):
    """Issue 15: a corrupted compressed data block loses its own records only. The truth: the
    same file intact, whose records are those of the damaged file plus the block's, which
    holds a whole number of fixed-size records (the DZ header's inflated size / record size)."""
    from asammdf import MDF
    from torsion.ingest.mf4 import _DZ_INFO, _block_header, _data_block_addresses

    long = tmp_path / "long.mf4"  # eight copies: four compressed 4 MB data blocks
    MDF.concatenate([str(idle_mf4)] * 8).save(str(long), compression=2, overwrite=True)
    with open(long, "rb") as handle:
        mdf = MDF(str(long))
        group = mdf.groups[0]
        address = group.data_group.data_block_addr
        record = group.channel_group.samples_byte_nr + group.channel_group.invalidation_bytes_nr
        mdf.close()
        blocks = _data_block_addresses(handle, address, long.stat().st_size)
        sizes = []
        for block in blocks:
            assert _block_header(handle, block)[0] == b"##DZ"
            handle.seek(block + 24)
            sizes.append(_DZ_INFO.unpack(handle.read(_DZ_INFO.size))[4])
    assert len(blocks) >= 3
    first = sizes[0] // record  # records before block 2
    count = sizes[1] // record
    data = bytearray(long.read_bytes())
    data[blocks[1] + 500 : blocks[1] + 600] = bytes(range(100))
    broken = tmp_path / "broken.mf4"
    broken.write_bytes(bytes(data))

    whole = ingest.read(long).can_frames
    back = ingest.read(broken)
    frames = back.can_frames
    assert len(frames) == len(whole) - count
    expected = whole.drop(index=range(first, first + count)).reset_index(drop=True)
    assert frames.data.tolist() == expected.data.tolist()
    assert frames.time_s.to_numpy() == pytest.approx(expected.time_s.to_numpy())
    warning = next(w for w in back.warnings if "compressed data block 2" in w)
    assert f"DZ block at byte {blocks[1]}" in warning and f"its {count} records" in warning
    last = float(warning.split("last good timestamp before it ")[1].split(" s")[0])
    assert last == pytest.approx(whole.time_s.iloc[first - 1], abs=1e-6)
    assert long.read_bytes() != data and broken.read_bytes() == bytes(data)  # inputs untouched
    with pytest.raises(CorruptFileError, match=r"compressed data block 2 \(DZ block at byte"):
        ingest.read(broken, strict=True)


# --- MCAP ---------------------------------------------------------------------------------------


def _truck_testlog(tmp_path):
    from torsion.ingest.testlog import write_testlog

    log = ingest.read(external_file("systemscyber/truck_drive_normal.log"))
    path = write_testlog(tmp_path / "drive.mcap", log)
    return log, path


def test_mcap_truncated_recovers_and_warns(tmp_path):
    log, path = _truck_testlog(tmp_path)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    back = ingest.read(cut)
    warning = next(w for w in back.warnings if "truncated after" in w)
    frames = back.can_frames
    assert 0 < len(frames) < len(log.can_frames)
    assert frames.data.tolist() == log.can_frames.data.iloc[: len(frames)].tolist()
    assert f"last good timestamp {frames.time_s.max():.6f} s" in warning


def test_mcap_corrupted_chunk_names_chunk(tmp_path):
    log, path = _truck_testlog(tmp_path)
    data = bytearray(path.read_bytes())
    middle = len(data) // 2
    data[middle : middle + 64] = bytes(range(64))
    broken = tmp_path / "broken.mcap"
    broken.write_bytes(bytes(data))
    # issue 15 pt 4: one bad chunk loses that chunk, not the file
    back = ingest.read(broken)
    warning = next(w for w in back.warnings if re.search(r"chunk \d+ at byte \d+ .* corrupted", w))
    original = log.can_frames.data.tolist()
    got = back.can_frames.data.tolist()
    assert 0 < len(got) < len(original)
    # what was read is the original with one contiguous block (the chunk) left out
    k = next((i for i, (a, b) in enumerate(zip(got, original, strict=False)) if a != b), len(got))
    assert got[k:] == original[k + len(original) - len(got) :]
    # the last good timestamp is the last frame before the lost chunk (MCAP log times in ns)
    before = back.can_frames.time_s.iloc[k - 1]
    last = float(warning.split("last good timestamp before it ")[1].split(" s")[0])
    assert last == pytest.approx(before, abs=1e-6)
    with pytest.raises(CorruptFileError, match=r"chunk \d+ at byte \d+"):
        ingest.read(broken, strict=True)


def test_not_an_mcap_file(tmp_path):
    broken = tmp_path / "x.mcap"
    shutil.copy(external_file("python-can/logfile.asc"), broken)
    with pytest.raises(CorruptFileError, match="not an MCAP file"):
        ingest.read(broken)


def test_unknown_extension(tmp_path):
    path = tmp_path / "x.xyz"
    path.write_text("1")
    with pytest.raises(IngestError, match="unknown log format"):
        ingest.read(path)
