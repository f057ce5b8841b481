"""The in-process run of the adaptive baseline (`--baseline adaptive`): the scenario's loop with
gains from `dqpid.plants.adaptive.AdaptivePiTuner` instead of a learner.

The run begins with the same autotune prefix as `--baseline fixed-autotune` (its time and IAE
count); the tuner identifies its model from the prefix's ticks too (the relay excites the
plant well), starts from the relay's gains (clipped to [0, gain_max]) and then changes gains
only at learning-step boundaries, from what the loop recorded
during the step (filtered measurement and PID output), so it meets the learner on equal terms.
The trace holds the gains in force at every tick and the summary has the fields of every other
baseline.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import Any

import numpy as np

from dqpid.analysis.trace import RunTrace
from dqpid.core.observation import StepObservation
from dqpid.inprocess import (
    InprocessResult,
    RunObserver,
    record_step,
    run_autotune,
    summarize_inprocess,
)
from dqpid.plants.adaptive import AdaptivePiTuner, AdaptiveSettings
from dqpid.plants.loop import N_DOF, ControlLoop
from dqpid.plants.loop import StepResult as LoopStep
from dqpid.schemas.messages import AgentStatus, GainCommand
from dqpid.schemas.scenario import Scenario
from dqpid.seeding import stream

BASELINE = "adaptive"


def make_tuner(scenario: Scenario, gains: Sequence[float],
               settings: AdaptiveSettings | None = None) -> AdaptivePiTuner:
    """The scenario's tuner, starting from `gains` (the relay autotune's)."""
    return AdaptivePiTuner(np.asarray(gains, dtype=np.float64), n_dof=N_DOF,
                           dt_s=scenario.timing.control_dt_s, u_max=scenario.timing.u_max,
                           gain_max=scenario.agent.gain_max, settings=settings)


def run_adaptive(scenario: Scenario, observer: RunObserver, *,
                 settings: AdaptiveSettings | None = None) -> InprocessResult:
    """Run `scenario.steps` learning steps with the adaptive tuner choosing each step's gains."""
    loop = ControlLoop(scenario, seed=stream(scenario.seed, "plant"))
    trace = RunTrace()
    start = time.perf_counter()
    first = loop.reset()
    prefix = _PrefixFeed(observer)
    tuned = run_autotune(loop, trace, prefix)
    tuner = make_tuner(scenario, tuned.gains, settings)
    tuner.start(first.y)
    for res in prefix.steps:
        tuner.observe(res.y_filt, res.u)
    gains = tuner.gains.copy()
    for step in range(scenario.steps):
        res = loop.step(gains)
        record_step(trace, res, 0, _step_extra())
        observer.stepped(step, res)
        tuner.observe(res.y_filt, res.u)
        gains = tuner.retune()
    wall = time.perf_counter() - start
    summary = summarize_inprocess(scenario, trace, None, BASELINE, wall, loop)
    summary["agent"]["retunes"] = tuner.retunes.tolist()
    return InprocessResult(summary=summary, trace=trace, agent=None)


class _PrefixFeed:
    """Passes the prefix on to the run's observer and keeps its steps for the tuner."""

    def __init__(self, observer: RunObserver) -> None:
        self.observer = observer
        self.steps: list[LoopStep] = []

    def autotuned(self, res: LoopStep) -> None:
        self.steps.append(res)
        self.observer.autotuned(res)

    def command(self, cmd: GainCommand) -> None:
        self.observer.command(cmd)

    def status(self, status: AgentStatus) -> None:
        self.observer.status(status)

    def started(self, obs: StepObservation, autotune_gains: tuple[float, ...]) -> None:
        self.observer.started(obs, autotune_gains)

    def stepped(self, step: int, res: LoopStep) -> None:
        self.observer.stepped(step, res)


def _step_extra() -> dict[str, Any]:
    return {"reward": [0.0], "epsilon": 0.0, "max_depth": 0, "tables": 0, "centroids": 0}
