"""Append-only persistence of the replay memory: segment files of checksummed records.

Layout: `DIR/<run>-<first>.seg`, `first` the ordinal (12 digits) of the file's first record.
A file starts with `MAGIC`, then records `[u32 length][u32 crc][payload]` (little-endian), the
payload the msgpack of one wire Transition and the crc the CRC32 of the length bytes and the
payload (so a damaged length is caught too). Ordinals number every record of the run appended
in this directory; a record's ordinal is its file's `first` plus its position in the file, so
the store can use it as the transition's key.

Invariants:
- Records are only appended. A file is rewritten only by cutting it at its last good record
  during recovery, which reports what it cut.
- `sync()` flushes and fsyncs: every record appended before the last sync survives a kill -9
  or a power loss. The service syncs at least every flush interval and on stop.
- `recover()` reads the segments in ordinal order and keeps every record whose length and CRC
  check. At the first bad record (torn write, flipped bits) it truncates that file there and
  goes on with the next file. A record that checks but does not decode as a Transition (a
  schema it cannot read) is skipped and counted, not cut: the bytes are intact.
- `release(oldest_key)` deletes closed segments none of whose records the store still holds.
"""

from __future__ import annotations

import logging
import os
import re
import struct
import zlib
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from dqpid.errors import MessageError, ReplayError
from dqpid.schemas.messages import MAX_MESSAGE_BYTES, Transition, decode_message, encode_message

log = logging.getLogger(__name__)

MAGIC = b"DQPIDRS1"  # DQPID replay segment, format 1
_HEADER = struct.Struct("<II")  # payload length, crc32(length bytes + payload)
_NAME = re.compile(r"(?P<run>.+)-(?P<first>\d{12})\.seg")


def frame(payload: bytes) -> bytes:
    """One record: header (length, CRC) and payload."""
    length = struct.pack("<I", len(payload))
    return _HEADER.pack(len(payload), zlib.crc32(length + payload)) + payload


def encode_record(t: Transition) -> bytes:
    return frame(encode_message(t))


@dataclass
class SegmentRead:
    """What reading one segment file found."""

    records: list[tuple[int, Transition]] = field(default_factory=list)  # (position, record)
    count: int = 0  # intact records, decodable or not (positions 0..count-1)
    good_end: int = len(MAGIC)  # offset just after the last good record
    problem: str = ""  # why reading stopped before the end ("" if it did not)
    undecodable: int = 0


def _next_record(data: bytes, offset: int) -> tuple[bytes | None, str]:
    """The payload at `offset` (None and why if the record there is bad or torn)."""
    if offset + _HEADER.size > len(data):
        return None, f"torn record header at byte {offset}"
    length, crc = _HEADER.unpack_from(data, offset)
    if length > MAX_MESSAGE_BYTES:
        return None, f"record length {length} > {MAX_MESSAGE_BYTES} at byte {offset}"
    start = offset + _HEADER.size
    if start + length > len(data):
        return None, f"torn record at byte {offset}: {length} bytes promised, " \
                     f"{len(data) - start} present"
    payload = data[start:start + length]
    if zlib.crc32(data[offset:offset + 4] + payload) != crc:
        return None, f"checksum mismatch in the record at byte {offset}"
    return payload, ""


def read_segment(path: Path) -> SegmentRead:
    """Every good record of one file, up to the first bad one (ReplayError if not ours)."""
    data = path.read_bytes()
    found = SegmentRead()
    if len(data) < len(MAGIC):
        found.good_end, found.problem = 0, f"torn file header ({len(data)} bytes)"
        return found
    if data[:len(MAGIC)] != MAGIC:
        raise ReplayError(f"{path}: not a replay segment (expected header {MAGIC!r}, "
                           f"found {data[:len(MAGIC)]!r})")
    offset = len(MAGIC)
    while offset < len(data):
        payload, problem = _next_record(data, offset)
        if payload is None:
            found.problem = problem
            break
        try:
            found.records.append((found.count, decode_message(payload, Transition)))
        except MessageError as exc:
            found.undecodable += 1
            log.warning("%s: skipping an intact record that is not a Transition: %s", path, exc)
        found.count += 1
        offset += _HEADER.size + len(payload)
        found.good_end = offset
    return found


@dataclass(frozen=True)
class Recovery:
    """What `SegmentLog.recover` brought back."""

    records: list[tuple[int, Transition]]  # (ordinal, transition) in ordinal order
    messages: list[str]  # one line per truncated file
    truncated_bytes: int
    undecodable: int


@dataclass
class _Segment:
    path: Path
    first: int
    count: int


