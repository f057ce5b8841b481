"""The MCAP recorder: layout, counts and drops, flush durability, parts, truncation, kill -9."""

from __future__ import annotations

import json
import math
import os
import select
import signal
import subprocess
import sys
from pathlib import Path

import msgspec.structs as ms
import pytest
from mcap.reader import make_reader

from dqpid import topics
from dqpid.analysis.recording import read_run
from dqpid.plants.simulator import roll_pitch_of, yaw_of
from dqpid.recording import McapRecorder, part_path, software_versions
from dqpid.schemas.examples import example_messages, example_plant_state
from dqpid.schemas.foxglove import PoseInFrame
from dqpid.schemas.messages import Message, PlantState, RunMetadata, tag_of

RUN = "r1"
META = RunMetadata(run_id=RUN, scenario_toml='name = "husky"\nsteps = 4\n', seed=1234,
                   scenario_name="husky", versions={"dqpid": "0.1.0", "mcap": "1.6.0"},
                   git_revision="abc123", wall_t_ns=17)
STATE = topics.plant_state(RUN, "p1")
POSE = topics.plant_pose(RUN, "p1")


def topic_for(msg: Message) -> str:
    return {
        "PlantState": STATE, "StepResult": topics.plant_step(RUN, "p1"),
        "GainCommand": topics.agent_gains(RUN, "a1"), "AgentStatus": topics.agent_status(RUN, "a1"),
        "SampleRequest": topics.replay_sample(RUN, "a1"),
        "SampleReply": topics.replay_sample(RUN, "a1"),
        "ReplayStats": topics.replay_stats(RUN), "Heartbeat": topics.heartbeat(RUN, "agent", "a1"),
        "Lifecycle": topics.lifecycle(RUN, "agent", "a1"), "RunControl": topics.control(RUN),
        "RunMetadata": topics.meta(RUN),
    }[tag_of(type(msg))]


def write_states(rec: McapRecorder, ticks: range) -> None:
    for tick in ticks:
        assert rec.write(STATE, example_plant_state(tick), log_time_ns=5_000 + tick)


# A bare Transition has no topic of its own (it travels inside SampleRequest/SampleReply).
RECORDABLE = tuple(m for m in example_messages(RUN) if tag_of(type(m)) != "Transition")


