"""The agent service's loop: StepResults in, learning steps, GainCommands and statuses out.

`AgentService` is the bus adapter of `dqpid.learning.LearningStep` (see service.py for the
protocol and its invariants); its replay port is `BusReplay`, its outbox `Commands`. How a
restarted learner re-synchronises with its plant: resume.py.
"""

from __future__ import annotations

import json
import logging
import queue
import time
from pathlib import Path
from typing import Any

import numpy as np

from dqpid import topics
from dqpid.bus import Delivery, Inbox, Subscription
from dqpid.core.agent import Agent
from dqpid.errors import output_error
from dqpid.learning.step import LearningStep
from dqpid.plants.autotune import autotune_wall_s
from dqpid.schemas.messages import RunControl, StepResult
from dqpid.schemas.scenario import Scenario
from dqpid.services.agent.commands import Commands
from dqpid.services.agent.link import LinkWatch, stale_s
from dqpid.services.agent.replay_link import BusReplay
from dqpid.services.agent.resume import (
    rejoin,
    rejoin_detail,
    resync_command,
    start_detail,
    write_checkpoint,
)
from dqpid.services.agent.step_check import LayoutWatch, step_problem, step_reject, steps_possible
from dqpid.services.agent.warm_start import start_from_autotune
from dqpid.services.context import ServiceContext

