"""The live view's mapping of a run's messages to channels, against an in-memory sink."""

from __future__ import annotations

import json
from dataclasses import dataclass, field

import pytest

from dqpid import topics
from dqpid.live_view import LiveView
from dqpid.schemas.examples import example_messages, example_plant_state
from dqpid.schemas.live import live_address
from dqpid.schemas.messages import AgentStatus, json_schema_for, tag_of

RUN = "r1"


@dataclass
class Recorded:
    topic: str
    schema_name: str
    schema: bytes
    logged: list[tuple[bytes, int]] = field(default_factory=list)

    def log(self, data: bytes, log_time_ns: int) -> None:
        self.logged.append((data, log_time_ns))


@dataclass
class MemorySink:
    made: dict[str, Recorded] = field(default_factory=dict)

    def channel(self, topic: str, schema_name: str, schema: bytes) -> Recorded:
        assert topic not in self.made, f"{topic}: a second channel"
        self.made[topic] = Recorded(topic, schema_name, schema)
        return self.made[topic]


def test_a_plant_state_gives_its_channel_a_pose_and_named_tracking() -> None:
    sink = MemorySink()
    view = LiveView(sink, RUN)
    for tick in range(3):
        assert view.publish(topics.plant_state(RUN, "p1"), example_plant_state(tick), 5)
    state = sink.made[topics.plant_state(RUN, "p1")]
    assert state.schema_name == "dqpid.PlantState"
    assert json.loads(state.schema) == json_schema_for(type(example_plant_state()))
    assert [t for _, t in state.logged] == [example_plant_state().wall_t_ns] * 3  # its stamp
    pose = sink.made[topics.plant_pose(RUN, "p1")]
    assert pose.schema_name == "foxglove.PoseInFrame" and len(pose.logged) == 3
    tracking = sink.made[topics.plant_tracking(RUN, "p1")]
    last = json.loads(tracking.logged[-1][0])
    assert last["tick"] == 2
    v_x = last["dofs"]["v_x"]
    assert (v_x["set_point"], v_x["measurement"], v_x["kp"], v_x["ki"]) == (0.33, 0.30, 1.02, 1.90)
    assert last["dofs"]["w_z"]["error"] == pytest.approx(0.5 - 0.45)


def test_every_message_type_goes_out_on_its_key_and_strays_are_counted() -> None:
    sink = MemorySink()
    view = LiveView(sink, RUN)
    status = next(m for m in example_messages(RUN) if isinstance(m, AgentStatus))
    assert view.publish(topics.agent_status(RUN, "a1"), status, received_wall_ns=42)
    learning = sink.made[topics.agent_learning(RUN, "a1")]
    assert learning.logged[0][1] == 42  # no wall stamp of its own: when it was received
    assert json.loads(learning.logged[0][0])["learners"]["v_x"]["reward"] == 0.71
    assert not view.publish(topics.agent_status(RUN, "a1"), example_plant_state(), 1)
    assert not view.publish("dqpid/r1/nothing/here", status, 1)
    assert view.dropped == {"wrong_type": 1, "unknown_topic": 1}
    assert view.counts[topics.agent_status(RUN, "a1")] == 1
    assert sink.made[topics.agent_status(RUN, "a1")].schema_name == "dqpid." + tag_of(AgentStatus)


@pytest.mark.parametrize("text, expected", [
    ("8765", ("127.0.0.1", 8765)), ("0.0.0.0:9000", ("0.0.0.0", 9000)),
    ("robot-3.lan:1", ("robot-3.lan", 1)), ("[::1]:8765", ("::1", 8765)),
])
def test_the_live_address_is_loopback_unless_a_host_is_named(text: str,
                                                            expected: tuple[str, int]) -> None:
    assert live_address(text) == expected


@pytest.mark.parametrize("text", ["", "0", "65536", "host:", ":8765", "ws://h:1", "a b:1"])
def test_a_bad_live_address_names_the_expected_form(text: str) -> None:
    with pytest.raises(ValueError, match=r"\[HOST:\]PORT"):
        live_address(text)


def test_a_late_subscriber_gets_the_newest_message_of_a_latched_channel_again() -> None:
    sink = MemorySink()
    view = LiveView(sink, RUN)
    meta = next(m for m in example_messages(RUN) if tag_of(type(m)) == "RunMetadata")
    assert view.publish(topics.meta(RUN), meta, received_wall_ns=7)
    for tick in range(3):
        assert view.publish(topics.plant_state(RUN, "p1"), example_plant_state(tick), 5)
    assert view.resend([]) == 0
    assert view.resend(["dqpid/r1/never/sent"]) == 0
    state = topics.plant_state(RUN, "p1")
    assert view.resend([topics.meta(RUN), state, topics.meta(RUN)]) == 2
    logged = sink.made[topics.meta(RUN)].logged
    assert len(logged) == 3 and logged[1] == logged[2] == logged[0]  # once-only, again
    assert len(sink.made[state].logged) == 3  # a per-tick stream: its next tick comes soon
    assert view.resent == 2
    assert view.counts[topics.meta(RUN)] == 1  # served counts each message once


def test_the_topic_table_latches_what_is_not_a_per_tick_or_per_step_stream() -> None:
    latched = {spec.key.removeprefix(topics.PREFIX) for spec in topics.TOPICS if spec.latched}
    assert latched == {"replay/stats", "lifecycle/<service>/<id>", "heartbeat/<service>/<id>",
                       "control", "meta"}
