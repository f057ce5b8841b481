"""Record an in-process run (`dqpid sim --record`) to MCAP as the distributed services would.

The file has the layout of a `dqpid run` recording (dqpid.recording) under run id "sim", with
plant "plant0" and agent "agent0": the RunMetadata (the effective scenario as TOML) as the
metadata record and as a message on `meta`, then per learning step k in the services' order:
- StepResult(0) before the first decision (only when an agent runs);
- GainCommand(k) and AgentStatus(k), taken after the agent learned from step k − 1 and chose
  step k's gains, so the status' depth is that of the tables step k's action came from and its
  reward is step k − 1's;
- StepResult(k + 1), then one PlantState per control tick of step k (the plant service sends
  the observation first, so the learner is not kept waiting by the logger's ticks);
- after the last step, the final AgentStatus(steps), taken after the last learning update.
That is the alignment `dqpid.analysis.from_recording` documents, so the summary it rebuilds
equals the in-process one. A fixed-gain baseline has no agent: no GainCommand, AgentStatus or
StepResult(0).
"""

from __future__ import annotations

import time
from pathlib import Path

from dqpid import __version__, topics
from dqpid.core.observation import StepObservation
from dqpid.inprocess import PLANT_ID, Baseline, InprocessResult, Progress, run_inprocess
from dqpid.plants.loop import StepResult as LoopStep
from dqpid.plants.messages import step_result, tick_states
from dqpid.recording import McapRecorder, git_revision, software_versions
from dqpid.schemas.messages import (
    AgentStatus,
    GainCommand,
    RunMetadata,
    StepResult,
    sim_time_ns,
)
from dqpid.schemas.scenario import Scenario, scenario_to_toml

RUN_ID = "sim"


def sim_metadata(scenario: Scenario, run_id: str = RUN_ID) -> RunMetadata:
    """What an in-process run was: the effective scenario, seed, versions, git revision."""
    return RunMetadata(
        run_id=run_id, scenario_toml=scenario_to_toml(scenario), seed=scenario.seed,
        scenario_name=scenario.name, versions={**software_versions(), "dqpid": __version__},
        git_revision=git_revision(), wall_t_ns=time.time_ns(),
    )




class InprocessRecorder:
    """A `RunObserver` for `run_inprocess` that writes what the services would publish."""

    def __init__(self, recorder: McapRecorder, dt_s: float, run_id: str = RUN_ID) -> None:
        self.recorder = recorder
        self.run = run_id
        self._dt_s = dt_s  # the control tick, for StepResult(0)'s time after a prefix
        self._tick = 0
        recorder.write(topics.meta(run_id), recorder.metadata)

    def command(self, cmd: GainCommand) -> None:
        self.recorder.write(topics.agent_gains(self.run, cmd.agent_id), cmd)

    def status(self, status: AgentStatus) -> None:
        self.recorder.write(topics.agent_status(self.run, status.agent_id), status)

    def autotuned(self, res: LoopStep) -> None:
        self._write_ticks(res)

    def started(self, obs: StepObservation, autotune_gains: tuple[float, ...]) -> None:
        t_ns = sim_time_ns(self._tick * self._dt_s)  # after the autotune prefix, if any
        msg = StepResult.from_observation(obs, plant_id=PLANT_ID, step=0, t_ns=t_ns,
                                          wall_t_ns=time.time_ns(),
                                          autotune_gains=autotune_gains)
        self.recorder.write(topics.plant_step(self.run, PLANT_ID), msg)

    def stepped(self, step: int, res: LoopStep) -> None:
        self.recorder.write(topics.plant_step(self.run, PLANT_ID),
                            step_result(res, PLANT_ID, step + 1))
        self._write_ticks(res)

    def _write_ticks(self, res: LoopStep) -> None:
        topic = topics.plant_state(self.run, PLANT_ID)
        for state in tick_states(res, PLANT_ID, self._tick):
            self.recorder.write(topic, state)
        self._tick += len(res.t_s)


def record_inprocess(
    scenario: Scenario,
    path: str | Path,
    *,
    baseline: Baseline | None = None,
    progress: Progress | None = None,
    run_id: str = RUN_ID,
    chunk_size: int = 1024 * 1024,
) -> InprocessResult:
    """Run a scenario in process, recording it to `path` (an MCAP file); the run's result.

    `chunk_size` (bytes) bounds what a kill can lose besides the last second's flush.
    """
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    with McapRecorder(path, sim_metadata(scenario, run_id), chunk_size=chunk_size) as recorder:
        observer = InprocessRecorder(recorder, scenario.timing.control_dt_s, run_id)
        return run_inprocess(scenario, baseline=baseline, progress=progress, observer=observer)
