"""The in-process run of the adaptive baseline (`--baseline adaptive`): the scenario's loop with
gains from `dqpid.plants.adaptive.AdaptivePiTuner` instead of a learner.

It starts from the relay-autotune gains (those of `--baseline fixed-autotune`, clipped to
[0, gain_max]) and changes gains only at learning-step boundaries, from what the loop recorded
during the step (filtered measurement and PID output), so it meets the learner on equal terms.
The trace holds the gains in force at every tick and the summary has the fields of every other
baseline.
"""

from __future__ import annotations

import time
from typing import Any

from dqpid.analysis.trace import RunTrace
from dqpid.inprocess import InprocessResult, RunObserver, record_step, summarize_inprocess
from dqpid.plants.adaptive import AdaptivePiTuner, AdaptiveSettings
from dqpid.plants.loop import N_DOF, ControlLoop
from dqpid.plants.tuning import cached_gains
from dqpid.schemas.scenario import Scenario
from dqpid.seeding import stream

BASELINE = "adaptive"


def make_tuner(scenario: Scenario, settings: AdaptiveSettings | None = None) -> AdaptivePiTuner:
    """The scenario's tuner, starting from its (cached) relay-autotune gains."""
    return AdaptivePiTuner(cached_gains(scenario, "relay"), n_dof=N_DOF,
                           dt_s=scenario.timing.control_dt_s, u_max=scenario.timing.u_max,
                           gain_max=scenario.agent.gain_max, settings=settings)


def run_adaptive(scenario: Scenario, observer: RunObserver, *,
                 settings: AdaptiveSettings | None = None) -> InprocessResult:
    """Run `scenario.steps` learning steps with the adaptive tuner choosing each step's gains."""
    loop = ControlLoop(scenario, seed=stream(scenario.seed, "plant"))
    trace = RunTrace()
    tuner = make_tuner(scenario, settings)
    tuner.start(loop.reset().y)
    start = time.perf_counter()
    gains = tuner.gains.copy()
    for step in range(scenario.steps):
        res = loop.step(gains)
        record_step(trace, res, 0, _step_extra())
        observer.stepped(step, res)
        tuner.observe(res.y_filt, res.u)
        gains = tuner.retune()
    wall = time.perf_counter() - start
    summary = summarize_inprocess(scenario, trace, None, BASELINE, wall)
    summary["agent"]["retunes"] = tuner.retunes.tolist()
    return InprocessResult(summary=summary, trace=trace, agent=None)


def _step_extra() -> dict[str, Any]:
    return {"reward": [0.0], "epsilon": 0.0, "max_depth": 0, "tables": 0, "centroids": 0}
