"""The logger as a real process on 127.0.0.1: exact counts, schemas, SIGTERM, kill -9, metadata.

Each test publishes from the hub session, waits until the recording on disk shows what was
sent (the logger flushes every 0.2 s here), then stops or kills the logger and reads the file
back with `read_run` alone.
"""

from __future__ import annotations

import json
import shutil
import signal
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from mcap.exceptions import McapError
from mcap.reader import make_reader

from dqpid import topics
from dqpid.analysis.recording import RunRecording, read_run
from dqpid.bus import Publisher
from dqpid.cli import main
from dqpid.errors import RecordingError
from dqpid.schemas.examples import example_messages, example_plant_state
from dqpid.schemas.foxglove import PoseInFrame
from dqpid.schemas.messages import (
    Message,
    PlantState,
    RunMetadata,
    encode_message,
    tag_of,
)
from tests.services.service_harness import Hub, Lifecycles, Spawn

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]
FAST = ("--flush-interval-s", "0.2")
COPIES = 3  # of each message type


def key_for(run: str, msg: Message) -> str:
    return {
        "PlantState": topics.plant_state(run, "p1"), "StepResult": topics.plant_step(run, "p1"),
        "GainCommand": topics.agent_gains(run, "a1"), "AgentStatus": topics.agent_status(run, "a1"),
        "ReplayStats": topics.replay_stats(run),
        "Heartbeat": topics.heartbeat(run, "agent", "a1"),
        "Lifecycle": topics.lifecycle(run, "agent", "a1"), "RunControl": topics.control(run),
        "RunMetadata": topics.meta(run),
    }[tag_of(type(msg))]


def run_metadata(run: str) -> RunMetadata:
    return RunMetadata(run_id=run, scenario_toml='name = "husky"\n', seed=77,
                       scenario_name="husky", versions={"dqpid": "0.1.0"}, git_revision="abc")


def publish(hub: Hub, messages: list[Message]) -> dict[str, int]:
    """Publish in order, each key through a matched Publisher; the count per key."""
    pubs: dict[str, Publisher] = {}
    counts: dict[str, int] = {}
    try:
        for msg in messages:
            key = key_for(hub.run, msg)
            if key not in pubs:
                pubs[key] = Publisher(hub.session, key)
                assert pubs[key].wait_matched(15.0), key
            pubs[key].put(msg)
            counts[key] = counts.get(key, 0) + 1
    finally:
        for pub in pubs.values():
            pub.close()
    return counts


def wait_recorded(path: Path, done: Callable[[RunRecording], bool], what: str,
                  timeout_s: float = 20.0) -> RunRecording:
    """Read the (unfinished) recording until `done` holds: then it is flushed to disk."""
    deadline = time.monotonic() + timeout_s
    last: RunRecording | str = "no file yet"
    while time.monotonic() < deadline:
        try:
            last = read_run(path)
            if done(last):
                return last
        except RecordingError as exc:  # not written yet
            last = str(exc)
        time.sleep(0.1)
    pytest.fail(f"{path} never showed {what} within {timeout_s} s; last: {last}")


def every_type(run: str) -> list[Message]:
    """COPIES of every message type that has a topic (a bare Transition has none)."""
    sent: list[Message] = [run_metadata(run)]
    for copy in range(COPIES):
        for msg in example_messages(run):
            if tag_of(type(msg)) in ("Transition", "SampleRequest", "SampleReply"):
                continue
            if isinstance(msg, PlantState):
                msg = example_plant_state(tick=copy)
            sent.append(msg)
    return sent


def test_sigterm_finishes_a_recording_with_exact_counts(
    hub: Hub, spawn: Spawn, lifecycles: Lifecycles, tmp_path: Path
) -> None:
    out = tmp_path / "out"
    proc = spawn("logger", "--out", str(out), *FAST)
    lifecycles.wait_for("logger", "ready", proc=proc)
    expected = publish(hub, every_type(hub.run))
    pose = topics.plant_pose(hub.run, "p1")
    expected[pose] = COPIES
    hub.session.put(topics.plant_state(hub.run, "p1"), b"\xc1 not msgpack")  # rejected
    hub.session.put(f"dqpid/{hub.run}/not/a/topic", encode_message(run_metadata(hub.run)))
    own = topics.lifecycle(hub.run, "logger", "logger0")
    own_beat = topics.heartbeat(hub.run, "logger", "logger0")
    wait_recorded(out / "run.mcap", lambda r: all(r.counts.get(k) == n
                                                  for k, n in expected.items()), "every message")
    proc.signal(signal.SIGTERM)
    assert proc.wait(15.0) == 0
    run = read_run(out / "run.mcap")
    assert run.complete and run.lost_bytes == 0 and run.metadata == run_metadata(hub.run)
    # Its own "starting" went out before it subscribed: recorded all the same.
    assert [m.state for m in run.messages(own)] == ["starting", "ready"]  # type: ignore[attr-defined]
    # The logger records its own heartbeats too: as many as its loop's seconds, in order.
    beats = [m.seq for m in run.messages(own_beat)]  # type: ignore[attr-defined]
    assert beats == list(range(1, len(beats) + 1))
    assert {k: v for k, v in run.counts.items() if k not in (own, own_beat)} == expected
    assert run.recorder_counts == run.counts and run.undecodable == {}
    assert run.dropped == {"unknown_topic": 1} and run.unknown_topics == ()
    assert all(isinstance(m, PoseInFrame) for m in run.messages(pose))
    check_schemas(out / "run.mcap")
    stopped = lifecycles.wait_for("logger", "stopped")
    report = json.loads(stopped.detail)
    assert report["rejected"] == {"malformed": 1}
    assert report["counters"]["written"] == sum(run.counts.values())
    assert report["counters"]["dropped:unknown_topic"] == 1
    assert report["counters"]["written:plant/p1/pose"] == COPIES
    assert "wrote" in proc.stderr() and 'dropped {"unknown_topic": 1}' in proc.stderr()