class SegmentLog:
    """The append-only record log of one run in one directory; call `recover()` first."""

    def __init__(self, directory: Path, run: str, *, segment_bytes: int = 16 * 1024 * 1024,
                 ) -> None:
        self.directory = Path(directory)
        self.run = run
        self.segment_bytes = segment_bytes
        self._segments: list[_Segment] = []
        self._file: IO[bytes] | None = None  # the segment appends go to, opened by the first
        # Bytes in that file, tracked here: BufferedWriter.tell() costs a seek per record.
        self._size = 0
        self._recovered = False
        self._next = 0
        self._durable = 0  # ordinal below which every record is on disk
        self.directory.mkdir(parents=True, exist_ok=True)

    @property
    def next_ordinal(self) -> int:
        return self._next

    @property
    def durable(self) -> int:
        """Ordinal below which every record has been fsynced."""
        return self._durable

    def _existing(self) -> list[_Segment]:
        found = []
        for p in self.directory.iterdir():
            m = _NAME.fullmatch(p.name)
            if m and m["run"] == self.run and p.is_file():
                found.append(_Segment(p, int(m["first"]), 0))
        return sorted(found, key=lambda s: s.first)

    def recover(self) -> Recovery:
        """Read back every good record and cut bad tails (appends then go to a new segment)."""
        if self._recovered:
            raise ReplayError("recover() runs once, before the first append")
        self._recovered = True
        records: list[tuple[int, Transition]] = []
        messages: list[str] = []
        cut = undecodable = 0
        for seg in self._existing():
            read = read_segment(seg.path)
            size = seg.path.stat().st_size
            if read.problem:
                self._truncate(seg.path, read.good_end)
                cut += size - read.good_end
                messages.append(f"{seg.path.name}: {read.problem}; truncated to its last good "
                                f"record ({read.count} kept, {size - read.good_end} bytes cut)")
            records.extend((seg.first + i, t) for i, t in read.records)
            undecodable += read.undecodable
            seg.count = read.count
            self._segments.append(seg)
            self._next = max(self._next, seg.first + seg.count)
        self._durable = self._next
        return Recovery(records, messages, cut, undecodable)

    def _truncate(self, path: Path, size: int) -> None:
        with open(path, "r+b") as f:
            f.truncate(size)
            if size == 0:
                f.write(MAGIC)  # a torn file header: start the file over
            os.fsync(f.fileno())

    def _open(self, first: int) -> None:
        path = self.directory / f"{self.run}-{first:012d}.seg"
        if self._segments and self._segments[-1].path == path:
            self._segments.pop()  # an empty last segment: reuse it (appending after MAGIC)
        self._file = open(path, "ab")  # noqa: SIM115 - closed in close() or on rotation
        if self._file.tell() == 0:
            self._file.write(MAGIC)
        self._size = self._file.tell()
        self._segments.append(_Segment(path, first, 0))
        self._sync_dir()

    def _sync_dir(self) -> None:
        # The new file's name must be durable too, or a crash can lose the whole file.
        fd = os.open(self.directory, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)

    def append(self, t: Transition, encoded: bytes | None = None) -> int:
        """Append one record (buffered until the next `sync`); its ordinal.

        `encoded`: `encode_message(t)` if the caller has it already.
        """
        if not self._recovered:
            raise ReplayError("recover() must run before append()")
        if self._file is None:
            self._open(self._next)
        elif self._size >= self.segment_bytes:
            self._rotate()
        assert self._file is not None
        record = frame(encode_message(t) if encoded is None else encoded)
        self._file.write(record)
        self._size += len(record)
        self._segments[-1].count += 1
        self._next += 1
        return self._next - 1

    def _rotate(self) -> None:
        self.sync()
        assert self._file is not None
        self._file.close()
        self._open(self._next)

    def sync(self) -> int:
        """Flush and fsync the open segment; the number of durable records of this run."""
        if self._file is not None and self._durable < self._next:
            self._file.flush()
            os.fsync(self._file.fileno())
        self._durable = self._next
        return self._durable

    def release(self, oldest_key: int | None) -> list[Path]:
        """Delete closed segments with no record at or after `oldest_key` (None: store empty)."""
        deleted = []
        while len(self._segments) > 1:
            seg = self._segments[0]
            if oldest_key is not None and seg.first + seg.count > oldest_key:
                break
            seg.path.unlink(missing_ok=True)
            deleted.append(seg.path)
            self._segments.pop(0)
        if deleted:
            self._sync_dir()
        return deleted

    def close(self) -> None:
        if self._file is not None:
            self.sync()
            self._file.close()
            self._file = None
