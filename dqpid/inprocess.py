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
from dqpid.analysis.trace import RunTrace, no_harm_info, summarize_run
from dqpid.core.agent import Agent
from dqpid.core.observation import StepObservation
from dqpid.core.pid import to_gain_param
from dqpid.errors import stop_signal
from dqpid.learning.ports import LocalReplay, NoOutbox, Outbox
from dqpid.learning.step import LearningStep
from dqpid.plants.autotune import starts_with_autotune
from dqpid.plants.loop import ControlLoop, StepResult
from dqpid.plants.relay import RelayResult
from dqpid.schemas.messages import sim_time_ns
from dqpid.schemas.scenario import Scenario
from dqpid.seeding import stream

Baseline = Literal["fixed-initial", "fixed-tuned", "fixed-autotune", "adaptive"]
Progress = Callable[[int, dict[str, Any]], None]
PLANT_ID, AGENT_ID = "plant0", "agent0"  # the ids of a `dqpid run` with one pair


class RunObserver(Outbox, Protocol):
    """Sees the run where the distributed services publish (e.g. a recorder): the agent's
    messages through `Outbox`, the plant's through these two."""

    def autotuned(self, res: StepResult) -> None:
        """A step of the autotune prefix ran: its ticks (no StepResult: nothing learns)."""

    def started(self, obs: StepObservation, autotune_gains: tuple[float, ...]) -> None:
        """Learning starts: StepResult(0), before the first decision (agent runs only)."""

    def stepped(self, step: int, res: StepResult) -> None:
        """Step `step` ran: StepResult(step + 1), then its ticks."""


class _NoObserver(NoOutbox):
    def autotuned(self, res: StepResult) -> None:
        pass

    def started(self, obs: StepObservation, autotune_gains: tuple[float, ...]) -> None:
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
        n_dof=scenario.n_dof,
        seed=stream(scenario.seed, "agent", index),
        learner_id=f"agent{index}",
        local_replay=local_replay,
    )


def baseline_gains(scenario: Scenario, baseline: Baseline) -> np.ndarray:
    """The fixed gains a baseline holds for the whole run (fixed-autotune: the run's own
    autotune prefix finds them, see `run_autotune`)."""
    if baseline == "fixed-initial":
        return make_agent(scenario).root_gains.copy()
    if baseline != "fixed-tuned":
        raise ValueError(f"{baseline!r} holds the gains of its run's autotune prefix")
    from dqpid.plants.tuning import cached_gains

    if scenario.tuned_gains:
        return np.asarray(scenario.tuned_gains, dtype=np.float64)
    gains = cached_gains(scenario, "grid")  # (kp, ki): the search tunes the parallel PI
    if scenario.agent.gain_param == "ti":
        return to_gain_param(gains, "ti", scenario.agent.gain_max)
    return gains


def record_ticks(trace: RunTrace, res: StepResult, depth: int) -> None:
    trace.add_ticks(t_s=res.t_s, ref=res.ref, y_raw=res.y_raw, y_filt=res.y_filt, u=res.u,
                    pose=res.pose, gains=res.gains, depth=np.full(len(res.t_s), float(depth)))


def record_step(trace: RunTrace, res: StepResult, depth: int, extra: dict[str, Any]) -> None:
    record_ticks(trace, res, depth)
    trace.add_step(step_t_s=float(res.t_s[-1]), **extra)


