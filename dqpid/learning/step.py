"""`LearningStep`: one Double Q-PID learner's side of every learning step.

Per observation of step k (the plant's StepResult), in this order, in process and on the bus:

1. `learn(obs)` (k > 0, a decision pending): observe → draw the replay seed (every step, so the
   seed stream never depends on what is stored) → `replay.exchange(transition if stored, …)` →
   `agent.learn(transition, batch)`; the tables it created become Refinement events;
2. `act(k, obs, t_ns)` (k < steps): the gains for step k, published as GainCommand(k), then
   AgentStatus(k) with the reward and refinements of the learning just done;
3. `finish(steps, t_ns)` after the last learning: the final AgentStatus.

The agent is built with `local_replay=False`: the replay is the port's, never the agent's own.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from dqpid.core.agent import Agent, LearnReport
from dqpid.core.observation import StepObservation, Transition
from dqpid.learning.ports import Outbox, Replay
from dqpid.schemas.messages import AgentStatus, GainCommand, NoHarm, Refinement, wire_floats


@dataclass(frozen=True)
class Learned:
    """What one learning update did."""

    transition: Transition
    report: LearnReport
    refinements: tuple[Refinement, ...]  # tables the update created (zoom / move)


class LearningStep:
    """An agent, its replay and its outbox, stepped one observation at a time."""

    def __init__(self, agent: Agent, replay: Replay, outbox: Outbox, *, agent_id: str,
                 plant_id: str) -> None:
        self.agent, self.replay, self.outbox = agent, replay, outbox
        self.agent_id, self.plant_id = agent_id, plant_id
        self.last: Learned | None = None  # reported in the next AgentStatus, then cleared

    def learn(self, obs: StepObservation) -> Learned:
        """Learn from the pending decision's outcome `obs` (the next step's observation)."""
        agent = self.agent
        tables_before = [len(s.tree.tables) for s in agent.subs]
        transition = agent.observe(obs)
        seed = agent.next_sample_seed()
        prm = agent.params
        batch = self.replay.exchange(transition if agent.stores(transition) else None,
                                     prm.minibatch, seed, prm.cer)
        report = agent.learn(transition, batch=list(batch))
        self.last = Learned(transition, report, refinements_since(agent, tables_before))
        return self.last

    def act(self, step: int, obs: StepObservation, t_ns: int) -> np.ndarray:
        """The gains for `step`, answering `obs` (simulated time `t_ns`); published with the
        step's AgentStatus."""
        gains = self.agent.act(obs)
        self.outbox.command(GainCommand(agent_id=self.agent_id, plant_id=self.plant_id,
                                        step=step, gains=wire_floats(gains), t_ns=t_ns,
                                        wall_t_ns=time.time_ns()))
        self.publish_status(step, t_ns)
        return gains

    def finish(self, step: int, t_ns: int) -> None:
        """The AgentStatus after the run's last learning update."""
        self.publish_status(step, t_ns)

    def publish_status(self, step: int, t_ns: int) -> None:
        learned, self.last = self.last, None
        self.outbox.status(agent_status(self.agent, self.agent_id, step, t_ns, learned))


def refinements_since(agent: Agent, tables_before: list[int]) -> tuple[Refinement, ...]:
    """The tables created since each sub-learner had `tables_before[i]`, as Refinement events."""
    return tuple(
        Refinement(learner=i, parent=max(t.parent, 0), child=t.id, depth=t.depth,
                   centre=wire_floats(t.centre))
        for i, (sub, n) in enumerate(zip(agent.subs, tables_before, strict=True))
        for t in sub.tree.tables[n:]
    )


def agent_status(agent: Agent, agent_id: str, step: int, t_ns: int,
                 learned: Learned | None) -> AgentStatus:
    """The wire AgentStatus of `agent` at `step`; reward and refinements of `learned`."""
    st, subs = agent.status(), agent.subs
    reward = () if learned is None else tuple(float(r) for r in learned.transition.reward)
    return AgentStatus(
        agent_id=agent_id, step=step,
        reward=reward if all(math.isfinite(r) for r in reward) else (),
        epsilon=tuple(min(max(e, 0.0), 1.0) for e in st.epsilon),
        depth=st.depth, max_depth=tuple(s.tree.max_depth() for s in subs),
        tables=tuple(len(s.tree.tables) for s in subs),
        centroids=tuple(s.tree.centroid_count() for s in subs),
        actions=tuple(max(a, 0) for a in st.last_action), gains=st.gains,
        refinements=learned.refinements if learned is not None else (),
        skipped_foreign=st.skipped_foreign,
        no_harm=NoHarm(reverts=st.reverts, promotions=st.promotions, restores=st.restores,
                       changes=st.changes, incumbent=wire_floats(st.incumbent))
        if st.incumbent else None,
        t_ns=t_ns, wall_t_ns=time.time_ns(),
    )
