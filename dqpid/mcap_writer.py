"""A chunked, zstd-compressed, fully indexed MCAP writer with a fast message path.

Why our own: the logger writes two records per PlantState, and the mcap library's writer builds
a dataclass and a dozen small stream writes per message (pure Python), which alone capped the
logger below the rate the plant publishes at in a fast lockstep run. Here a message is one
`struct.pack` and two list appends; chunks, message indexes and the summary are written as the
MCAP specification (https://mcap.dev/spec) lays them out, and every file is read back with the
mcap library in the tests (indexed and streaming readers, truncated files).

Layout: magic, Header, then per chunk: Chunk (its Schema and Channel records first when they
were registered inside it, then Messages; zstd), its MessageIndex records; Metadata records
between chunks; at finish DataEnd, the summary (Schemas, Channels, Statistics, ChunkIndexes,
MetadataIndexes, SummaryOffsets), Footer and magic. CRCs: the uncompressed chunk and the
summary are checksummed; the data section CRC is 0 ("not computed", as the spec allows).

Not thread-safe: one owner calls every method.
"""

from __future__ import annotations

import struct
import sys
import zlib
from array import array
from collections.abc import Mapping
from typing import IO

import zstandard

MAGIC = b"\x89MCAP0\r\n"

# zstd level 1, not the library default 3: on this project's recordings (the chunks of a
# 400-step husky run.mcap and an 800-step husky-schedule one, zstandard 0.26 / libzstd 1.6)
# level 1 compressed 2.0x as fast (2.6-2.9 against 5.2-5.7 ms per MB) and smaller (4.6-4.7x
# against 4.0-4.2x), so the logger spends half as long per chunk.
ZSTD_LEVEL = 1

# Opcodes (MCAP spec, "Records").
HEADER, FOOTER, SCHEMA, CHANNEL, MESSAGE, CHUNK, MESSAGE_INDEX, CHUNK_INDEX = range(1, 9)
STATISTICS, METADATA, METADATA_INDEX, SUMMARY_OFFSET, DATA_END = 0x0B, 0x0C, 0x0D, 0x0E, 0x0F

_MESSAGE_HEAD = struct.Struct("<BQHIQQ")  # opcode, length, channel, sequence, log, publish
_MESSAGE_FIXED = 2 + 4 + 8 + 8
_RECORD_HEAD = struct.Struct("<BQ")
_LITTLE = sys.byteorder == "little"


def _string(s: str) -> bytes:
    b = s.encode()
    return struct.pack("<I", len(b)) + b


def _bytes32(b: bytes) -> bytes:
    return struct.pack("<I", len(b)) + b


def _string_map(m: Mapping[str, str]) -> bytes:
    body = b"".join(_string(k) + _string(v) for k, v in sorted(m.items()))
    return struct.pack("<I", len(body)) + body


def _record(opcode: int, body: bytes) -> bytes:
    return _RECORD_HEAD.pack(opcode, len(body)) + body


def _u64_pairs(values: array[int]) -> bytes:
    if not _LITTLE:  # MCAP is little-endian; array writes the machine's order
        values = array("Q", values)
        values.byteswap()
    return values.tobytes()