def run_inprocess(
    scenario: Scenario,
    *,
    baseline: Baseline | None = None,
    progress: Progress | None = None,
    observer: RunObserver | None = None,
) -> InprocessResult:
    """Run a scenario for `scenario.steps` learning steps (after its autotune prefix, if it
    has one) and summarise it."""
    seen: RunObserver = observer if observer is not None else _NoObserver()
    if baseline == "adaptive":  # gains from an online model-based tuner, not held fixed
        from dqpid.inprocess_adaptive import run_adaptive

        return run_adaptive(scenario, seen, progress=progress)
    loop = ControlLoop(scenario, seed=stream(scenario.seed, "plant"))
    trace = RunTrace()
    obs = loop.reset()
    start = time.perf_counter()
    tuned = (run_autotune(loop, trace, seen)[0] if starts_with_autotune(scenario, baseline)
             else None)
    if tuned is not None:
        obs = loop.observation()
    if baseline is not None:
        fixed = (np.asarray(tuned.gains) if tuned is not None
                 else baseline_gains(scenario, baseline))
        done, stop = 0, ""
        try:
            for step in range(scenario.steps):
                res = loop.step(fixed)
                record_step(trace, res, 0, fixed_step_extra(fixed))
                seen.stepped(step, res)
                done = step + 1
                if progress is not None:
                    progress(step, fixed_step_extra(fixed))
        except KeyboardInterrupt as exc:  # Ctrl-C: summarise the steps run, as `dqpid run` does
            stop = stop_signal(exc)
        wall = time.perf_counter() - start
        summary = summarize_inprocess(scenario, trace, None, baseline, wall, loop)
        return InprocessResult(said_stopped(summary, done, scenario.steps, stop), trace, None)
    agent = make_agent(scenario, local_replay=False)
    if tuned is not None:
        agent.start_from(tuned.gains)
    learner = LearningStep(agent, LocalReplay(agent.params.replay_capacity), seen,
                           agent_id=AGENT_ID, plant_id=PLANT_ID)
    seen.started(obs, tuned.gains if tuned is not None else ())
    t_ns = sim_time_ns(loop.t_s)
    done, t_ns, stop = _learn(scenario, agent, learner, loop, trace, seen, obs, t_ns, progress)
    learner.finish(done, t_ns)
    wall = time.perf_counter() - start
    summary = summarize_inprocess(scenario, trace, agent, baseline, wall, loop)
    return InprocessResult(summary=said_stopped(summary, done, scenario.steps, stop),
                           trace=trace, agent=agent)


def said_stopped(summary: dict[str, Any], done: int, steps: int, stop: str) -> dict[str, Any]:
    """A run cut short by a signal (`stop`) says so, and how far it got (metrics cover those
    steps)."""
    if stop:
        summary.update(steps_done=done, stopped=f"by {stop} after {done} of {steps} steps")
    return summary


def _learn(scenario: Scenario, agent: Agent, learner: LearningStep, loop: ControlLoop,
           trace: RunTrace, seen: RunObserver, obs: StepObservation, t_ns: int,
           progress: Progress | None) -> tuple[int, int, str]:
    """The learning steps (act, step the plant, learn, record): how many were complete, the
    sim time at the end of the last, and the signal that ended them early ("" if none). Ctrl-C
    or SIGTERM ends them (`dqpid run` summarises the steps run too); a step it cut is not
    counted."""
    done, t_done, stop = 0, t_ns, ""
    try:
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
            done, t_done = step + 1, t_ns
            if progress is not None:
                progress(step, extra)
    except KeyboardInterrupt as exc:
        stop = stop_signal(exc)
    return done, t_done, stop


def run_autotune(loop: ControlLoop, trace: RunTrace,
                 seen: RunObserver) -> tuple[RelayResult, list[StepResult]]:
    """The autotune prefix on a freshly reset loop: its ticks go to the trace (they count in
    the run's metrics) and to the observer; the relay's result and the prefix's steps."""
    loop.start_autotune()
    steps = []
    while loop.autotuning:
        steps.append(res := loop.step())
        record_ticks(trace, res, 0)
        seen.autotuned(res)
    assert loop.autotune_result is not None
    return loop.autotune_result, steps


def autotune_summary(loop: ControlLoop) -> dict[str, Any] | None:
    """What the summary says of an autotune prefix (None: the run had none)."""
    if loop.autotune_result is None:
        return None
    return {"t1_s": loop.prefix_s, "ticks": round(loop.prefix_s / loop.dt_s),
            "gains": list(loop.autotune_result.gains)}


def fixed_step_extra(gains: np.ndarray | None = None) -> dict[str, Any]:
    """A step's learner fields in a run without a learner (a baseline)."""
    return {"reward": [0.0], "epsilon": 0.0, "max_depth": 0, "tables": 0, "centroids": 0}


def summarize_inprocess(
    scenario: Scenario,
    trace: RunTrace,
    agent: Agent | None,
    baseline: str | None,
    wall_time_s: float,
    loop: ControlLoop | None = None,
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
        if status.incumbent:
            info["no_harm"] = no_harm_info(status.reverts, status.promotions, status.restores,
                                           status.changes, status.incumbent)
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
        autotune=autotune_summary(loop) if loop is not None else None,
    )
