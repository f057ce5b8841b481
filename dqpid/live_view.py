"""What a live view serves: the run's messages on the MCAP's channels, plus plot-ready ones.

Every message goes out on its own key (topic) with the recording's JSON Schema and JSON bytes
(`dqpid.<tag>`, the same `to_json_bytes`), so a Foxglove layout made on a recording works on a
live run and back. Like the recording, a PlantState also gives a foxglove.PoseInFrame on
`plant/<plant>/pose`; the live view adds `plant/<plant>/tracking` (per DOF: set point,
measurement, error, gains) and `agent/<agent>/learning` (per learner: reward, epsilon, depth),
see `dqpid.schemas.live`.

Log times: a message's own wall stamp (`wall_t_ns`: a PlantState's is its tick's) when it has
one, else when it was received, so live plots move at the control rate.

Latched: the newest message of each channel of a latched row of the topic table (`meta`,
`control`, lifecycle, heartbeats, replay stats: not the per-tick and per-step streams) is kept,
and `resend(topics)` logs it again when a viewer subscribes to one of those topics (the sink
reports subscriptions). So a viewer that opens a panel on `meta` mid-run sees the run's
RunMetadata, which goes out once, and such a channel's first message is not lost to the moment
between its advertisement and the viewer's subscription. A viewer already subscribed may
receive that message once more when another subscribes. A stream's first message can still be
missed that way; its next one is a tick or a step later.

The transport is a `ChannelSink` (the Foxglove SDK's server in the live service, a list in
tests). Only the types the topic table allows on a key are served; anything else is counted
by reason, never raised. Not thread-safe: one owner (the live service's loop) calls it.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Iterable
from typing import Any, Protocol

import msgspec

from dqpid import topics
from dqpid.recording import SCHEMA_PREFIX, payload_tags
from dqpid.schemas.foxglove import POSE_IN_FRAME, POSE_IN_FRAME_SCHEMA, pose_from_state
from dqpid.schemas.live import (
    AgentLearning,
    PlantTracking,
    learning_from_status,
    tracking_from_state,
)
from dqpid.schemas.messages import (
    AgentStatus,
    Message,
    PlantState,
    json_schema_for,
    tag_of,
    to_json_bytes,
)
from dqpid.schemas.plant import DEFAULT_DOFS

LIVE_PREFIX = "dqpid.live."


class Channel(Protocol):
    def log(self, data: bytes, log_time_ns: int) -> None: ...


class ChannelSink(Protocol):
    """Makes one channel per topic: JSON messages with a JSON Schema named `schema_name`."""

    def channel(self, topic: str, schema_name: str, schema: bytes) -> Channel: ...


class LiveView:
    """Maps a run's messages to channels of a sink (see the module docstring)."""

    def __init__(self, sink: ChannelSink, run: str,
                 dofs: tuple[str, ...] = DEFAULT_DOFS) -> None:
        self.sink = sink
        self.run = run
        self.dofs = dofs  # the scenario's tuned DOFs, which name the per-DOF lines
        self.counts: dict[str, int] = {}  # messages served per topic
        self.dropped: dict[str, int] = {}  # by reason: unknown_topic, wrong_type
        self._channels: dict[tuple[str, str], Channel] = {}
        # The newest (data, log time) of each latched channel, by topic then schema name.
        self._latest: dict[str, dict[str, tuple[bytes, int]]] = {}
        self.resent = 0  # newest messages logged again for a new subscriber
        self._payloads: dict[str, frozenset[str]] = {}
        self._latched: dict[str, bool] = {}  # per topic, from its row of the table
        self._derived: dict[tuple[str, str], str] = {}  # (what, id) -> key

    def publish(self, topic: str, msg: Message, received_wall_ns: int) -> bool:
        """Serve one message (and what derives from it); False if refused (counted)."""
        reason = self._refusal(topic, msg)
        if reason is not None:
            self.dropped[reason] = self.dropped.get(reason, 0) + 1
            return False
        log_ns = getattr(msg, "wall_t_ns", 0) or received_wall_ns
        cls = type(msg)
        self._send(topic, SCHEMA_PREFIX + tag_of(cls), lambda: json_schema_for(cls),
                   to_json_bytes(msg), log_ns, latch=self._latched[topic])
        if isinstance(msg, PlantState):
            pid = msg.plant_id
            self._send(self._key("pose", pid), POSE_IN_FRAME, lambda: POSE_IN_FRAME_SCHEMA,
                       to_json_bytes(pose_from_state(msg, log_ns)), log_ns)
            self._send(self._key("tracking", pid), LIVE_PREFIX + "PlantTracking",
                       lambda: json_schema_for(PlantTracking),
                       msgspec.json.encode(tracking_from_state(msg, self.dofs)), log_ns)
        elif isinstance(msg, AgentStatus):
            self._send(self._key("learning", msg.agent_id), LIVE_PREFIX + "AgentLearning",
                       lambda: json_schema_for(AgentLearning),
                       msgspec.json.encode(learning_from_status(msg, self.dofs)), log_ns)
        return True

    def _key(self, what: str, ident: str) -> str:
        # Built once per id: building and checking a key costs as much as encoding a message.
        if (what, ident) not in self._derived:
            build = {"pose": topics.plant_pose, "tracking": topics.plant_tracking,
                     "learning": topics.agent_learning}[what]
            self._derived[what, ident] = build(self.run, ident)
        return self._derived[what, ident]

    def _refusal(self, topic: str, msg: Message) -> str | None:
        if topic not in self._payloads:
            self._payloads[topic] = payload_tags(topic)
            self._latched[topic] = bool(self._payloads[topic]) and topics.match(topic)[0].latched
        allowed = self._payloads[topic]
        if not allowed:
            return "unknown_topic"
        return None if tag_of(type(msg)) in allowed else "wrong_type"

    def _send(self, topic: str, schema_name: str, schema: Callable[[], dict[str, Any]],
              data: bytes, log_ns: int, latch: bool = False) -> None:
        key = (topic, schema_name)
        if key not in self._channels:
            self._channels[key] = self.sink.channel(topic, schema_name,
                                                    json.dumps(schema()).encode())
        self._channels[key].log(data, log_ns)
        if latch:
            self._latest.setdefault(topic, {})[schema_name] = (data, log_ns)
        self.counts[topic] = self.counts.get(topic, 0) + 1

    def resend(self, subscribed: Iterable[str]) -> int:
        """Log the newest message of each latched channel on these topics again (a viewer
        subscribed to them just now); how many went out. Other topics are skipped."""
        sent = 0
        for topic in subscribed:
            for schema_name, (data, log_ns) in self._latest.get(topic, {}).items():
                self._channels[topic, schema_name].log(data, log_ns)
                sent += 1
        self.resent += sent
        return sent
