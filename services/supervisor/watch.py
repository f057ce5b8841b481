"""What the supervisor learns about a run's services over the bus, as plain data.

Filled from Lifecycle, AgentStatus and Heartbeat messages by the supervisor's loop (never by a
Zenoh callback); keys are "<kind>/<id>". Pure: no session, no clock but the monotonic times
it is handed or takes on a status.

A restarted agent's start is reported twice: "ready" (fresh, or resumed at a checkpoint's
  step) and, once it re-synchronised with its plant, a Lifecycle "running" that says where it
  joined and how many steps of learning were lost; the supervisor says that on its console and
  the summary's `starts` keeps it in place of the "ready" detail.

What it takes is checked first (defence in depth: the access rules and seals should already
have kept forgeries away): a Lifecycle or AgentStatus whose key names another service than
its payload, or a status beyond the run's steps, is rejected and counted in `rejects`; an
agent's "done" counts only once its own status says it completed every step (until then it is
held; one never confirmed is counted as "unconfirmed_done" by `unconfirmed`).
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

from dqpid import topics
from dqpid.bus import RejectCounter
from dqpid.errors import BusError
from dqpid.schemas.messages import REJOINED_AT, AgentStatus, Heartbeat, Lifecycle

log = logging.getLogger("dqpid.supervisor")


@dataclass
class Watch:
    """What the supervisor has learned about its children over the bus."""

    ready: set[str] = field(default_factory=set)  # "<kind>/<id>" ready since its last start
    ready_details: dict[str, list[str]] = field(default_factory=dict)  # one per ready event
    done: set[str] = field(default_factory=set)  # agents that finished their steps
    failed: dict[str, str] = field(default_factory=dict)  # key -> detail
    stopped_detail: dict[str, str] = field(default_factory=dict)
    last_status: dict[str, AgentStatus] = field(default_factory=dict)
    last_progress: float = field(default_factory=time.monotonic)
    # key -> (monotonic time heard, the beating pid; 0: not given)
    last_beat: dict[str, tuple[float, int]] = field(default_factory=dict)
    scenario_sha256: dict[str, str] = field(default_factory=dict)  # key -> as its "ready" said
    versions: dict[str, str] = field(default_factory=dict)  # key -> DQPID version, as it said
    steps: int = 0  # the run's steps: a "done" must agree with them (0: not checked)
    rejects: RejectCounter = field(default_factory=RejectCounter)
    held_done: set[str] = field(default_factory=set)  # "done" before the status agreed

    def on_status(self, st: AgentStatus, key: str = "") -> bool:
        """Take an agent's status (False: rejected and counted)."""
        if key and _named(key, "agent") != st.agent_id:
            self.rejects.add("key_mismatch")
            return False
        if self.steps and st.step > self.steps:
            self.rejects.add("beyond_steps")
            return False
        self.last_status[st.agent_id] = st
        self.last_progress = time.monotonic()
        done = f"agent/{st.agent_id}"
        if done in self.held_done and self.completed(done):
            self.held_done.discard(done)
            self.done.add(done)
        return True

    def on_heartbeat(self, beat: Heartbeat, topic: str = "") -> None:
        key = f"{beat.service}/{beat.id}"
        if topic and _named(topic, "service", "id") != key:
            self.rejects.add("key_mismatch")  # would keep another, hung, service "alive"
            return
        self.last_beat[key] = (time.monotonic(), beat.pid)

    def completed(self, key: str) -> bool:
        """Whether agent `key`'s own newest status reports the run's last step."""
        st = self.last_status.get(key.split("/", 1)[1])
        return not self.steps or (st is not None and st.step >= self.steps)

    def unconfirmed(self) -> int:
        """Count the "done" reports no status ever confirmed (once, when the run ends)."""
        n, self.held_done = len(self.held_done), set()
        if n:
            self.rejects.add("unconfirmed_done", n)
        return n

    def on_lifecycle(self, ev: Lifecycle, topic: str = "") -> None:
        key = f"{ev.service}/{ev.id}"
        if topic and _named(topic, "service", "id") != key:
            self.rejects.add("key_mismatch")  # a report in another service's name
            return
        if ev.state == "ready":
            self.ready.add(key)
            self.ready_details.setdefault(key, []).append(ev.detail)
            if ev.scenario_sha256:
                self.scenario_sha256[key] = ev.scenario_sha256
            if ev.version:
                self.versions[key] = ev.version
        elif ev.state == "running":
            self.ready.add(key)
            if ev.service == "agent" and ev.detail.startswith(REJOINED_AT):
                # What the agent's latest start came to: it replaces that start's "ready"
                # detail ("resumed at step 50") in the summary's `starts`.
                starts = self.ready_details.setdefault(key, [""])
                starts[-1] = ev.detail
                lost = not ev.detail.endswith("no learning lost")
                log.log(logging.WARNING if lost else logging.INFO, "%s is %s", ev.id, ev.detail)
        elif ev.state == "stopping" and ev.detail == "done":
            (self.done if self.completed(key) else self.held_done).add(key)
        elif ev.state == "failed":
            self.failed[key] = ev.detail
            self.stopped_detail[key] = ev.detail
        elif ev.state == "stopped":
            self.stopped_detail[key] = ev.detail


def _named(topic: str, *parts: str) -> str:
    """The placeholders `parts` of a concrete key, joined by '/' ("" if it is no DQPID key)."""
    try:
        _, found = topics.match(topic)
    except BusError:
        return ""
    return "/".join(found.get(p, "") for p in parts)