class McapWriter:
    """Writes an MCAP stream: `start`, register schemas/channels, add messages, `finish`.

    `flush()` closes the open chunk (if it holds a message) and writes it with its indexes, so
    the stream up to there is complete records; the owner fsyncs. Schemas and channels go into
    the chunk open when they are registered (before any message that uses them) and again into
    the summary.
    """

    def __init__(self, stream: IO[bytes], *, chunk_size: int = 1024 * 1024,
                 zstd_level: int = ZSTD_LEVEL) -> None:
        self._out = stream
        self._pos = 0  # bytes written to the stream
        self._chunk_size = chunk_size
        self._zstd = zstandard.ZstdCompressor(level=zstd_level)
        self._schemas: list[bytes] = []  # summary copies of the records
        self._channels: list[bytes] = []
        self._chunk_indexes: list[bytes] = []
        self._metadata_indexes: list[bytes] = []
        self._channel_counts: dict[int, int] = {}
        self._message_count = 0
        self._metadata_count = 0
        self._chunk_count = 0
        self._start_time = 0
        self._end_time = 0
        self._new_chunk()

    # --- the open chunk
    def _new_chunk(self) -> None:
        self._parts: list[bytes] = []
        self._length = 0
        self._messages = 0
        self._indexes: dict[int, array[int]] = {}  # channel -> flattened (log_time, offset)
        self._chunk_start = 0
        self._chunk_end = 0

    def _write(self, data: bytes) -> None:
        self._out.write(data)
        self._pos += len(data)

    def start(self, profile: str = "", library: str = "dqpid") -> None:
        self._write(MAGIC)
        self._write(_record(HEADER, _string(profile) + _string(library)))

    def register_schema(self, name: str, encoding: str, data: bytes) -> int:
        schema_id = len(self._schemas) + 1
        rec = _record(SCHEMA, struct.pack("<H", schema_id) + _string(name) + _string(encoding)
                      + _bytes32(data))
        self._schemas.append(rec)
        self._add_to_chunk(rec)
        return schema_id

    def register_channel(self, topic: str, message_encoding: str, schema_id: int,
                         metadata: Mapping[str, str] | None = None) -> int:
        channel_id = len(self._channels) + 1
        rec = _record(CHANNEL, struct.pack("<HH", channel_id, schema_id) + _string(topic)
                      + _string(message_encoding) + _string_map(metadata or {}))
        self._channels.append(rec)
        self._channel_counts[channel_id] = 0
        self._add_to_chunk(rec)
        return channel_id

    def _add_to_chunk(self, rec: bytes) -> None:
        self._parts.append(rec)
        self._length += len(rec)

    def add_message(self, channel_id: int, log_time: int, data: bytes, publish_time: int,
                    sequence: int = 0) -> None:
        offset = self._length
        self._parts.append(_MESSAGE_HEAD.pack(MESSAGE, _MESSAGE_FIXED + len(data), channel_id,
                                              sequence, log_time, publish_time))
        self._parts.append(data)
        self._length = offset + 9 + _MESSAGE_FIXED + len(data)
        index = self._indexes.get(channel_id)
        if index is None:
            index = self._indexes[channel_id] = array("Q")
        index.append(log_time)
        index.append(offset)
        self._channel_counts[channel_id] += 1
        if self._messages == 0:
            self._chunk_start = self._chunk_end = log_time
        elif log_time < self._chunk_start:
            self._chunk_start = log_time
        elif log_time > self._chunk_end:
            self._chunk_end = log_time
        self._messages += 1
        if self._length > self._chunk_size:
            self._finish_chunk()

    def _finish_chunk(self) -> None:
        if self._messages == 0:  # schemas/channels alone wait for the next message's chunk
            return
        records = b"".join(self._parts)
        compressed = self._zstd.compress(records)
        body = (struct.pack("<QQQI", self._chunk_start, self._chunk_end, len(records),
                            zlib.crc32(records)) + _string("zstd")
                + struct.pack("<Q", len(compressed)) + compressed)
        chunk_offset = self._pos
        chunk = _record(CHUNK, body)
        self._write(chunk)
        index_start = self._pos
        offsets = []
        for channel_id, pairs in self._indexes.items():
            offsets.append(struct.pack("<HQ", channel_id, self._pos))
            raw = _u64_pairs(pairs)
            self._write(_record(MESSAGE_INDEX, struct.pack("<HI", channel_id, len(raw)) + raw))
        offset_map = b"".join(offsets)
        self._chunk_indexes.append(_record(CHUNK_INDEX, (
            struct.pack("<QQQQ", self._chunk_start, self._chunk_end, chunk_offset, len(chunk))
            + struct.pack("<I", len(offset_map)) + offset_map
            + struct.pack("<Q", self._pos - index_start) + _string("zstd")
            + struct.pack("<QQ", len(compressed), len(records)))))
        if self._message_count == 0:
            self._start_time, self._end_time = self._chunk_start, self._chunk_end
        else:
            self._start_time = min(self._start_time, self._chunk_start)
            self._end_time = max(self._end_time, self._chunk_end)
        self._message_count += self._messages
        self._chunk_count += 1
        self._new_chunk()

    def add_metadata(self, name: str, data: Mapping[str, str]) -> None:
        """A Metadata record between chunks (the open chunk is written first)."""
        self._finish_chunk()
        offset = self._pos
        rec = _record(METADATA, _string(name) + _string_map(data))
        self._write(rec)
        self._metadata_count += 1
        self._metadata_indexes.append(_record(METADATA_INDEX, struct.pack("<QQ", offset, len(rec))
                                              + _string(name)))

    def flush(self) -> None:
        """Write the open chunk (if it holds a message) and flush the stream (no fsync)."""
        self._finish_chunk()
        self._out.flush()

    def finish(self) -> None:
        """Write the last chunk, DataEnd, the summary, Footer and magic (the stream stays open)."""
        self._finish_chunk()
        if self._parts:  # schemas/channels registered after the last message: keep them
            self._write(b"".join(self._parts))
            self._new_chunk()
        self._write(_record(DATA_END, struct.pack("<I", 0)))
        summary_start = self._pos
        groups: list[tuple[int, bytes]] = [
            (SCHEMA, b"".join(self._schemas)), (CHANNEL, b"".join(self._channels)),
            (STATISTICS, _record(STATISTICS, self._statistics())),
            (CHUNK_INDEX, b"".join(self._chunk_indexes)),
            (METADATA_INDEX, b"".join(self._metadata_indexes)),
        ]
        summary = bytearray()
        offsets = bytearray()
        for opcode, data in groups:
            if data:
                offsets += _record(SUMMARY_OFFSET, struct.pack(
                    "<BQQ", opcode, summary_start + len(summary), len(data)))
                summary += data
        summary_offset_start = summary_start + len(summary)
        summary += offsets
        footer_head = struct.pack("<BQQQ", FOOTER, 20, summary_start, summary_offset_start)
        crc = zlib.crc32(footer_head, zlib.crc32(bytes(summary)))
        self._write(bytes(summary))
        self._write(footer_head + struct.pack("<I", crc))
        self._write(MAGIC)

    def _statistics(self) -> bytes:
        counts = b"".join(struct.pack("<HQ", c, n) for c, n in self._channel_counts.items())
        return (struct.pack("<QHIIII", self._message_count, len(self._schemas),
                            len(self._channels), 0, self._metadata_count, self._chunk_count)
                + struct.pack("<QQ", self._start_time, self._end_time)
                + struct.pack("<I", len(counts)) + counts)
