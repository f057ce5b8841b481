"""Segment persistence: round trip, rotation, release, and recovery from damaged tails."""

from __future__ import annotations

from pathlib import Path

import pytest

from dqpid.errors import ReplayError
from dqpid.schemas.examples import example_transition
from dqpid.schemas.messages import GainCommand, encode_message
from dqpid.services.replay.segments import (
    MAGIC,
    SegmentLog,
    encode_record,
    frame,
    read_segment,
)


def write(directory: Path, count: int, *, start: int = 0, segment_bytes: int = 1 << 20,
          ) -> SegmentLog:
    log = SegmentLog(directory, "r1", segment_bytes=segment_bytes)
    log.recover()
    for seq in range(start, start + count):
        log.append(example_transition(seq=seq))
    log.close()
    return log


def seqs(directory: Path) -> list[tuple[int, int]]:
    """(ordinal, seq) of everything a fresh log recovers."""
    return [(k, t.seq) for k, t in SegmentLog(directory, "r1").recover().records]


def segment_files(directory: Path) -> list[str]:
    return sorted(p.name for p in directory.glob("*.seg"))


def test_round_trip_keeps_every_record_and_its_ordinal(tmp_path: Path) -> None:
    write(tmp_path, 5)
    log = SegmentLog(tmp_path, "r1")
    found = log.recover()
    assert [(k, t) for k, t in found.records] == [(i, example_transition(seq=i)) for i in range(5)]
    assert found.messages == [] and found.truncated_bytes == 0
    assert log.next_ordinal == 5 and log.durable == 5
    log.close()


def test_appends_after_a_restart_continue_the_ordinals(tmp_path: Path) -> None:
    write(tmp_path, 3)
    write(tmp_path, 2, start=3)
    assert seqs(tmp_path) == [(0, 0), (1, 1), (2, 2), (3, 3), (4, 4)]
    assert segment_files(tmp_path) == ["r1-000000000000.seg", "r1-000000000003.seg"]


def test_other_runs_in_the_directory_are_left_alone(tmp_path: Path) -> None:
    write(tmp_path, 2)
    other = SegmentLog(tmp_path, "r2")
    assert other.recover().records == []
    other.close()
    assert seqs(tmp_path) == [(0, 0), (1, 1)]


def test_rotation_and_release_of_segments_nothing_refers_to(tmp_path: Path) -> None:
    size = len(encode_record(example_transition()))
    log = SegmentLog(tmp_path, "r1", segment_bytes=len(MAGIC) + 2 * size)  # two per file
    log.recover()
    for seq in range(7):
        log.append(example_transition(seq=seq))
    log.sync()
    assert segment_files(tmp_path) == [f"r1-{k:012d}.seg" for k in (0, 2, 4, 6)]
    assert log.release(oldest_key=3) == [tmp_path / "r1-000000000000.seg"]  # holds 0, 1
    assert log.release(oldest_key=None) == [tmp_path / f"r1-{k:012d}.seg" for k in (2, 4)]
    assert segment_files(tmp_path) == ["r1-000000000006.seg"]  # the open one stays
    log.close()
    assert seqs(tmp_path) == [(6, 6)]


def _cut(path: Path, n: int) -> None:
    data = path.read_bytes()
    path.write_bytes(data[:-n])


def test_a_torn_tail_is_cut_back_to_the_last_good_record(tmp_path: Path) -> None:
    write(tmp_path, 3)
    seg = tmp_path / "r1-000000000000.seg"
    good = seg.stat().st_size - len(encode_record(example_transition(seq=2)))
    _cut(seg, 5)
    log = SegmentLog(tmp_path, "r1")
    found = log.recover()
    assert [k for k, _ in found.records] == [0, 1]
    assert len(found.messages) == 1 and "torn record at byte" in found.messages[0]
    assert "2 kept" in found.messages[0]
    third = len(encode_record(example_transition(seq=2)))
    assert seg.stat().st_size == good and found.truncated_bytes == third - 5
    log.append(example_transition(seq=2))  # the lost record's ordinal is used again
    log.close()
    assert seqs(tmp_path) == [(0, 0), (1, 1), (2, 2)]


def test_a_flipped_bit_is_caught_by_the_checksum(tmp_path: Path) -> None:
    write(tmp_path, 4)
    seg = tmp_path / "r1-000000000000.seg"
    data = bytearray(seg.read_bytes())
    third = len(MAGIC) + 2 * len(encode_record(example_transition()))
    data[third + 12] ^= 0x01  # inside the third record's payload
    seg.write_bytes(bytes(data))
    found = SegmentLog(tmp_path, "r1").recover()
    assert [k for k, _ in found.records] == [0, 1]
    assert f"checksum mismatch in the record at byte {third}" in found.messages[0]
    assert seg.stat().st_size == third


def test_a_damaged_length_is_caught_too(tmp_path: Path) -> None:
    write(tmp_path, 2)
    seg = tmp_path / "r1-000000000000.seg"
    data = bytearray(seg.read_bytes())
    data[len(MAGIC)] ^= 0x02  # the first record's length: shorter by 2, CRC covers it
    seg.write_bytes(bytes(data))
    found = SegmentLog(tmp_path, "r1").recover()
    assert found.records == [] and "checksum mismatch" in found.messages[0]
    assert seg.read_bytes() == MAGIC


def test_a_torn_file_header_starts_the_file_over(tmp_path: Path) -> None:
    (tmp_path / "r1-000000000000.seg").write_bytes(MAGIC[:3])
    log = SegmentLog(tmp_path, "r1")
    found = log.recover()
    assert found.records == [] and "torn file header (3 bytes)" in found.messages[0]
    log.append(example_transition(seq=0))
    log.close()
    assert seqs(tmp_path) == [(0, 0)]
    assert segment_files(tmp_path) == ["r1-000000000000.seg"]


def test_an_intact_record_of_another_type_is_skipped_not_cut(tmp_path: Path) -> None:
    seg = tmp_path / "r1-000000000000.seg"
    other = encode_message(GainCommand(agent_id="a1", plant_id="p1", step=0, gains=(), t_ns=0))
    seg.write_bytes(MAGIC + encode_record(example_transition(seq=0)) + frame(other)
                    + encode_record(example_transition(seq=2)))
    log = SegmentLog(tmp_path, "r1")
    found = log.recover()
    assert [(k, t.seq) for k, t in found.records] == [(0, 0), (2, 2)]
    assert found.undecodable == 1 and found.messages == []
    assert log.next_ordinal == 3
    log.close()


def test_a_file_with_our_name_but_not_our_format_is_an_error(tmp_path: Path) -> None:
    (tmp_path / "r1-000000000000.seg").write_bytes(b"something else entirely")
    with pytest.raises(ReplayError, match="not a replay segment"):
        SegmentLog(tmp_path, "r1").recover()
    with pytest.raises(ReplayError, match="expected header"):
        read_segment(tmp_path / "r1-000000000000.seg")


def test_append_before_recover_is_an_error(tmp_path: Path) -> None:
    log = SegmentLog(tmp_path, "r1")
    with pytest.raises(ReplayError, match="recover"):
        log.append(example_transition())
