"""An agent's checkpoints and how a (re)started learner begins: fresh, or from the newest
checkpoint of its id, and what its start and re-synchronisation are reported as.

Files are `<dir>/<agent id>-<step>.npz` (written atomically by `dqpid.core.checkpoint`); the
newest KEEP_CHECKPOINTS are kept.

Re-synchronisation (lockstep, also after a restart with `--resume`):
- The plant answers a GainCommand for any step but its current one by re-publishing its newest
  StepResult. A resumed agent therefore re-sends the command of its pending decision (a
  checkpoint taken on stop holds one), or a command for step `agent.step - 1` (certainly run),
  or, without any checkpoint (killed before the first one: it starts a fresh learner), for
  step `steps` (never run), and gets the plant's current StepResult(m).
- If m is the step its pending decision was waiting for, learning continues as if nothing
  happened (a stop/restart at a step boundary is bit-identical to an uninterrupted run). If the
  plant is further ahead (the agent was killed after its last checkpoint), the stale decision is
  dropped, the learner's step counter is moved to m (transition seqs stay increasing, so the
  replay service never sees a duplicate seq) and it acts on the plant's current observation.
- "ready" says how the learner starts ("fresh", "resumed at step 50", "fresh (no checkpoint
  yet)" after --resume without one); the re-synchronisation says what it came to in a
  Lifecycle "running" ("back at step 89 from its step-50 checkpoint: 39 steps of learning
  lost"), logged as a WARNING when learning was lost. The supervisor repeats it on its console.
- While waiting, the agent re-sends its last command every `--resend-s`; a lost command or a
  lost StepResult is recovered the same way.
"""

from __future__ import annotations

import logging
import re
from pathlib import Path

import numpy as np

from dqpid.core.agent import Agent
from dqpid.core.checkpoint import load_checkpoint, save_checkpoint
from dqpid.errors import ConfigError
from dqpid.schemas.messages import RESUMED_AT
from dqpid.schemas.scenario import Scenario
from dqpid.seeding import stream

log = logging.getLogger("dqpid.agent")
KEEP_CHECKPOINTS = 3


def resync_command(agent: Agent, steps: int) -> tuple[int, np.ndarray]:
    """(step, gains) of the command a resumed learner re-sends to learn where its plant is:
    its pending decision's, else step `agent.step - 1` (certainly run), else `steps` (never
    run); the plant answers any of them with its newest StepResult."""
    p = agent.pending
    if p is not None:
        return p.seq, p.gains
    return (agent.step - 1 if agent.step > 0 else steps), agent.gains


def rejoin(agent: Agent, m: int) -> int | None:
    """Align a resumed learner with its plant's StepResult(m): None if m is older than the one
    it needs; else the learning steps lost (0: it continues as if nothing happened). When the
    plant is ahead, the stale decision is dropped and the step counter moved to m."""
    p = agent.pending
    if m < (p.seq + 1 if p is not None else agent.step):
        return None
    if p is not None and m == p.seq + 1:
        return 0
    if p is not None:
        log.warning("dropping the checkpoint's pending decision of step %d", p.seq)
    lost = m - agent.step  # learning steps agent.step+1 .. m never happen now
    agent.pending = None
    agent.step = m
    return lost


def initial_agent(scenario: Scenario, agent_id: str, index: int, resume: bool,
                  directory: Path | None) -> tuple[Agent, int | None]:
    """A fresh learner (as make_agent builds it, no local replay) or, with `resume`, the newest
    checkpoint in `directory`; with the step of the checkpoint it resumed from (None: a fresh
    learner)."""
    def fresh() -> tuple[Agent, None]:
        return Agent(scenario.agent, n_dof=scenario.n_dof,
                     seed=stream(scenario.seed, "agent", index), learner_id=agent_id,
                     local_replay=False), None

    if not resume or directory is None:
        return fresh()
    path = newest_checkpoint(directory, agent_id)
    if path is None:  # killed before its first checkpoint: a fresh learner joins the run
        log.warning("--resume: no checkpoint of %s in %s; starting a fresh learner", agent_id,
                    directory)
        return fresh()
    agent = load_checkpoint(path)
    if agent.learner_id != agent_id or agent.params != scenario.agent or agent.local_replay:
        raise ConfigError(f"{path}: a checkpoint of learner {agent.learner_id!r} "
                          f"(local_replay={agent.local_replay}) with other parameters; expected "
                          f"{agent_id!r} with the scenario's agent parameters and no local replay")
    log.info("resumed from %s at step %d%s", path, agent.step,
             "" if agent.pending is None else
             f"; its decision for step {agent.pending.seq} was pending and is sent again")
    return agent, agent.step


def start_detail(resume: bool, resumed_from: int | None) -> str:
    """The detail of "ready": how this process's learner starts (the summary's `starts`)."""
    if resumed_from is not None:
        return f"{RESUMED_AT}{resumed_from}"
    return "fresh (no checkpoint yet)" if resume else "fresh"


def rejoin_detail(step: int, resumed_from: int | None, lost: int) -> str:
    """What a resumed learner's re-synchronisation at plant step `step` came to: "at step 89
    from its step-50 checkpoint: 39 steps of learning lost" (Lifecycle "running" says "back "
    and this)."""
    source = (f"from its step-{resumed_from} checkpoint" if resumed_from is not None
              else "as a fresh learner (no checkpoint yet)")
    loss = f"{lost} step{'s' if lost != 1 else ''} of learning lost" if lost else \
        "no learning lost"
    return f"at step {step} {source}: {loss}"


def checkpoint_path(directory: Path, agent_id: str, step: int) -> Path:
    return directory / f"{agent_id}-{step:08d}.npz"


def checkpoints(directory: Path, agent_id: str) -> list[tuple[int, Path]]:
    """This agent's checkpoint files in `directory`, oldest step first."""
    pattern = re.compile(re.escape(agent_id) + r"-(\d{8,})\.npz")
    found = []
    for path in directory.glob(f"{agent_id}-*.npz") if directory.is_dir() else ():
        m = pattern.fullmatch(path.name)
        if m:
            found.append((int(m.group(1)), path))
    return sorted(found)


def newest_checkpoint(directory: Path, agent_id: str) -> Path | None:
    found = checkpoints(directory, agent_id)
    return found[-1][1] if found else None


def write_checkpoint(agent: Agent, directory: Path) -> Path:
    """Checkpoint `agent` at its step in `directory`, keeping the newest KEEP_CHECKPOINTS."""
    directory.mkdir(parents=True, exist_ok=True)
    path = checkpoint_path(directory, agent.learner_id, agent.step)
    save_checkpoint(agent, path)
    for _, old in checkpoints(directory, agent.learner_id)[:-KEEP_CHECKPOINTS]:
        old.unlink(missing_ok=True)
    return path
