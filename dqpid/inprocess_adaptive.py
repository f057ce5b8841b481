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

import numpy as np

from dqpid.analysis.trace import RunTrace
from dqpid.core.pid import from_gain_param, to_gain_param
from dqpid.errors import stop_signal
from dqpid.inprocess import (
    InprocessResult,
    Progress,
    RunObserver,
    fixed_step_extra,
    record_step,
    run_autotune,
    said_stopped,
    summarize_inprocess,
)
from dqpid.plants.adaptive import AdaptivePiTuner, AdaptiveSettings
from dqpid.plants.loop import ControlLoop
from dqpid.schemas.scenario import Scenario
from dqpid.seeding import stream

BASELINE = "adaptive"


def make_tuner(scenario: Scenario, gains: Sequence[float],
               settings: AdaptiveSettings | None = None) -> AdaptivePiTuner:
    """The scenario's tuner, starting from `gains` (the relay autotune's)."""
    return AdaptivePiTuner(np.asarray(gains, dtype=np.float64), n_dof=scenario.n_dof,
                           dt_s=scenario.timing.control_dt_s, u_max=scenario.timing.u_max,
                           gain_max=scenario.agent.gain_max, settings=settings)


def run_adaptive(scenario: Scenario, observer: RunObserver, *,
                 settings: AdaptiveSettings | None = None,
                 progress: Progress | None = None) -> InprocessResult:
    """Run `scenario.steps` learning steps with the adaptive tuner choosing each step's gains
    (Ctrl-C or SIGTERM ends them early; the summary covers the steps run)."""
    loop = ControlLoop(scenario, seed=stream(scenario.seed, "plant"))
    trace = RunTrace()
    start = time.perf_counter()
    first = loop.reset()
    tuned, prefix = run_autotune(loop, trace, observer)
    param, gain_max = scenario.agent.gain_param, scenario.agent.gain_max
    # The tuner designs parallel (kp, ki); the loop takes them in agent.gain_param's form.
    tuner = make_tuner(scenario, from_gain_param(tuned.gains, param).tolist(), settings)
    tuner.start(first.y)
    for res in prefix:
        tuner.observe(res.y_filt, res.u)
    gains = tuner.gains.copy()
    done, stop = 0, ""
    try:
        for step in range(scenario.steps):
            res = loop.step(gains if param == "ki" else to_gain_param(gains, param, gain_max))
            record_step(trace, res, 0, fixed_step_extra())
            observer.stepped(step, res)
            tuner.observe(res.y_filt, res.u)
            gains = tuner.retune()
            done = step + 1
            if progress is not None:
                progress(step, fixed_step_extra())
    except KeyboardInterrupt as exc:
        stop = stop_signal(exc)
    wall = time.perf_counter() - start
    summary = summarize_inprocess(scenario, trace, None, BASELINE, wall, loop)
    summary["agent"]["retunes"] = tuner.retunes.tolist()
    return InprocessResult(summary=said_stopped(summary, done, scenario.steps, stop),
                           trace=trace, agent=None)