log = logging.getLogger("dqpid.agent")
POLL_S = 0.05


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
        self.run_started = False  # a RunControl "start" was seen
        self.last_progress = time.monotonic()
        # Realtime: the earliest the plant's clock can have started (its step 0), which bounds
        # how far it can be now (step_check.py).
        self.clock_t0 = self.last_progress
        self.done, self.done_step = False, 0  # done_step: the StepResult that completed the run
        self.realtime = scenario.mode == "realtime"
        self.link = LinkWatch(stale_s(args, scenario))
        self.layout = LayoutWatch(self.plant_id, scenario.dofs)  # another layout ends the run
        self.announced = time.monotonic()
        # Reported in the final lifecycle event (runtime.final_report).
        self.counts = ctx.counters
        self.replay = BusReplay(ctx.session, ctx.run, self.agent_id,
                                scope=args.replay_scope, timeout_s=args.replay_timeout_s,
                                resumed=bool(args.resume), counts=self.counts,
                                rejects=ctx.rejects, seal=ctx.seal)
        self.out = Commands(ctx.session, ctx.run, self.agent_id, self.plant_id, ctx.seal)
        self.learner = LearningStep(agent, self.replay, self.out, agent_id=self.agent_id,
                                    plant_id=self.plant_id)
        self.counts.update(resent=0, gap_steps=0, resynced=0, checkpoints=0,
                           checkpoints_failed=0, links_lost=0, gap_dropped=0)
        self.inbox = Inbox()
        self._open: list[Any] = []

    def __enter__(self) -> AgentService:
        s, run, rej = self.ctx.session, self.ctx.run, self.ctx.rejects
        self._open = [self.out, Subscription(s, topics.control(run), RunControl,
                                             inbox=self.inbox, rejects=rej, seal=self.ctx.seal),
            # The loop waits in this channel itself (one wake-up per StepResult).
            Subscription(s, topics.plant_step(run, self.plant_id), StepResult,
                         inbox=self.inbox, rejects=rej, wait=True, seal=self.ctx.seal),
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
        wait = "" if self.run_started or self.resyncing else f"; run {self.ctx.run} not started"
        log.info("%s controls %s for %d steps (replay scope %s)%s", self.agent_id,
                 self.plant_id, self.steps, self.ctx.args.replay_scope, wait)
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
                problem = self.problem(msg)
                if problem:  # counted by reason, never used; cannot mask a good one
                    self.ctx.rejects.add(problem)
                    continue
                if newest is not None:  # realtime: a backlog is answered at its newest only
                    self.ctx.rejects.add("superseded")
                if newest is None or msg.step >= newest.step:
                    newest = msg
            if newest is not None:
                self.on_step(newest)
        return 0

    def problem(self, msg: StepResult) -> str:
        """Why `msg` is not a StepResult to act on ("" if it is; see step_check.py)."""
        if msg.plant_id != self.plant_id:
            return "wrong_plant"
        problem = step_problem(msg, self.scenario.n_dof)
        if self.layout.check(msg, problem, self.ctx.rejects):  # another layout ends the run
            self.out.resend(self.out.make(self.steps, self.agent.gains, 0))  # its newest, now
        if problem or self.resyncing:  # a resumed learner takes the plant's step (resume.py)
            return problem or ("beyond_steps" if msg.step > self.steps else "")
        timing = self.scenario.timing
        ahead = (max(steps_possible(time.monotonic() - self.clock_t0, timing.time_scale,
                                    self.scenario.step_s) - self.expect, 0)
                 if self.realtime else None)
        return step_reject(msg.step, self.expect, self.steps, ahead)

    def on_control(self, msg: RunControl) -> bool:
        """Note the start (from then on a missing StepResult is asked for); False on stop."""
        if msg.run_id != self.ctx.run:
            self.ctx.rejects.add("wrong_run")
            return True
        if msg.action == "stop":
            # A stop with a reason is a failed or interrupted run: say it as loudly as it is.
            log.log(logging.WARNING if msg.detail else logging.INFO,
                    "the run is stopping (supervisor's stop%s)",
                    f": {msg.detail}" if msg.detail else "")
            return False
        self.run_started = True
        # A realtime autotune prefix runs on the clock before StepResult(0): nothing is late.
        self.last_progress = time.monotonic() + autotune_wall_s(self.scenario)
        self.clock_t0 = time.monotonic()
        self.link.started(self.last_progress)
        return True

    def watch_link(self) -> None:
        """Report a plant gone quiet (once per loss); before the start, repeat "ready"."""
        now = time.monotonic()
        if not self.run_started and self.out.last is None and not self.resyncing:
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
        """What arrived, waiting at most POLL_S for the first (queue.Empty: nothing)."""
        return [self.inbox.get(timeout=POLL_S), *self.inbox.drain()]

    def maybe_resend(self) -> None:
        """Lockstep recovery: no StepResult for --resend-s, so re-send the last command.

        Before any command (the run started but StepResult 0 never came), the command is one
        for step `steps`, which the plant never runs: it answers with its newest StepResult.
        """
        now = time.monotonic()
        if self.done or now - max(self.last_progress, self.out.sent_at) < self.ctx.args.resend_s:
            return
        fallback = self.out.make(self.steps, self.agent.gains, 0) if self.run_started else None
        if self.out.resend(fallback):
            self.counts["resent"] += 1

    def send_resync(self) -> None:
        """After --resume: ask the plant for its newest StepResult (see resume.py)."""
        k, gains = resync_command(self.agent, self.steps)
        self.out.command(self.out.make(k, np.asarray(gains),
                                       round(k * self.scenario.step_s * 1e9)))

    # --- one step --------------------------------------------------------------------------
    def on_step(self, msg: StepResult) -> None:
        """Act on a StepResult `problem` found nothing against."""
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
            start_from_autotune(self.agent, msg, self.ctx.rejects, self.plant_id)
        learned = self.learner.learn(obs) if self.agent.pending is not None else None
        if k >= self.steps:
            self.finish(msg)
            return
        if learned is not None and k % self.ctx.args.checkpoint_every == 0:
            self.checkpoint()
        self.learner.act(k, obs, msg.t_ns)  # publishes GainCommand(k), then AgentStatus(k)
        self.expect = k + 1

    def resync(self, m: int) -> bool:
        """Align a resumed learner with the plant's step m; False: not the StepResult we need."""
        lost = rejoin(self.agent, m)
        if lost is None:
            self.ctx.rejects.add("old_step")
            return False
        self.resyncing = False
        self.counts["resynced"] += 1
        self.expect = m
        # The plant ran m steps on its clock before this one arrived: its clock began earlier.
        wall_step_s = self.scenario.step_s / self.scenario.timing.time_scale
        self.clock_t0 = min(self.clock_t0, time.monotonic() - m * wall_step_s)
        how = rejoin_detail(m, self.resumed_from, lost)
        log.log(logging.WARNING if lost else logging.INFO, "re-synchronised with %s %s",
                self.plant_id, how)
        self.ctx.lifecycle("running", f"back {how}")  # the supervisor says it (`starts`)
        return True

    def finish(self, msg: StepResult) -> None:
        self.learner.finish(msg.step, msg.t_ns)
        self.done, self.done_step = True, msg.step
        self.out.last = None

    # --- checkpoints and exit --------------------------------------------------------------
    def checkpoint(self) -> None:
        directory: Path | None = self.ctx.args.checkpoint_dir
        if directory is None:
            return
        try:
            write_checkpoint(self.agent, directory)
        except OSError as exc:  # a full disk or lost permissions: learning goes on without
            self.counts["checkpoints_failed"] += 1
            log.warning("%s", output_error(directory, exc, f"cannot write the checkpoint of "
                                           f"step {self.agent.step}"))
            return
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
