"""LearningStep against its in-memory ports: the same learning as the core's own local replay,
and the messages a recording needs, in the order the services publish them."""

from __future__ import annotations

import msgspec
import numpy as np
import pytest

from dqpid.core.agent import Agent
from dqpid.core.observation import Transition
from dqpid.core.params import AgentParams, preset
from dqpid.learning.ports import ListOutbox, LocalReplay
from dqpid.learning.step import LearningStep
from dqpid.schemas.messages import AgentStatus, GainCommand
from tests.core.toy_plant import ToyLoop

STEPS = 120


def params(name: str = "original") -> AgentParams:
    """A preset that refines and replays within a short run."""
    return msgspec.structs.replace(preset(name), n_invariance=3, minibatch=4)


@pytest.mark.parametrize("name", ["original", "recommended"])
def test_the_step_learns_exactly_as_the_cores_local_replay(name: str) -> None:
    local = Agent(params(name), seed=7)
    ported = Agent(params(name), seed=7, local_replay=False)
    step = LearningStep(ported, LocalReplay(ported.params.replay_capacity), ListOutbox(),
                        agent_id="agent0", plant_id="plant0")
    loop_a, loop_b = ToyLoop(seed=3), ToyLoop(seed=3)
    obs_a, obs_b = loop_a.initial(), loop_b.initial()
    for k in range(STEPS):
        gains_a = local.act(obs_a)
        gains_b = step.act(k, obs_b, 0)
        assert gains_a.tolist() == gains_b.tolist()
        obs_a, obs_b = loop_a.run(gains_a), loop_b.run(gains_b)
        report_a = local.learn(local.observe(obs_a))
        learned = step.learn(obs_b)
        assert report_a.stored == ported.stores(learned.transition)  # the port stored it
        assert report_a == msgspec.structs.replace(learned.report, stored=report_a.stored)
    assert local.status() == ported.status()
    assert local.status().refinements > 0  # the run refined, so the comparison covered it


class CountingReplay(LocalReplay):
    """A local replay that remembers what it was asked."""

    def __init__(self, capacity: int) -> None:
        super().__init__(capacity)
        self.calls: list[tuple[int | None, int, int, bool]] = []

    def exchange(self, store: Transition | None, n: int, seed: int, cer: bool
                 ) -> list[Transition]:
        self.calls.append((None if store is None else store.seq, n, seed, cer))
        return super().exchange(store, n, seed, cer)


def test_every_learning_step_makes_one_exchange_storing_what_the_agent_keeps() -> None:
    agent = Agent(params("recommended"), seed=11, local_replay=False)
    replay = CountingReplay(100)
    step = LearningStep(agent, replay, ListOutbox(), agent_id="a", plant_id="p")
    loop = ToyLoop(seed=1)
    obs, stored = loop.initial(), []
    for k in range(40):
        step.act(k, obs, 0)
        obs = loop.run(agent.gains)
        learned = step.learn(obs)
        stored.append(learned.transition.seq if agent.stores(learned.transition) else None)
    assert [c[0] for c in replay.calls] == stored
    assert len({c[2] for c in replay.calls}) == 40  # a fresh seed every step, stored or not
    assert {(c[1], c[3]) for c in replay.calls} == {(agent.params.minibatch, agent.params.cer)}
    assert len(replay.buffer) == sum(s is not None for s in stored)


def test_the_outbox_gets_each_steps_command_then_its_status_and_a_final_status() -> None:
    agent = Agent(params("original"), seed=5, local_replay=False)
    out = ListOutbox()
    step = LearningStep(agent, LocalReplay(50), out, agent_id="agent3", plant_id="plant3")
    loop = ToyLoop(seed=2)
    obs = loop.initial()
    rewards, created = [], 0
    for k in range(30):
        step.act(k, obs, k * 1_000_000_000)
        obs = loop.run(agent.gains)
        learned = step.learn(obs)
        rewards.append(learned.transition.reward)
        created += len(learned.refinements)
    step.finish(30, 30_000_000_000)
    kinds = [type(m).__name__ for m in out.messages]
    assert kinds == ["GainCommand", "AgentStatus"] * 30 + ["AgentStatus"]
    commands = [m for m in out.messages if isinstance(m, GainCommand)]
    statuses = [m for m in out.messages if isinstance(m, AgentStatus)]
    assert [c.step for c in commands] == list(range(30))
    assert all(c.agent_id == "agent3" and c.plant_id == "plant3" for c in commands)
    assert [s.step for s in statuses] == [*range(30), 30]
    assert statuses[0].reward == ()  # nothing learned before the first decision
    assert [s.reward for s in statuses[1:]] == [tuple(r) for r in rewards]
    assert sum(len(s.refinements) for s in statuses) == created
    assert agent.status().tables - len(agent.subs) == created  # beyond one root per learner
    assert np.isclose(commands[-1].t_ns, 29e9)
