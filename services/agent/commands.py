"""What an agent sends its plant: GainCommands, the newest kept for re-sending, and statuses.

It is the learning step's `Outbox` on the bus. The first command waits until the plant's
subscription is known (a put nobody is known to want is dropped); every later one goes at once.
"""

from __future__ import annotations

import time

import numpy as np
import zenoh

from dqpid import topics
from dqpid.bus import Publisher, Seal
from dqpid.schemas.messages import AgentStatus, GainCommand, wire_floats

MATCH_WAIT_S = 5.0


class Commands:
    def __init__(self, session: zenoh.Session, run: str, agent_id: str, plant_id: str,
                 seal: Seal | None = None) -> None:
        self.agent_id, self.plant_id = agent_id, plant_id
        # Sealed (dqpid.bus.seal): the plant and the supervisor take only the run's own.
        self.gains_pub = Publisher(session, topics.agent_gains(run, agent_id), seal=seal)
        self.status_pub = Publisher(session, topics.agent_status(run, agent_id), seal=seal)
        self.last: GainCommand | None = None  # the newest command (None: none, or run done)
        self.sent_at = time.monotonic()  # when a command last went out

    def close(self) -> None:
        self.status_pub.close()
        self.gains_pub.close()

    def make(self, step: int, gains: np.ndarray, t_ns: int) -> GainCommand:
        return GainCommand(agent_id=self.agent_id, plant_id=self.plant_id, step=step,
                           gains=wire_floats(gains), t_ns=t_ns, wall_t_ns=time.time_ns())

    def command(self, cmd: GainCommand) -> None:
        """Publish a command and keep it for re-sending."""
        if self.last is None:
            self.gains_pub.wait_matched(MATCH_WAIT_S)
        self.last, self.sent_at = cmd, time.monotonic()
        self.gains_pub.put(cmd)

    def status(self, status: AgentStatus) -> None:
        self.status_pub.put(status)

    def resend(self, fallback: GainCommand | None) -> bool:
        """Re-send the newest command, else `fallback` (None: nothing to send); True if sent."""
        cmd = self.last if self.last is not None else fallback
        if cmd is None:
            return False
        self.gains_pub.put(cmd)
        self.sent_at = time.monotonic()
        return True
