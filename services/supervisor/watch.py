"""What the supervisor learns about a run's services over the bus, as plain data.

Filled from Lifecycle, AgentStatus and Heartbeat messages by the supervisor's loop (never by a
Zenoh callback); keys are "<kind>/<id>". Pure: no session, no clock but the monotonic times
it is handed or takes on a status.

A restarted agent's start is reported twice: "ready" (fresh, or resumed at a checkpoint's
  step) and, once it re-synchronised with its plant, a Lifecycle "running" that says where it
  joined and how many steps of learning were lost; the supervisor says that on its console and
  the summary's `starts` keeps it in place of the "ready" detail.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

from dqpid.schemas.messages import REJOINED_AT, AgentStatus, Lifecycle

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

    def on_lifecycle(self, ev: Lifecycle) -> None:
        key = f"{ev.service}/{ev.id}"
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
            self.done.add(key)
        elif ev.state == "failed":
            self.failed[key] = ev.detail
            self.stopped_detail[key] = ev.detail
        elif ev.state == "stopped":
            self.stopped_detail[key] = ev.detail