def test_every_message_type_round_trips_with_counts(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    sent = RECORDABLE
    with McapRecorder(path, META) as rec:
        for i, msg in enumerate(sent):
            assert rec.write(topic_for(msg), msg, log_time_ns=1_000 + i)
    run = read_run(path)
    assert run.metadata == META
    assert [r.message for r in run.records if r.topic != POSE] == list(sent)
    expected: dict[str, int] = {}
    for msg in sent:
        expected[topic_for(msg)] = expected.get(topic_for(msg), 0) + 1
    expected[POSE] = 1  # one pose for the one PlantState
    assert run.counts == expected == rec.counts
    assert run.recorder_counts == expected
    assert (run.complete, run.lost_bytes, run.dropped, run.undecodable) == (True, 0, {}, {})
    assert run.parts == (path,)


def test_times_log_is_given_or_wall_publish_is_sim(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    state = example_plant_state(tick=30)  # t_ns = 3 s simulated
    with McapRecorder(path, META, clock_ns=lambda: 42) as rec:
        rec.write(STATE, state, log_time_ns=7_000_000_123)
        control = next(m for m in example_messages(RUN) if tag_of(type(m)) == "RunControl")
        rec.write(topics.control(RUN), control)  # no t_ns: publish = log
    recs = read_run(path).records
    assert [(r.topic, r.log_time_ns, r.publish_time_ns) for r in recs] == [
        (STATE, 7_000_000_123, 3_000_000_000), (POSE, 7_000_000_123, 3_000_000_000),
        (topics.control(RUN), 42, 42)]


def test_pose_channel_follows_the_plant_state(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    state = ms.replace(example_plant_state(), x_m=1.5, y_m=-2.0, z_m=0.1, yaw_rad=math.pi / 2)
    with McapRecorder(path, META) as rec:
        rec.write(STATE, state, log_time_ns=3_250_000_000)
    pose = read_run(path).messages(POSE)[0]
    assert isinstance(pose, PoseInFrame)
    assert (pose.timestamp.sec, pose.timestamp.nsec, pose.frame_id) == (3, 250_000_000, "world")
    p, q = pose.pose.position, pose.pose.orientation
    assert (p.x, p.y, p.z) == (1.5, -2.0, 0.1)
    assert (q.x, q.y) == (0.0, 0.0)
    assert q.z == pytest.approx(math.sqrt(0.5)) and q.w == pytest.approx(math.sqrt(0.5))


def test_file_layout_for_foxglove(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with McapRecorder(path, META) as rec:
        for i, msg in enumerate(RECORDABLE):
            rec.write(topic_for(msg), msg, log_time_ns=i)
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        assert summary is not None
        metadata = {m.name: m.metadata for m in reader.iter_metadata()}
        assert reader.get_header().library.startswith("dqpid/")
    assert {c.compression for c in summary.chunk_indexes} == {"zstd"}
    for channel in summary.channels.values():
        schema = summary.schemas[channel.schema_id]  # every channel has a schema
        assert channel.message_encoding == "json" and schema.encoding == "jsonschema"
        assert json.loads(schema.data)["type"] == "object"
        assert schema.name.startswith("foxglove." if channel.topic == POSE else "dqpid.")
    query = [c for c in summary.channels.values() if c.topic == topics.replay_sample(RUN, "a1")]
    assert sorted(summary.schemas[c.schema_id].name for c in query) == [
        "dqpid.SampleReply", "dqpid.SampleRequest"]  # one channel per type on the query key
    assert len(summary.channels) == len({topic_for(m) for m in RECORDABLE}) + 2
    run = metadata["dqpid.run"]
    assert run["scenario_toml"] == META.scenario_toml and run["seed"] == "1234"
    assert run["git_revision"] == "abc123" and run["schema_version"] == "1"
    assert json.loads(run["versions"]) == {"dqpid": "0.1.0", "mcap": "1.6.0"}
    assert metadata["dqpid.counts"][STATE] == "1"


def test_refused_messages_are_counted_as_dropped(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    rec = McapRecorder(path, META)
    assert not rec.write(STATE, ms.replace(example_plant_state(), u=(math.nan, 0.0)))
    assert not rec.write("dqpid/r1/not/a/topic", example_plant_state())
    assert not rec.write(topics.alive(RUN, "agent", "a1"), example_plant_state())
    assert not rec.write(topics.plant_step(RUN, "p1"), example_plant_state())
    assert rec.write(STATE, example_plant_state())
    rec.finish()
    rec.finish()  # idempotent
    assert not rec.write(STATE, example_plant_state())
    assert rec.dropped == {"non_finite": 1, "unknown_topic": 2, "wrong_type": 1, "finished": 1}
    run = read_run(path)
    assert run.counts == {STATE: 1, POSE: 1}
    assert run.dropped == {"non_finite": 1, "unknown_topic": 2, "wrong_type": 1}  # at finish


def test_checked_messages_skip_only_the_value_check(tmp_path: Path) -> None:
    # The logger passes messages its subscription decoded (validated at the edge already).
    path = tmp_path / "run.mcap"
    with McapRecorder(path, META) as rec:
        assert rec.write(STATE, example_plant_state(0), checked=True)
        assert not rec.write(topics.plant_step(RUN, "p1"), example_plant_state(1), checked=True)
        assert not rec.write("dqpid/r1/not/a/topic", example_plant_state(2), checked=True)
        other = topics.plant_state(RUN, "p2")
        assert rec.write(other, ms.replace(example_plant_state(3), plant_id="p2"), checked=True)
        assert rec.write(STATE, example_plant_state(4), checked=True)
    run = read_run(path)
    assert rec.dropped == {"wrong_type": 1, "unknown_topic": 1}
    assert run.counts == {STATE: 2, POSE: 2, other: 1, topics.plant_pose(RUN, "p2"): 1}


def test_flushed_data_is_readable_while_recording(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with McapRecorder(path, META, flush_interval_s=3600.0) as rec:
        write_states(rec, range(3))
        rec.flush()
        write_states(rec, range(3, 5))  # still in the open chunk
        live = read_run(path)
        assert [m.tick for m in live.of_type(PlantState)] == [0, 1, 2]
        assert (live.complete, live.lost_bytes, live.recorder_counts) == (False, 0, None)
    assert [m.tick for m in read_run(path).of_type(PlantState)] == [0, 1, 2, 3, 4]


def test_maybe_flush_respects_the_interval(tmp_path: Path) -> None:
    with McapRecorder(tmp_path / "slow.mcap", META, flush_interval_s=3600.0) as slow:
        write_states(slow, range(2))
        assert not slow.maybe_flush()
        assert read_run(tmp_path / "slow.mcap").counts == {}
    with McapRecorder(tmp_path / "fast.mcap", META, flush_interval_s=0.0) as fast:
        write_states(fast, range(2))  # every write flushes
        assert read_run(tmp_path / "fast.mcap").counts == {STATE: 2, POSE: 2}
        assert fast.maybe_flush()


def test_parts_rotate_on_flush_and_read_as_one_recording(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    with McapRecorder(path, META, flush_interval_s=3600.0, part_bytes=1) as rec:
        for start in (0, 3, 6):
            write_states(rec, range(start, start + 3))
            rec.flush()  # every flush finds the part over 1 byte and starts the next
    assert rec.parts == tuple(part_path(path, i) for i in range(4))
    assert part_path(path, 2).name == "run.part2.mcap"
    run = read_run(path)
    assert run.parts == rec.parts
    assert [m.tick for m in run.of_type(PlantState)] == list(range(9))
    assert run.recorder_counts == run.counts == {STATE: 9, POSE: 9}
    assert run.complete


def _two_flushes(path: Path) -> tuple[int, int, int]:
    """Record ticks 0-9, flush, 10-19, finish; return (end of flush 1, chunk 2 start, length)."""
    with McapRecorder(path, META, flush_interval_s=3600.0) as rec:
        write_states(rec, range(10))
        rec.flush()
        first_end = path.stat().st_size
        write_states(rec, range(10, 20))
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    second = sorted(summary.chunk_indexes, key=lambda c: c.chunk_start_offset)[1]
    return first_end, second.chunk_start_offset, second.chunk_length


def test_truncation_mid_chunk_keeps_the_flushed_part(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    first_end, start, length = _two_flushes(path)
    assert start == first_end  # nothing is written between flushes
    cut = start + length // 2
    os.truncate(path, cut)
    run = read_run(path)
    assert [m.tick for m in run.of_type(PlantState)] == list(range(10))
    assert run.counts == {STATE: 10, POSE: 10}
    assert (run.complete, run.lost_bytes, run.recorder_counts) == (False, cut - first_end, None)


def test_corrupt_chunk_stops_the_reader_at_the_damage(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    first_end, start, length = _two_flushes(path)
    data = bytearray(path.read_bytes())
    data[start + length - 8: start + length - 4] = b"\xff\x00\xff\x00"  # inside the chunk data
    path.write_bytes(bytes(data))
    run = read_run(path)
    assert [m.tick for m in run.of_type(PlantState)] == list(range(10))
    assert (run.complete, run.lost_bytes) == (False, len(data) - first_end)


CHILD = r"""
import sys, time
from dqpid import topics
from dqpid.recording import McapRecorder
from dqpid.schemas.examples import example_plant_state
from dqpid.schemas.messages import RunMetadata

rec = McapRecorder(sys.argv[1], RunMetadata(run_id="r1", scenario_toml="", seed=1),
                   flush_interval_s=3600.0)
key = topics.plant_state("r1", "p1")
for tick in range(20):
    rec.write(key, example_plant_state(tick))
rec.flush()
print("flushed", flush=True)
for tick in range(20, 25):
    rec.write(key, example_plant_state(tick))
time.sleep(100)
"""


def test_kill_minus_9_keeps_everything_up_to_the_last_flush(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    child = subprocess.Popen([sys.executable, "-c", CHILD, str(path)], cwd=tmp_path,
                             stdout=subprocess.PIPE, text=True)
    try:
        ready, _, _ = select.select([child.stdout], [], [], 60.0)
        assert ready and child.stdout is not None, "the child never reported its flush"
        assert child.stdout.readline().strip() == "flushed"
        os.kill(child.pid, signal.SIGKILL)
        assert child.wait(timeout=10.0) == -signal.SIGKILL
    finally:
        if child.poll() is None:
            os.kill(child.pid, signal.SIGKILL)
            child.wait(timeout=10.0)
        if child.stdout is not None:
            child.stdout.close()
    run = read_run(path)
    assert [m.tick for m in run.of_type(PlantState)] == list(range(20))
    assert (run.complete, run.lost_bytes, run.recorder_counts) == (False, 0, None)
    assert run.metadata.run_id == "r1"


def test_software_versions_name_the_installed_distributions() -> None:
    import mcap
    import msgspec

    versions = software_versions()
    assert set(versions) == {"dqpid", "numpy", "msgspec", "eclipse-zenoh", "mujoco", "mcap"}
    assert versions["msgspec"] == msgspec.__version__
    assert versions["mcap"] == mcap.__version__


def test_first_part_continues_a_recording_left_unfinished(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    first = McapRecorder(path, META)
    write_states(first, range(3))
    first.flush()  # then "killed": never finished
    with McapRecorder(path, META, first_part=1) as rec:
        write_states(rec, range(3, 5))
        assert rec.parts == (part_path(path, 1),)
    run = read_run(path)
    assert run.parts == (path, part_path(path, 1)) and not run.complete
    assert [m.tick for m in run.messages(STATE)] == [0, 1, 2, 3, 4]  # type: ignore[attr-defined]
    first.finish()


def test_pose_orientation_carries_roll_pitch_and_yaw(tmp_path: Path) -> None:
    path = tmp_path / "run.mcap"
    angles = {"roll_rad": 0.1, "pitch_rad": -0.2, "yaw_rad": 2.5}
    with McapRecorder(path, META) as rec:
        rec.write(STATE, ms.replace(example_plant_state(), **angles), log_time_ns=1)
        rec.write(STATE, ms.replace(example_plant_state(), roll_rad=None, pitch_rad=None,
                                    yaw_rad=2.5), log_time_ns=2)
    tilted, level = (p.pose.orientation for p in read_run(path).messages(POSE))
    q = (tilted.w, tilted.x, tilted.y, tilted.z)
    assert math.fsum(c * c for c in q) == pytest.approx(1.0)
    # Back to angles with the plant's own conversions (the inverse, written separately).
    assert roll_pitch_of(*q) == pytest.approx((0.1, -0.2))
    assert yaw_of(*q) == pytest.approx(2.5)
    assert (level.x, level.y) == (0.0, 0.0)  # a state without attitude is drawn level
    assert yaw_of(level.w, level.x, level.y, level.z) == pytest.approx(2.5)
