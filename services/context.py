"""The handles a service body works with: its session, stop event, scenario, reports.

`ServiceContext` is what `run_service` (runtime.py) hands a body. The body's loop calls
`ctx.beat()` on every pass, which publishes a Heartbeat at most every HEARTBEAT_S, so the
supervisor can tell a stuck loop from a waiting one (a stuck loop's Zenoh threads keep its
liveliness token alive). Bad input never raises out of a callback; bodies count it in
`ctx.rejects` and their figures in `ctx.counters`, both reported when the service stops.
"""

from __future__ import annotations

import argparse
import functools
import os
import threading
import time
from dataclasses import dataclass, field

import zenoh

from dqpid import __version__
from dqpid.bus import Publisher, RejectCounter, Seal
from dqpid.schemas.messages import Heartbeat, Lifecycle, ServiceState
from dqpid.schemas.scenario import Scenario, scenario_digest

HEARTBEAT_S = 1.0  # a service loop's heartbeat period (the topic table's "1 Hz wall")


@dataclass
class ServiceContext:
    """Handles a service body works with."""

    name: str
    args: argparse.Namespace
    session: zenoh.Session
    stop: threading.Event
    scenario: Scenario | None
    # The run's seal (None: not given): control samples without it are refused as "unsealed".
    seal: Seal | None = None
    rejects: RejectCounter = field(default_factory=RejectCounter)
    # Service-specific figures reported when the service stops (e.g. replay_skipped).
    counters: dict[str, int] = field(default_factory=dict)
    # Set when the run's RunControl "stop" arrived and --standalone was given (standalone.py).
    run_stopped: threading.Event = field(default_factory=threading.Event)
    _lifecycle: Publisher | None = None
    _heartbeat: Publisher | None = None
    _beats: int = 0
    _next_beat: float = 0.0  # monotonic time of the next heartbeat
    _ready_detail: str | None = None  # the detail of "ready" while it is the latest state
    # Held while a state is published, so a repeated "ready" never follows a later state.
    _state_lock: threading.RLock = field(default_factory=threading.RLock)

    @functools.cached_property
    def scenario_sha256(self) -> str:
        """What every "ready" carries (the scenario never changes while the service runs)."""
        return "" if self.scenario is None else scenario_digest(self.scenario)

    @property
    def run(self) -> str:
        return str(self.args.run)

    @property
    def id(self) -> str:
        return str(self.args.id)

    def lifecycle(self, state: ServiceState, detail: str = "") -> None:
        with self._state_lock:
            self._ready_detail = detail if state == "ready" else None
            if self._lifecycle is not None:
                ready = state == "ready"
                self._lifecycle.put(
                    Lifecycle(
                        service=self.name, id=self.id, state=state, detail=detail,
                        wall_t_ns=time.time_ns(),
                        scenario_sha256=self.scenario_sha256 if ready else "",
                        version=__version__ if ready else "",
                    )
                )

    def beat(self) -> None:
        """Publish a Heartbeat if HEARTBEAT_S have passed since the last one.

        Call it from the service's own loop (never from another thread): a heartbeat means the
        loop still runs. Cheap enough for every pass (one clock read when nothing is due).
        """
        now = time.monotonic()
        if now < self._next_beat or self._heartbeat is None:
            return
        self._next_beat = now + HEARTBEAT_S
        self._beats += 1
        self._heartbeat.put(Heartbeat(service=self.name, id=self.id, seq=self._beats,
                                      wall_t_ns=time.time_ns(), pid=os.getpid()))

    def announce_ready(self) -> None:
        """Repeat the "ready" report if it is still the latest state (--standalone)."""
        with self._state_lock:
            if self._ready_detail is not None:
                self.lifecycle("ready", self._ready_detail)

