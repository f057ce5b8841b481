"""McapWriter: every file it writes must read back with the mcap library, indexed and streamed."""

from __future__ import annotations

import io
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from mcap.exceptions import McapError
from mcap.reader import make_reader
from mcap.records import Channel, Chunk, Message, Schema
from mcap.stream_reader import StreamReader

from dqpid.mcap_writer import McapWriter

# (channel 0 or 1, log time, payload)
messages = st.lists(st.tuples(st.integers(0, 1), st.integers(0, 2**40), st.binary(max_size=300)),
                    max_size=200)


def _write(msgs: list[tuple[int, int, bytes]], chunk_size: int) -> bytes:
    buf = io.BytesIO()
    w = McapWriter(buf, chunk_size=chunk_size)
    w.start("", "test")
    schema = w.register_schema("dqpid.Thing", "jsonschema", b'{"type": "object"}')
    channels = [w.register_channel("a", "json", schema, {"schema_version": "3"}),
                w.register_channel("b", "json", schema)]
    w.add_metadata("dqpid.run", {"seed": "7"})
    for i, (c, t, data) in enumerate(msgs):
        w.add_message(channels[c], t, data, t + 1, sequence=i)
        if i == len(msgs) // 2:
            w.flush()
    w.add_metadata("dqpid.counts", {"a": "1"})
    w.finish()
    return buf.getvalue()


@settings(max_examples=60, deadline=None)
@given(messages, st.sampled_from([64, 1024, 1 << 20]))
def test_indexed_reader_gets_every_message_statistics_and_metadata(
    msgs: list[tuple[int, int, bytes]], chunk_size: int,
) -> None:
    data = _write(msgs, chunk_size)
    reader = make_reader(io.BytesIO(data), validate_crcs=True)
    summary = reader.get_summary()
    assert summary is not None and summary.statistics is not None
    stats = summary.statistics
    assert stats.message_count == len(msgs)
    assert stats.channel_count == 2 and stats.schema_count == 1 and stats.metadata_count == 2
    for c in (0, 1):
        assert stats.channel_message_counts.get(c + 1, 0) == sum(m[0] == c for m in msgs)
    if msgs:
        assert stats.message_start_time == min(m[1] for m in msgs)
        assert stats.message_end_time == max(m[1] for m in msgs)
    got = [(ch.topic, m.log_time, m.publish_time, m.data, m.sequence)
           for _, ch, m in reader.iter_messages(log_time_order=False)]
    want = [("ab"[c], t, t + 1, d, i) for i, (c, t, d) in enumerate(msgs)]
    assert sorted(got) == sorted(want)
    assert [m.name for m in reader.iter_metadata()] == ["dqpid.run", "dqpid.counts"]
    assert summary.channels[1].metadata == {"schema_version": "3"}


@settings(max_examples=30, deadline=None)
@given(messages)
def test_streaming_reader_sees_records_in_file_order(msgs: list[tuple[int, int, bytes]]) -> None:
    data = _write(msgs, 256)
    records = list(StreamReader(io.BytesIO(data), emit_chunks=False).records)
    kinds = [type(r) for r in records]
    if msgs:  # a reader meets the schema and channel before the first message that needs them
        assert kinds.index(Schema) < kinds.index(Channel) < kinds.index(Message)
    assert [r.data for r in records if isinstance(r, Message)] == [d for _, _, d in msgs]


def test_message_indexes_point_at_their_messages() -> None:
    msgs = [(i % 2, 10 * i, b"x" * i) for i in range(50)]
    data = _write(msgs, 200)
    records = list(StreamReader(io.BytesIO(data), emit_chunks=True).records)
    chunks = [r for r in records if isinstance(r, Chunk)]
    assert len(chunks) > 3
    reader = make_reader(io.BytesIO(data), validate_crcs=True)
    times = [m.log_time for _, _, m in reader.iter_messages(log_time_order=True)]
    assert times == sorted(10 * i for i in range(50))
    assert [m.log_time for _, _, m in reader.iter_messages(starting_at=200, ending_before=300)] == \
        list(range(200, 300, 10))


def test_a_file_cut_anywhere_reads_back_its_complete_records_then_stops() -> None:
    msgs = [(0, i, b"payload %d" % i) for i in range(400)]
    buf = io.BytesIO()
    w = McapWriter(buf, chunk_size=512)
    w.start("", "test")
    ch = w.register_channel("a", "json", w.register_schema("s", "jsonschema", b"{}"))
    flushed_at = []
    for _, t, d in msgs:
        w.add_message(ch, t, d, t)
        if t % 50 == 49:
            w.flush()
            flushed_at.append((len(buf.getvalue()), t + 1))
    full = buf.getvalue()
    for size, n in flushed_at:
        stream = StreamReader(io.BytesIO(full[:size + 7]), validate_crcs=True)  # torn record
        got = []
        with pytest.raises((McapError, struct.error)):
            for r in stream.records:
                if isinstance(r, Message):
                    got.append(r.log_time)
        assert got == list(range(n))