def check_schemas(path: Path) -> None:
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None and summary.channels
    for channel in summary.channels.values():
        schema = summary.schemas[channel.schema_id]
        assert schema.encoding == "jsonschema" and schema.data, channel.topic
        expected = "foxglove.PoseInFrame" if channel.topic.endswith("/pose") else "dqpid."
        assert schema.name.startswith(expected), (channel.topic, schema.name)


def test_kill_9_after_a_flush_leaves_a_readable_prefix(
    hub: Hub, spawn: Spawn, lifecycles: Lifecycles, tmp_path: Path
) -> None:
    out = tmp_path / "out"
    proc = spawn("logger", "--out", str(out), *FAST)
    lifecycles.wait_for("logger", "ready", proc=proc)
    states = [example_plant_state(tick=k) for k in range(20)]
    publish(hub, [run_metadata(hub.run), *states])
    key = topics.plant_state(hub.run, "p1")
    wait_recorded(out / "run.mcap", lambda r: r.counts.get(key) == 20, "20 states")
    proc.signal(signal.SIGKILL)
    proc.wait(10.0)
    run = read_run(out / "run.mcap")
    assert not run.complete and run.recorder_counts is None
    assert run.metadata == run_metadata(hub.run)
    assert run.messages(key) == states
    assert run.counts[topics.plant_pose(hub.run, "p1")] == 20
    # The killed file has no footer: an indexed reader refuses it until `dqpid recover`.
    torn = tmp_path / "torn.mcap"
    shutil.copy(out / "run.mcap", torn)
    with open(torn, "rb") as f, pytest.raises(McapError):
        make_reader(f).get_summary()
    assert main(["recover", str(torn)]) == 0
    with open(torn, "rb") as f:
        reader = make_reader(f)
        assert reader.get_summary() is not None
        got = [json.loads(m.data)["tick"] for _, c, m in reader.iter_messages()
               if c.topic == key]
    assert got == list(range(20))
    assert read_run(torn).recovered[0]["messages"] == sum(run.counts.values())
    # Restarted on the same directory: the run goes on in a new part, nothing is overwritten.
    lifecycles.clear()
    again = spawn("logger", "--out", str(out), *FAST)
    lifecycles.wait_for("logger", "ready", proc=again)
    more = [example_plant_state(tick=k) for k in range(20, 25)]
    publish(hub, more)  # no RunMetadata this time: the recording's own is reused
    wait_recorded(out / "run.mcap", lambda r: r.counts.get(key) == 25, "25 states")
    again.signal(signal.SIGTERM)
    assert again.wait(15.0) == 0
    both = read_run(out / "run.mcap")
    assert both.parts == (out / "run.mcap", out / "run.part1.mcap")
    assert both.metadata == run_metadata(hub.run) and both.messages(key) == states + more
    assert "continuing run" in again.stderr()


def test_without_run_metadata_the_recording_starts_with_a_placeholder(
    hub: Hub, spawn: Spawn, lifecycles: Lifecycles, tmp_path: Path
) -> None:
    out = tmp_path / "out"
    out.mkdir()
    (out / "run.mcap").write_bytes(b"an earlier recording")
    proc = spawn("logger", "--out", str(out), "--meta-wait-s", "0.5", *FAST)
    lifecycles.wait_for("logger", "ready", proc=proc)
    states = [example_plant_state(tick=k) for k in range(4)]
    publish(hub, states)
    key = topics.plant_state(hub.run, "p1")
    wait_recorded(out / "run.mcap", lambda r: r.counts.get(key) == 4, "4 states")
    late = run_metadata(hub.run)
    publish(hub, [late])  # recorded on its channel; the file's metadata stays the placeholder
    wait_recorded(out / "run.mcap", lambda r: r.counts.get(topics.meta(hub.run)) == 1, "meta")
    proc.signal(signal.SIGTERM)
    assert proc.wait(15.0) == 0
    run = read_run(out / "run.mcap")
    assert run.complete and run.metadata.run_id == hub.run
    assert run.metadata.scenario_name == "(placeholder: no RunMetadata received)"
    assert run.messages(key) == states and run.messages(topics.meta(hub.run)) == [late]
    previous = [p for p in out.iterdir() if p.name.startswith("previous-")]
    assert len(previous) == 1
    assert (previous[0] / "run.mcap").read_bytes() == b"an earlier recording"


def test_bad_arguments_exit_2(spawn: Spawn) -> None:
    proc = spawn("logger", "--out", "/tmp/x", "--flush-interval-s", "0")
    assert proc.wait(15.0) == 2
    assert "must be a finite number > 0, got 0" in proc.stderr()
