"""pipeline.mcapscan: what still reads in a damaged MCAP, and exactly what does not.

The damage is placed with the `mcap` package's own reader (chunk offsets from the summary), so
the scanner is checked against an independent view of the file.
"""

from __future__ import annotations

import struct
from pathlib import Path

import pytest
from mcap.reader import make_reader

from benchmarks.reliability import damaged_bags
from pipeline.mcapscan import NotMcap, scan_mcap

TOTAL = 2336  # messages of damaged_bags' survey


@pytest.fixture(scope="module")
def jazzy(tmp_path_factory: pytest.TempPathFactory) -> bytes:
    bag = damaged_bags.jazzy_mcap_survey(tmp_path_factory.mktemp("scan") / "jazzy")
    return next(bag.glob("*.mcap")).read_bytes()


def chunk_indexes(data: bytes, tmp_path: Path) -> list:
    f = tmp_path / "x.mcap"
    f.write_bytes(data)
    with f.open("rb") as fh:
        summary = make_reader(fh).get_summary()
        assert summary is not None
        return sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)


def test_a_healthy_file_reads_whole_and_has_no_damage(jazzy: bytes) -> None:
    scan = scan_mcap(jazzy)
    assert scan.damage == [] and scan.lost == 0
    assert len(scan.messages) == TOTAL and len(scan.channels) == 6 and len(scan.schemas) == 6
    assert scan.metadata["rosbag2"]["ROS_DISTRO"] == "jazzy"


def test_a_crash_leaves_no_summary_and_all_complete_before_it_reads(jazzy: bytes, tmp_path: Path) -> None:
    chunks = chunk_indexes(jazzy, tmp_path)
    third = chunks[3]
    cut = third.chunk_start_offset + third.chunk_length // 2  # in the middle of the fourth chunk
    scan = scan_mcap(jazzy[:cut])
    assert any("no summary and footer" in d for d in scan.damage)
    assert any(f"records unreadable from byte {third.chunk_start_offset}" in d for d in scan.damage)
    expected = sum(_chunk_count(jazzy, c) for c in chunks[:3])
    assert len(scan.messages) == expected


def _chunk_count(data: bytes, index) -> int:
    """Messages of one chunk, from the message index records that follow it."""
    count = 0
    for _cid, offset in index.message_index_offsets.items():
        (n,) = struct.unpack_from("<I", data, offset + 1 + 8 + 2)
        count += n // 16
    return count


def test_a_broken_record_length_is_bridged_by_the_chunk_index(jazzy: bytes, tmp_path: Path) -> None:
    chunks = chunk_indexes(jazzy, tmp_path)
    hit = chunks[2]
    data = bytearray(jazzy)
    struct.pack_into("<Q", data, hit.chunk_start_offset + 1, 2**62)  # the chunk's length field
    scan = scan_mcap(bytes(data))
    assert any(f"records unreadable from byte {hit.chunk_start_offset}" in d for d in scan.damage)
    assert len(scan.messages) == TOTAL - _chunk_count(jazzy, hit)  # every later chunk found again


def test_a_corrupt_chunk_is_lost_alone_and_counted(jazzy: bytes, tmp_path: Path) -> None:
    chunks = chunk_indexes(jazzy, tmp_path)
    hit = chunks[1]
    data = bytearray(jazzy)
    data[hit.chunk_start_offset + hit.chunk_length - 10] ^= 0xFF  # inside its compressed records
    scan = scan_mcap(bytes(data))
    assert "1 chunk(s) unreadable (checksum or decoding failed)" in scan.damage
    assert scan.lost == _chunk_count(jazzy, hit)
    assert len(scan.messages) + scan.lost == TOTAL


def test_a_message_index_that_lies_is_damage(jazzy: bytes, tmp_path: Path) -> None:
    index = chunk_indexes(jazzy, tmp_path)[0]
    offset = next(iter(index.message_index_offsets.values()))
    data = bytearray(jazzy)
    struct.pack_into("<Q", data, offset + 1 + 8 + 2 + 4 + 8, 999_999)  # the first entry's offset
    scan = scan_mcap(bytes(data))
    assert "1 message index record(s) that do not match their chunk" in scan.damage
    assert len(scan.messages) == TOTAL


def test_a_damaged_summary_is_found_and_the_data_still_reads(jazzy: bytes) -> None:
    data = bytearray(jazzy)
    data[-60] ^= 0x01  # in the summary offsets, before the footer
    scan = scan_mcap(bytes(data))
    assert "the summary's CRC does not match" in scan.damage and len(scan.messages) == TOTAL


def test_not_an_mcap_at_all() -> None:
    with pytest.raises(NotMcap):
        scan_mcap(b"just some bytes that are not a bag")
    with pytest.raises(NotMcap):
        scan_mcap(b"")
