"""What the replay service tests share: a stats reader, a probe for the queryable, agents."""

from __future__ import annotations

import queue
import time
from collections.abc import Callable

import msgspec.structs as ms
import pytest
import zenoh

from dqpid import topics
from dqpid.bus import Subscription, request
from dqpid.errors import BusError
from dqpid.schemas.examples import example_transition
from dqpid.schemas.messages import ReplayStats, SampleReply, SampleRequest, Transition


def transition(source: str, seq: int) -> Transition:
    """A transition that differs from every other one in its values, not only in seq."""
    return ms.replace(example_transition(seq=seq, source=source), reward=(seq / 1000.0,),
                      y=(0.001 * seq, -0.05))


def wait_stats(sub: Subscription[ReplayStats], cond: Callable[[ReplayStats], bool],
               what: str, timeout_s: float = 15.0) -> ReplayStats:
    """The first published stats for which `cond` holds (fails with the last seen otherwise)."""
    deadline = time.monotonic() + timeout_s
    last: ReplayStats | None = None
    while time.monotonic() < deadline:
        try:
            last = sub.inbox.get(timeout=0.1).message
        except queue.Empty:
            continue
        if cond(last):
            return last
    pytest.fail(f"replay stats never showed {what} within {timeout_s} s; last: {last}")


def wait_queryable(session: zenoh.Session, run: str, learner: str = "probe",
                   timeout_s: float = 15.0) -> None:
    """Until this session's queries on `learner`'s key reach the replay service (routing takes
    a moment); the probe stores and draws nothing."""
    probe = SampleRequest(learner_id=learner, n=0, seed=0, scope="own")
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            request(session, topics.replay_sample(run, learner), probe, SampleReply,
                    timeout_s=2.0)
            return
        except BusError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.05)
