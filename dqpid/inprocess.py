"""The in-process run: plant, low-level PID and learner in one process, no Zenoh.

This is the reference the distributed system must reproduce: `dqpid run` in lockstep mode gives
the same metrics for the same scenario and seed. A baseline runs the same loop with gains held
fixed (the learner's random initial gains, or tuned gains) and no learning.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal, Protocol

import numpy as np

from dqpid import __version__
from dqpid.analysis.trace import RunTrace, summarize_run
from dqpid.core.agent import Agent
from dqpid.core.observation import StepObservation
from dqpid.learning.ports import LocalReplay, NoOutbox, Outbox
from dqpid.learning.step import LearningStep
from dqpid.plants.loop import ControlLoop, StepResult
from dqpid.schemas.messages import sim_time_ns
from dqpid.schemas.scenario import Scenario
from dqpid.seeding import stream

Baseline = Literal["fixed-initial", "fixed-tuned", "fixed-autotune", "adaptive"]
Progress = Callable[[int, dict[str, Any]], None]
PLANT_ID, AGENT_ID = "plant0", "agent0"  # the ids of a `dqpid run` with one pair


class RunObserver(Outbox, Protocol):
    """Sees the run where the distributed services publish (e.g. a recorder): the agent's
    messages through `Outbox`, the plant's through these two."""

    def started(self, obs: StepObservation) -> None:
        """The plant was reset: StepResult(0), before the first decision (agent runs only)."""

    def stepped(self, step: int, res: StepResult) -> None:
        """Step `step` ran: StepResult(step + 1), then its ticks."""


class _NoObserver(NoOutbox):
    def started(self, obs: StepObservation) -> None:
        pass

    def stepped(self, step: int, res: StepResult) -> None:
        pass


@dataclass
class InprocessResult:
    summary: dict[str, Any]
    trace: RunTrace
    agent: Agent | None


def make_agent(scenario: Scenario, index: int = 0, *, local_replay: bool = True) -> Agent:
    """The learner of a scenario, seeded from the run's seed (the same in every process)."""
    return Agent(
        scenario.agent,
        n_dof=2,
        seed=stream(scenario.seed, "agent", index),
        learner_id=f"agent{index}",
        local_replay=local_replay,
    )


def baseline_gains(scenario: Scenario, baseline: Baseline) -> np.ndarray:
    """The fixed gains a baseline holds for the whole run."""
    if baseline == "fixed-initial":
        return make_agent(scenario).root_gains.copy()
    from dqpid.plants.tuning import cached_gains

    method: Literal["grid", "relay"] = "grid" if baseline == "fixed-tuned" else "relay"
    if baseline == "fixed-tuned" and scenario.tuned_gains:
        return np.asarray(scenario.tuned_gains, dtype=np.float64)
    return cached_gains(scenario, method)


def record_step(trace: RunTrace, res: StepResult, depth: int, extra: dict[str, Any]) -> None:
    n = len(res.t_s)
    trace.add_ticks(
        t_s=res.t_s,
        ref=res.ref,
        y_raw=res.y_raw,
        y_filt=res.y_filt,
        u=res.u,
        pose=res.pose,
        gains=res.gains,
        depth=np.full(n, float(depth)),
    )
    trace.add_step(step_t_s=float(res.t_s[-1]), **extra)


def run_inprocess(
    scenario: Scenario,
    *,
    baseline: Baseline | None = None,
    progress: Progress | None = None,
    observer: RunObserver | None = None,
) -> InprocessResult:
    """Run a scenario for `scenario.steps` learning steps and summarise it."""
    seen: RunObserver = observer if observer is not None else _NoObserver()
    if baseline == "adaptive":  # gains from an online model-based tuner, not held fixed
        from dqpid.inprocess_adaptive import run_adaptive

        return run_adaptive(scenario, seen)
    loop = ControlLoop(scenario, seed=stream(scenario.seed, "plant"))
    trace = RunTrace()
    obs = loop.reset()
    start = time.perf_counter()
    if baseline is not None:
        fixed = baseline_gains(scenario, baseline)
        for step in range(scenario.steps):
            res = loop.step(fixed)
            record_step(trace, res, 0, _fixed_step_extra(fixed))
            seen.stepped(step, res)
        wall = time.perf_counter() - start
        return InprocessResult(summarize_inprocess(scenario, trace, None, baseline, wall),
                               trace, None)
    agent = make_agent(scenario, local_replay=False)
    learner = LearningStep(agent, LocalReplay(agent.params.replay_capacity), seen,
                           agent_id=AGENT_ID, plant_id=PLANT_ID)
    seen.started(obs)
    t_ns = 0
    for step in range(scenario.steps):
        gains = learner.act(step, obs, t_ns)
        depth = max(agent.status().depth)  # depth of the tables this step's action came from
        res = loop.step(gains)
        seen.stepped(step, res)
        obs, t_ns = res.observation(), sim_time_ns(res.t_s[-1])
        transition = learner.learn(obs).transition
        status = agent.status()
        extra = {
            "reward": list(transition.reward),
            "epsilon": float(np.mean(status.epsilon)),
            "max_depth": status.max_depth,
            "tables": status.tables,
            "centroids": status.centroids,
        }
        record_step(trace, res, depth, extra)
        if progress is not None:
            progress(step, extra)
    learner.finish(scenario.steps, t_ns)
    wall = time.perf_counter() - start
    summary = summarize_inprocess(scenario, trace, agent, baseline, wall)
    return InprocessResult(summary=summary, trace=trace, agent=agent)


def _fixed_step_extra(gains: np.ndarray) -> dict[str, Any]:
    return {"reward": [0.0], "epsilon": 0.0, "max_depth": 0, "tables": 0, "centroids": 0}


def summarize_inprocess(
    scenario: Scenario,
    trace: RunTrace,
    agent: Agent | None,
    baseline: str | None,
    wall_time_s: float,
) -> dict[str, Any]:
    info: dict[str, Any] = {}
    if agent is not None:
        status = agent.status()
        info = {
            "max_depth": status.max_depth,
            "tables": status.tables,
            "centroids": status.centroids,
            "refinements": status.refinements,
        }
    arrays = trace.arrays()
    if agent is None:
        arrays.pop("reward", None)
    return summarize_run(
        scenario,
        arrays,
        baseline=baseline,
        wall_time_s=wall_time_s,
        version=__version__,
        agent=info,
    )
