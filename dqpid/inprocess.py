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
from dqpid.core.observation import StepObservation, Transition
from dqpid.plants.loop import ControlLoop, StepResult
from dqpid.schemas.scenario import Scenario
from dqpid.seeding import stream

Baseline = Literal["fixed-initial", "fixed-tuned", "fixed-autotune"]
Progress = Callable[[int, dict[str, Any]], None]


class StepObserver(Protocol):
    """Sees the run at the points where the distributed services publish (e.g. a recorder)."""

    def decided(self, step: int, obs: StepObservation, agent: Agent) -> None:
        """The agent chose step `step`'s gains answering `obs` (never called without agent)."""

    def stepped(self, step: int, res: StepResult, transition: Transition | None) -> None:
        """Step `step` ran and the agent (if any) learned from it."""


class _NoObserver:
    def decided(self, step: int, obs: StepObservation, agent: Agent) -> None:
        pass

    def stepped(self, step: int, res: StepResult, transition: Transition | None) -> None:
        pass


@dataclass
class InprocessResult:
    summary: dict[str, Any]
    trace: RunTrace
    agent: Agent | None


def make_agent(scenario: Scenario, index: int = 0) -> Agent:
    """The learner of a scenario, seeded from the run's seed (the same in every process)."""
    return Agent(
        scenario.agent,
        n_dof=2,
        seed=stream(scenario.seed, "agent", index),
        learner_id=f"agent{index}",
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
    observer: StepObserver | None = None,
) -> InprocessResult:
    """Run a scenario for `scenario.steps` learning steps and summarise it."""
    seen: StepObserver = observer if observer is not None else _NoObserver()
    loop = ControlLoop(scenario, seed=stream(scenario.seed, "plant"))
    agent = make_agent(scenario) if baseline is None else None
    fixed = None if baseline is None else baseline_gains(scenario, baseline)
    trace = RunTrace()
    obs = loop.reset()
    start = time.perf_counter()
    for step in range(scenario.steps):
        if agent is None:
            assert fixed is not None
            res = loop.step(fixed)
            record_step(trace, res, 0, _fixed_step_extra(fixed))
            seen.stepped(step, res, None)
            obs = res.observation()
            continue
        gains = agent.act(obs)
        seen.decided(step, obs, agent)
        depth = max(agent.status().depth)  # depth of the tables this step's action came from
        res = loop.step(gains)
        obs = res.observation()
        transition = agent.observe(obs)
        agent.learn(transition)
        seen.stepped(step, res, transition)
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
