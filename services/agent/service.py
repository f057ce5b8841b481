"""The agent service: one Double Q-PID learner on the bus (protocol §3).

The learning step is `dqpid.learning.LearningStep`, the one `dqpid sim` runs; this service is
its bus adapter. The learner is built as `dqpid.inprocess.make_agent` builds it (no local
replay); its `Replay` port is `BusReplay` (replay_link.py) and its `Outbox` is this service.
Per StepResult(step=k) from its plant it learns (k > 0), then (k < steps) acts, publishing
GainCommand(step=k) and AgentStatus(step=k). With the replay service answering in scope "own",
a lockstep run is bit-identical to `dqpid sim`. At k == steps it publishes the final
AgentStatus, checkpoints and publishes Lifecycle "stopping"/"done".

Invariants:
- The robot never waits for replay: an unreachable or failing replay service means
  learning without a minibatch, counted as "replay_skipped" (replay_link.py).
- Every StepResult is checked (plant id, step number, shapes) before it reaches the learner;
  anything else is counted in ctx.rejects and ignored.
- A plant silent for longer than `--stale-s` after the start (a lost link) is reported once
  (Lifecycle "running", counted as "links_lost") and again when it is heard from. In realtime a
  StepResult `--gap-steps` or more past the awaited one drops the pending decision instead of
  learning from it ("gap_dropped"): during the gap the plant held other gains.
- Checkpoints (`<dir>/<agent id>-<step>.npz`, atomic, newest three kept) are taken after the
  learning update of every `services.checkpoint_every`-th step, before the next decision, at the end
  and on stop. The file's step is `agent.step`, the plant step the learner has seen.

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

import argparse
import json
import logging
import queue
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dqpid import topics
from dqpid.argtypes import non_negative_float, non_negative_int, positive_float, positive_int
from dqpid.bus import Delivery, Inbox, Publisher, Subscription
from dqpid.core.agent import Agent
from dqpid.errors import ConfigError
from dqpid.learning.step import LearningStep
from dqpid.plants.autotune import autotune_wall_s
from dqpid.schemas.messages import (
    AgentStatus,
    GainCommand,
    RunControl,
    StepResult,
    wire_floats,
)
from dqpid.schemas.scenario import Scenario
from dqpid.services.agent.link import LinkWatch
from dqpid.services.agent.replay_link import BusReplay
from dqpid.services.agent.resume import (
    N_DOF,
    initial_agent,
    rejoin_detail,
    start_detail,
    write_checkpoint,
)
from dqpid.services.context import ServiceContext
from dqpid.services.runtime import common_parser, pre_parse_index, run_service

log = logging.getLogger("dqpid.agent")
POLL_S = 0.05
MATCH_WAIT_S = 5.0


def build_parser(index: int = 0) -> argparse.ArgumentParser:
    p = common_parser("agent", "A Double Q-PID learner that tunes one plant's PID gains.",
                      needs_scenario=True)
    p.set_defaults(id=f"agent{index}")
    p.add_argument("--index", type=non_negative_int, default=index,
                   help="agent index I: seeds stream(seed, 'agent', I); default id agent<I>")
    p.add_argument("--plant-id", default=None, help="the plant this agent controls (plant<I>)")
    p.add_argument("--replay-timeout-s", type=positive_float, default=2.0,
                   help="wait this long for a replay minibatch before learning without one")
    p.add_argument("--checkpoint-dir", type=Path, default=None,
                   help="write checkpoints here (every services.checkpoint_every steps of "
                        "the scenario, and at exit)")
    p.add_argument("--resume", action="store_true",
                   help="continue from the newest checkpoint in --checkpoint-dir")
    p.add_argument("--replay-wait-s", type=non_negative_float, default=5.0,
                   help="at start, wait this long for the replay service to answer a probe")
    p.add_argument("--resend-s", type=positive_float, default=2.0,
                   help="re-send the last GainCommand after this long without a StepResult")
    p.add_argument("--stale-s", type=positive_float, default=None,
                   help="report the plant lost (Lifecycle) after this long without a "
                        "StepResult (default: 3 learning steps in realtime, 2 x --resend-s)")
    p.add_argument("--gap-steps", type=positive_int, default=3,
                   help="realtime: a StepResult this many steps past the awaited one ends a "
                        "gap; the decision taken before it is dropped, not learned from")
    p.add_argument("--announce-s", type=non_negative_float, default=0.0,
                   help="repeat Lifecycle 'ready' this often until the run starts (0: once); "
                        "for agents started on another machine before the supervisor")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    return run_service("agent", build_parser(pre_parse_index(argv)), body, argv)


def body(ctx: ServiceContext) -> int:
    if ctx.scenario is None:
        raise ConfigError("the agent service needs --scenario FILE")
    args, services = ctx.args, ctx.scenario.services
    # From the scenario only (no flag shadows them); the loop reads them beside its flags.
    args.replay_scope, args.checkpoint_every = services.replay_scope, services.checkpoint_every
    check_args(args)
    agent, resumed_from = initial_agent(ctx.scenario, ctx.id, ctx.args.index,
                                        ctx.args.resume, ctx.args.checkpoint_dir)
    service = AgentService(ctx, ctx.scenario, agent, resumed_from)
    with service:
        service.wait_for_replay()
        ctx.lifecycle("ready", service.start_detail)
        try:
            code = service.serve()
        finally:
            service.at_exit()
    return code


def stale_s(args: argparse.Namespace, scenario: Scenario) -> float:
    """How long the plant may be silent before the agent reports it lost."""
    if args.stale_s is not None:
        return float(args.stale_s)
    if scenario.mode == "realtime":
        return 3 * scenario.step_s / scenario.timing.time_scale
    return 2 * float(args.resend_s)


def check_args(args: argparse.Namespace) -> None:
    """What the parser cannot check flag by flag (each flag's own range it checks)."""
    if args.resume and args.checkpoint_dir is None:
        raise ConfigError("--resume needs --checkpoint-dir DIR")


def step_problem(msg: StepResult) -> str:
    """Why a StepResult cannot be an observation of a 2-DOF plant ("" if it can)."""
    if not len(msg.y) == len(msg.ref) == len(msg.ref_step) == len(msg.e_start) == N_DOF:
        return "wrong_shape"
    if any(len(row) != N_DOF for row in msg.e_ticks):
        return "wrong_shape"
    if msg.step > 0 and not msg.e_ticks:
        return "no_ticks"
    return ""


class AgentService:
    """The learner, its publishers and subscriptions, and the per-step protocol."""

    def __init__(self, ctx: ServiceContext, scenario: Scenario, agent: Agent,
                 resumed_from: int | None = None) -> None:
        args = ctx.args
        self.ctx, self.scenario, self.agent = ctx, scenario, agent
        self.resumed_from = resumed_from  # the step of the checkpoint resumed (None: fresh)
        self.agent_id: str = ctx.id
        self.plant_id: str = topics.check_id(args.plant_id or f"plant{args.index}", "plant id")
        self.steps: int = scenario.steps
        self.expect = agent.step  # the StepResult number the agent waits for
        self.resyncing: bool = bool(args.resume)
        self.last_command: GainCommand | None = None
        self.run_started = False  # a RunControl "start" was seen
        self.last_progress = time.monotonic()
        self.done = False
        self.done_step = 0  # the StepResult that completed the run
        self.realtime = scenario.mode == "realtime"
        self.link = LinkWatch(stale_s(args, scenario))
        self.announced = time.monotonic()
        # Reported in the final lifecycle event (runtime.final_report).
        self.counts = ctx.counters
        self.replay = BusReplay(ctx.session, ctx.run, self.agent_id,
                                scope=args.replay_scope, timeout_s=args.replay_timeout_s,
                                resumed=bool(args.resume), counts=self.counts,
                                rejects=ctx.rejects)
        self.learner = LearningStep(agent, self.replay, self, agent_id=self.agent_id,
                                    plant_id=self.plant_id)
        self.counts.update(resent=0, gap_steps=0, resynced=0,
                           checkpoints=0, links_lost=0, gap_dropped=0)
        self.inbox = Inbox()
        self._open: list[Any] = []

    def __enter__(self) -> AgentService:
        s, run, rej = self.ctx.session, self.ctx.run, self.ctx.rejects
        self.gains_pub = Publisher(s, topics.agent_gains(run, self.agent_id))
        self.status_pub = Publisher(s, topics.agent_status(run, self.agent_id))
        self._open = [
            self.gains_pub, self.status_pub,
            Subscription(s, topics.control(run), RunControl, inbox=self.inbox, rejects=rej),
            # The loop waits in this channel itself (one wake-up per StepResult).
            Subscription(s, topics.plant_step(run, self.plant_id), StepResult,
                         inbox=self.inbox, rejects=rej, wait=True),
        ]
        return self

    @property
    def start_detail(self) -> str:
        return start_detail(bool(self.ctx.args.resume), self.resumed_from)

    def __exit__(self, *exc: object) -> None:
        for entity in reversed(self._open):
            entity.close()

    def wait_for_replay(self) -> bool:
        return self.replay.wait_until_answering(self.ctx.args.replay_wait_s, self.ctx.stop.is_set,
                                                self.ctx.beat)

    # --- loop ------------------------------------------------------------------------------
    def serve(self) -> int:
        log.info("%s controls %s for %d steps (replay scope %s)%s", self.agent_id,
                 self.plant_id, self.steps, self.ctx.args.replay_scope,
                 "" if self.run_started or self.resyncing else
                 f"; waiting for run {self.ctx.run} to start")
        if self.resyncing:
            self.send_resync()
        while not self.ctx.stop.is_set() and not self.done:
            self.ctx.beat()
            try:
                items = self._drain()
            except queue.Empty:
                self.maybe_resend()
                self.watch_link()
                continue
            newest: StepResult | None = None
            for item in items:
                msg = item.message
                if isinstance(msg, RunControl) and not self.on_control(msg):
                    return 0
                if not isinstance(msg, StepResult):
                    continue
                if msg.plant_id != self.plant_id or step_problem(msg):
                    self.on_step(msg)  # counted by reason, never used; cannot mask a good one
                elif newest is None or msg.step >= newest.step:
                    newest = msg  # realtime: a backlog is answered at its newest step only
            if newest is not None:
                self.on_step(newest)
        return 0

    def on_control(self, msg: RunControl) -> bool:
        """Note the start (from then on a missing StepResult is asked for); False on stop."""
        if msg.run_id != self.ctx.run:
            self.ctx.rejects.add("wrong_run")
            return True
        if msg.action == "stop":
            log.info("the run is stopping (supervisor's stop%s)",
                     f": {msg.detail}" if msg.detail else "")
            return False
        self.run_started = True
        # A realtime autotune prefix runs on the clock before StepResult(0): nothing is late.
        self.last_progress = time.monotonic() + autotune_wall_s(self.scenario)
        self.link.started(self.last_progress)
        return True

    def watch_link(self) -> None:
        """Report a plant gone quiet (once per loss); before the start, repeat "ready"."""
        now = time.monotonic()
        if not self.run_started and self.last_command is None and not self.resyncing:
            every = self.ctx.args.announce_s
            if every > 0 and now - self.announced >= every:
                self.announced = now
                self.ctx.lifecycle("ready", self.start_detail)  # the same start, again
            return
        silence = self.link.check(now)
        if silence is not None and not self.done:
            self.counts["links_lost"] += 1
            detail = (f"no StepResult from {self.plant_id} for {silence:.1f} s after step "
                      f"{self.expect - 1}: waiting for it")
            log.warning("%s", detail)
            self.ctx.lifecycle("running", detail)

    def heard(self, k: int) -> None:
        """A valid StepResult(k): end a reported loss; in realtime drop a decision a gap made
        meaningless (the plant held other gains for most of it)."""
        silence = self.link.heard(time.monotonic())
        missed = k - self.expect
        if silence is not None:
            detail = f"{self.plant_id} back after {silence:.1f} s at step {k} (missed {missed})"
            log.info("%s", detail)
            self.ctx.lifecycle("running", detail)
        if self.realtime and missed >= self.ctx.args.gap_steps and self.agent.pending is not None:
            log.info("dropping the decision of step %d: %d steps passed without it",
                     self.expect - 1, missed)
            self.agent.pending = None
            self.counts["gap_dropped"] += 1

    def _drain(self) -> list[Delivery[Any]]:
        items = [self.inbox.get(timeout=POLL_S)]
        while True:
            try:
                items.append(self.inbox.get_nowait())
            except queue.Empty:
                return items

    def maybe_resend(self) -> None:
        """Lockstep recovery: no StepResult for --resend-s, so re-send the last command.

        Before any command (the run started but StepResult 0 never came), the command is one
        for step `steps`, which the plant never runs: it answers with its newest StepResult.
        """
        if self.done or time.monotonic() - self.last_progress < self.ctx.args.resend_s:
            return
        if self.last_command is not None:
            self.gains_pub.put(self.last_command)
        elif self.run_started:
            self.gains_pub.put(self.gain_command(self.steps, self.agent.gains, 0))
        else:
            return
        self.counts["resent"] += 1
        self.last_progress = time.monotonic()

    def send_resync(self) -> None:
        """After --resume: ask the plant for its newest StepResult (see the module docstring)."""
        p, step = self.agent.pending, self.agent.step
        if p is not None:
            k, gains = p.seq, p.gains
        else:  # step - 1 was certainly run; with nothing known, a step past the run's end
            k, gains = (step - 1 if step > 0 else self.steps), self.agent.gains
        self.gains_pub.wait_matched(MATCH_WAIT_S)
        self.send_command(k, gains, round(k * self.scenario.step_s * 1e9))

    def gain_command(self, step: int, gains: np.ndarray, t_ns: int) -> GainCommand:
        return GainCommand(agent_id=self.agent_id, plant_id=self.plant_id, step=step,
                           gains=wire_floats(gains), t_ns=t_ns, wall_t_ns=time.time_ns())

    def send_command(self, step: int, gains: np.ndarray, t_ns: int) -> None:
        self.command(self.gain_command(step, gains, t_ns))

    # --- the learning step's Outbox ---------------------------------------------------------
    def command(self, cmd: GainCommand) -> None:
        """Publish a command and remember it for re-sending (the first waits for the plant)."""
        if self.last_command is None:
            self.gains_pub.wait_matched(MATCH_WAIT_S)
        self.last_command = cmd
        self.last_progress = time.monotonic()
        self.gains_pub.put(cmd)

    def status(self, status: AgentStatus) -> None:
        self.status_pub.put(status)

    # --- one step --------------------------------------------------------------------------
    def on_step(self, msg: StepResult) -> None:
        problem = "wrong_plant" if msg.plant_id != self.plant_id else step_problem(msg)
        if problem:
            self.ctx.rejects.add(problem)
            return
        if self.resyncing and not self.resync(msg.step):
            return
        k = msg.step
        if k < self.expect:
            self.ctx.rejects.add("old_step")
            return
        self.heard(k)
        self.counts["gap_steps"] += k - self.expect
        self.last_progress = time.monotonic()
        obs = msg.observation()
        if k == 0:
            self.start_from_autotune(msg)
        learned = self.learner.learn(obs) if self.agent.pending is not None else None
        if k >= self.steps:
            self.finish(msg)
            return
        if learned is not None and k % self.ctx.args.checkpoint_every == 0:
            self.checkpoint()
        self.learner.act(k, obs, msg.t_ns)  # publishes GainCommand(k), then AgentStatus(k)
        self.expect = k + 1

    def start_from_autotune(self, msg: StepResult) -> None:
        """With `initial_gains = "autotune"`, centre a fresh learner on the gains the plant's
        relay found (StepResult 0 carries them), as `dqpid sim` does."""
        if self.agent.params.initial_gains != "autotune" or self.agent.step or self.agent.pending:
            return
        if not msg.autotune_gains:
            self.ctx.rejects.add("no_autotune")
            log.warning("initial_gains is 'autotune' but %s ran no autotune: the learner starts "
                        "from its random gains", self.plant_id)
            return
        self.agent.start_from(msg.autotune_gains)
        log.info("starting from the autotune's gains %s", list(msg.autotune_gains))

    def resync(self, m: int) -> bool:
        """Align a resumed learner with the plant's step m; False: not the StepResult we need."""
        p = self.agent.pending
        if m < (p.seq + 1 if p is not None else self.agent.step):
            self.ctx.rejects.add("old_step")
            return False
        self.resyncing = False
        self.counts["resynced"] += 1
        lost = 0
        if p is not None and m == p.seq + 1:
            self.expect = m
        else:  # the plant is ahead of the checkpoint: drop the stale decision, act at m
            if p is not None:
                log.warning("dropping the checkpoint's pending decision of step %d", p.seq)
            lost = m - self.agent.step  # learning steps agent.step+1 .. m never happen now
            self.agent.pending = None
            self.agent.step = self.expect = m
        how = rejoin_detail(m, self.resumed_from, lost)
        log.log(logging.WARNING if lost else logging.INFO, "re-synchronised with %s %s",
                self.plant_id, how)
        self.ctx.lifecycle("running", f"back {how}")  # the supervisor says it (`starts`)
        return True

    def finish(self, msg: StepResult) -> None:
        self.learner.finish(msg.step, msg.t_ns)
        self.done, self.done_step = True, msg.step
        self.last_command = None

    # --- checkpoints and exit --------------------------------------------------------------
    def checkpoint(self) -> None:
        directory: Path | None = self.ctx.args.checkpoint_dir
        if directory is None:
            return
        write_checkpoint(self.agent, directory)
        self.counts["checkpoints"] += 1

    def at_exit(self) -> None:
        """Checkpoint, then "stopping"/"done" if the run was completed; the log line after the
        checkpoint, so its counters are the final report's."""
        self.checkpoint()
        log.info("%s", self.replay.use(self.agent.params.minibatch, self.agent.params.learn_gate))
        if self.done:
            log.info("done after step %d: counters %s, rejected %s", self.done_step,
                     json.dumps(self.counts), json.dumps(self.ctx.rejects.snapshot()))
            self.ctx.lifecycle("stopping", "done")
        else:  # stopped early (a signal or the run's stop): the log still says how it went
            log.info("stopped at step %d of %d: counters %s, rejected %s", self.agent.step,
                     self.steps, json.dumps(self.counts),
                     json.dumps(self.ctx.rejects.snapshot()))
