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

import math
import time
from pathlib import Path

from dqpid import __version__, topics
from dqpid.core.agent import Agent
from dqpid.core.observation import StepObservation, Transition
from dqpid.inprocess import Baseline, InprocessResult, Progress, run_inprocess
from dqpid.plants.loop import StepResult as LoopStep
from dqpid.recording import McapRecorder, git_revision, software_versions
from dqpid.schemas.messages import (
    AgentStatus,
    GainCommand,
    PlantState,
    Refinement,
    RunMetadata,
    StepResult,
    sim_time_ns,
    wire_floats,
)
from dqpid.schemas.scenario import Scenario, scenario_to_toml

RUN_ID = "sim"
PLANT_ID = "plant0"
AGENT_ID = "agent0"


def sim_metadata(scenario: Scenario, run_id: str = RUN_ID) -> RunMetadata:
    """What an in-process run was: the effective scenario, seed, versions, git revision."""
    return RunMetadata(
        run_id=run_id, scenario_toml=scenario_to_toml(scenario), seed=scenario.seed,
        scenario_name=scenario.name, versions={**software_versions(), "dqpid": __version__},
        git_revision=git_revision(), wall_t_ns=time.time_ns(),
    )




class InprocessRecorder:
    """A `StepObserver` for `run_inprocess` that writes what the services would publish."""

    def __init__(self, recorder: McapRecorder, run_id: str = RUN_ID) -> None:
        self.recorder = recorder
        self.run = run_id
        self._tick = 0
        self._t_ns = 0  # simulated time of the newest observation
        self._reward: tuple[float, ...] = ()  # of the step learned from last
        self._tables: list[int] | None = None  # tables per sub-learner at the last status
        recorder.write(topics.meta(run_id), recorder.metadata)

    def decided(self, step: int, obs: StepObservation, agent: Agent) -> None:
        if step == 0:
            self._write_observation(0, obs)
        cmd = GainCommand(agent_id=AGENT_ID, plant_id=PLANT_ID, step=step,
                          gains=wire_floats(agent.gains), t_ns=self._t_ns, wall_t_ns=time.time_ns())
        self.recorder.write(topics.agent_gains(self.run, AGENT_ID), cmd)
        self._write_status(step, agent)

    def stepped(self, step: int, res: LoopStep, transition: Transition | None) -> None:
        topic = topics.plant_state(self.run, PLANT_ID)
        now = time.time_ns()
        self._t_ns = sim_time_ns(res.t_s[-1])
        self._write_observation(step + 1, res.observation())
        for j in range(len(res.t_s)):
            self.recorder.write(topic, PlantState(
                plant_id=PLANT_ID, tick=self._tick, t_ns=sim_time_ns(res.t_s[j]), wall_t_ns=now,
                ref=wire_floats(res.ref[j]), y_raw=wire_floats(res.y_raw[j]),
                y_filt=wire_floats(res.y_filt[j]), u=wire_floats(res.u[j]),
                x_m=float(res.pose[j, 0]),
                y_m=float(res.pose[j, 1]), z_m=float(res.pose[j, 2]),
                yaw_rad=float(res.pose[j, 3]), roll_rad=float(res.pose[j, 4]),
                pitch_rad=float(res.pose[j, 5]), gains=wire_floats(res.gains[j]),
            ))
            self._tick += 1
        if transition is not None:
            self._reward = tuple(float(r) for r in transition.reward)

    def final(self, agent: Agent | None, steps: int) -> None:
        """The status after the last learning update (nothing for a fixed-gain baseline)."""
        if agent is not None:
            self._write_status(steps, agent)

    def _write_observation(self, step: int, obs: StepObservation) -> None:
        msg = StepResult.from_observation(obs, plant_id=PLANT_ID, step=step, t_ns=self._t_ns,
                                          wall_t_ns=time.time_ns())
        self.recorder.write(topics.plant_step(self.run, PLANT_ID), msg)

    def _write_status(self, step: int, agent: Agent) -> None:
        # Field for field what the agent service publishes (services/agent/service.py).
        st, subs = agent.status(), agent.subs
        reward = self._reward if all(math.isfinite(r) for r in self._reward) else ()
        self.recorder.write(topics.agent_status(self.run, AGENT_ID), AgentStatus(
            agent_id=AGENT_ID, step=step, reward=reward,
            epsilon=tuple(min(max(e, 0.0), 1.0) for e in st.epsilon),
            depth=st.depth, max_depth=tuple(s.tree.max_depth() for s in subs),
            tables=tuple(len(s.tree.tables) for s in subs),
            centroids=tuple(s.tree.centroid_count() for s in subs),
            actions=tuple(max(a, 0) for a in st.last_action), gains=st.gains,
            refinements=self._refinements(agent), skipped_foreign=st.skipped_foreign,
            t_ns=self._t_ns, wall_t_ns=time.time_ns(),
        ))

    def _refinements(self, agent: Agent) -> tuple[Refinement, ...]:
        """Tables created since the last status (by the learning step in between)."""
        before = self._tables or [len(s.tree.tables) for s in agent.subs]
        self._tables = [len(s.tree.tables) for s in agent.subs]
        return tuple(
            Refinement(learner=i, parent=max(t.parent, 0), child=t.id, depth=t.depth,
                       centre=wire_floats(t.centre))
            for i, (sub, n) in enumerate(zip(agent.subs, before, strict=True))
            for t in sub.tree.tables[n:]
        )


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
        observer = InprocessRecorder(recorder, run_id)
        result = run_inprocess(scenario, baseline=baseline, progress=progress, observer=observer)
        observer.final(result.agent, scenario.steps)
    return result
