"""What a learning step needs from outside, as Protocols, with in-memory implementations.

`Replay.exchange` is the whole per-step contract with a replay memory: store the step's
transition (when the learner keeps it), then draw a minibatch with the learner's seed. The
in-memory `LocalReplay` is the reference: a replay service that follows `dqpid.core.replay`'s
determinism contract over this learner's transitions gives the same batches, so a lockstep run
equals `dqpid sim` bit for bit.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Protocol

from dqpid.core.observation import Transition
from dqpid.core.replay import ReplayBuffer
from dqpid.schemas.messages import AgentStatus, GainCommand


class Replay(Protocol):
    def exchange(self, store: Transition | None, n: int, seed: int, cer: bool
                 ) -> Sequence[Transition]:
        """Store `store` (None: nothing this step), then a minibatch of `n` drawn with `seed`
        (empty while no more than `n` are held, or when the replay cannot answer)."""
        ...


class Outbox(Protocol):
    """Where the step's messages go: the bus in a service, a recording or nowhere in process."""

    def command(self, cmd: GainCommand) -> None: ...

    def status(self, status: AgentStatus) -> None: ...


class LocalReplay:
    """The learner's own bounded buffer (what `dqpid sim` uses)."""

    def __init__(self, capacity: int) -> None:
        self.buffer: ReplayBuffer[Transition] = ReplayBuffer(capacity)

    def exchange(self, store: Transition | None, n: int, seed: int, cer: bool
                 ) -> list[Transition]:
        if store is not None:
            self.buffer.append(store)
        return self.buffer.sample(n, seed, cer)


class NoOutbox:
    """Drops every message (an unrecorded in-process run)."""

    def command(self, cmd: GainCommand) -> None:
        pass

    def status(self, status: AgentStatus) -> None:
        pass


class ListOutbox:
    """Keeps every message in order (tests, and anyone who wants them afterwards)."""

    def __init__(self) -> None:
        self.messages: list[GainCommand | AgentStatus] = []

    def command(self, cmd: GainCommand) -> None:
        self.messages.append(cmd)

    def status(self, status: AgentStatus) -> None:
        self.messages.append(status)
