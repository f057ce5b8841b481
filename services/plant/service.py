"""The plant service: one `ControlLoop` on the bus (protocol §2, §4 and the realtime mode).

Lockstep (reproduces `dqpid sim` bit for bit): on RunControl "start" the loop is reset with
`stream(seed, "plant", index)` and StepResult(step=0) is published; each GainCommand(step=k) from
its agent for the plant's current step k runs learning step k (`loop.step`), publishes
StepResult(step=k+1) (what the agent waits for) and then one PlantState per tick. Never more
than `steps` steps are run.

Realtime: after "start" the plant ticks on its own clock (one tick every control_dt_s /
time_scale wall seconds), applies the newest valid GainCommand at the next tick boundary and
publishes a StepResult every ticks_per_step ticks whatever the agent does. After
`--command-timeout-steps` steps without a command it holds scenario.safe_gains (or the last good
gains) and marks the gap with a Lifecycle "running" event; a later command ends the gap.

Invariants:
- Gains that are wrongly sized, non-finite, negative, above scenario.agent.gain_max or that
  `ControlLoop.check_gains` refuses never reach the actuators: they are counted by reason in
  ctx.rejects and the last good gains stay in force (in lockstep the addressed step still runs,
  with those held gains, so a bad command never stalls the robot).
- In lockstep a GainCommand for any other step than the plant's current one (a step already
  run, a future step, or one past `steps`) is counted by reason, never applied, and makes the
  plant re-publish its newest StepResult: that is how an agent that missed a result, or was
  restarted (from a checkpoint or from nothing), re-synchronises.
- A PlantError of the simulator (non-finite state) propagates: run_service publishes Lifecycle
  "failed" with its message and the process exits 1.
- Simulation, PID and observations come only from `ControlLoop`; this module only moves them
  between the loop and the bus.
"""

from __future__ import annotations

import argparse
import json
import logging
import queue
import time
from collections.abc import Sequence
from typing import Any

import msgspec

from dqpid import topics
from dqpid.argtypes import non_negative_int, positive_int
from dqpid.bus import Delivery, Inbox, Publisher, Subscription
from dqpid.errors import ConfigError
from dqpid.plants.loop import ControlLoop, merge_ticks
from dqpid.plants.loop import StepResult as LoopStep
from dqpid.plants.messages import step_result, tick_states
from dqpid.schemas.messages import (
    GainCommand,
    RunControl,
    StepResult,
)
from dqpid.schemas.scenario import Scenario
from dqpid.seeding import stream
from dqpid.services.context import ServiceContext
from dqpid.services.plant.realtime import RealtimeClock, RealtimeGains
from dqpid.services.runtime import common_parser, pre_parse_index, run_service

log = logging.getLogger("dqpid.plant")
POLL_S = 0.05
MATCH_WAIT_S = 5.0


def build_parser(index: int = 0) -> argparse.ArgumentParser:
    p = common_parser("plant", "A simulated robot with its 10 Hz PID loop, on the bus.",
                      needs_scenario=True)
    p.set_defaults(id=f"plant{index}")
    p.add_argument("--index", type=non_negative_int, default=index,
                   help="plant index I: seeds stream(seed, 'plant', I); default id plant<I>")
    p.add_argument("--agent-id", default=None, help="whose GainCommands to accept (agent<I>)")
    p.add_argument("--command-timeout-steps", type=positive_int, default=3,
                   help="realtime: steps without a GainCommand before the gap is marked and the "
                        "safe (or last good) gains are held")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    return run_service("plant", build_parser(pre_parse_index(argv)), body, argv)


def body(ctx: ServiceContext) -> int:
    if ctx.scenario is None:  # the parser requires --scenario
        raise ConfigError("the plant service needs --scenario FILE")
    with PlantService(ctx, ctx.scenario) as plant:
        ctx.lifecycle("ready")
        try:
            return plant.serve()
        finally:
            log.info("%d steps, %d ticks; counters %s; rejected %s", ctx.counters["steps"],
                     ctx.counters["ticks"], json.dumps(ctx.counters),
                     json.dumps(ctx.rejects.snapshot()))


class PlantService:
    """The loop, its publishers and subscriptions, and the lockstep/realtime drivers."""

    def __init__(self, ctx: ServiceContext, scenario: Scenario) -> None:
        args = ctx.args
        self.ctx, self.scenario = ctx, scenario
        self.plant_id: str = ctx.id
        self.agent_id: str = topics.check_id(args.agent_id or f"agent{args.index}", "agent id")
        self.mode: str = scenario.mode
        self.max_steps: int = scenario.steps
        self.time_scale: float = scenario.timing.time_scale
        self.timeout_steps: int = args.command_timeout_steps
        self.seed = stream(scenario.seed, "plant", args.index)
        # Realtime needs a tick boundary for new gains: the same loop, stepped one tick a call.
        timing = msgspec.structs.replace(scenario.timing, ticks_per_step=1)
        loop_scenario = (scenario if self.mode == "lockstep"
                         else msgspec.structs.replace(scenario, timing=timing))
        self.loop = ControlLoop(loop_scenario, seed=self.seed)
        self.started = False
        self.last_result: StepResult | None = None
        # Reported in the final lifecycle event (runtime.final_report).
        self.counts = ctx.counters
        self.counts.update(steps=0, ticks=0, gaps=0, republished=0)
        self.inbox = Inbox()
        self._open: list[Any] = []

    def __enter__(self) -> PlantService:
        s, run, rej = self.ctx.session, self.ctx.run, self.ctx.rejects
        self.state_pub = Publisher(s, topics.plant_state(run, self.plant_id))
        self.step_pub = Publisher(s, topics.plant_step(run, self.plant_id))
        self._open = [
            self.state_pub, self.step_pub,
            Subscription(s, topics.control(run), RunControl, inbox=self.inbox, rejects=rej),
            # The lockstep loop waits in this channel itself (one wake-up per command).
            Subscription(s, topics.agent_gains(run, self.agent_id), GainCommand,
                         inbox=self.inbox, rejects=rej, wait=True),
        ]
        return self

    def __exit__(self, *exc: object) -> None:
        for entity in reversed(self._open):
            entity.close()

    @property
    def steps_done(self) -> int:
        return self.counts["steps"]

    def reject(self, reason: str) -> None:
        self.ctx.rejects.add(reason)

    # --- shared ----------------------------------------------------------------------------
    def serve(self) -> int:
        """Wait for "start", then drive the loop in the chosen mode until stop."""
        log.info("%s: %s mode, agent %s, seed stream index %d", self.plant_id, self.mode,
                 self.agent_id, self.ctx.args.index)
        if self.mode == "lockstep":
            return self.serve_lockstep()
        return self.serve_realtime()

    def on_control(self, msg: RunControl) -> bool:
        """Handle a RunControl; False when the plant should stop."""
        if msg.run_id != self.ctx.run:
            self.reject("wrong_run")
            return True
        if msg.action == "stop":
            log.info("the run is stopping%s", f" ({msg.detail})" if msg.detail else "")
            return False
        if self.started:
            self.reject("already_started")
            return True
        self.start()
        return True

    def start(self) -> None:
        obs = self.loop.reset()
        self.started = True
        self.ctx.lifecycle("running", f"started ({self.mode})")
        self.step_pub.wait_matched(MATCH_WAIT_S)  # the agent's subscription, normally at once
        self.publish_result(StepResult.from_observation(
            obs, plant_id=self.plant_id, step=0, t_ns=0, wall_t_ns=time.time_ns()))

    def publish_result(self, result: StepResult) -> None:
        self.last_result = result
        self.step_pub.put(result)

    def publish_step(self, res: LoopStep) -> None:
        """The step's StepResult, then its ticks as PlantStates (in order).

        The learner waits for the StepResult; sending it first lets it learn and choose the
        next gains while the ten PlantStates (for the logger) are still going out.
        """
        first_tick = self.counts["ticks"]
        self.counts["ticks"] += len(res.t_s)
        self.counts["steps"] += 1
        self.publish_result(step_result(res, self.plant_id, self.steps_done))
        for state in tick_states(res, self.plant_id, first_tick):
            self.state_pub.put(state)

    def addressed(self, cmd: GainCommand) -> bool:
        """Whether a command is for this plant from its agent (else counted)."""
        if cmd.plant_id != self.plant_id:
            self.reject("wrong_plant")
            return False
        if cmd.agent_id != self.agent_id:
            self.reject("wrong_agent")
            return False
        if not self.started:
            self.reject("not_started")
            return False
        return True

    # --- lockstep --------------------------------------------------------------------------
    def serve_lockstep(self) -> int:
        while not self.ctx.stop.is_set():
            self.ctx.beat()
            try:
                msg = self.inbox.get(timeout=POLL_S).message
            except queue.Empty:
                continue
            if isinstance(msg, RunControl):
                if not self.on_control(msg):
                    return 0
            elif isinstance(msg, GainCommand) and self.addressed(msg):
                self.on_command_lockstep(msg)
        return 0

    def on_command_lockstep(self, cmd: GainCommand) -> None:
        k = self.steps_done
        if cmd.step != k or k >= self.max_steps:
            self.reject("duplicate_step" if cmd.step < k else
                        "future_step" if cmd.step > k else "beyond_steps")
            if self.last_result is not None:  # the agent is out of step (or restarted)
                self.counts["republished"] += 1
                self.step_pub.put(self.last_result)
            return
        gains, reason, _ = self.loop.vet_gains(cmd.gains, self.scenario.agent.gain_max)
        if gains is None:
            self.reject(reason)  # the step still runs, with the gains already in force
        self.publish_step(self.loop.step(gains))

    # --- realtime --------------------------------------------------------------------------
    def serve_realtime(self) -> int:
        clock = RealtimeClock(self.scenario.timing.control_dt_s / self.time_scale)
        gate = RealtimeGains(self.timeout_steps, self.scenario.safe_gains)
        parts: list[LoopStep] = []
        while not self.ctx.stop.is_set():
            self.ctx.beat()
            for delivery in self._drain(clock.remaining() if self.started else POLL_S):
                msg = delivery.message
                if isinstance(msg, RunControl):
                    was_started = self.started
                    if not self.on_control(msg):
                        return 0
                    if self.started and not was_started:
                        clock.restart()
                elif isinstance(msg, GainCommand) and self.addressed(msg):
                    self.on_command_realtime(msg, gate)
            if self.started and clock.due():
                parts.append(self.loop.step(gate.take()))
                if len(parts) == self.scenario.timing.ticks_per_step:
                    self.publish_step(merge_ticks(parts, self.steps_done))
                    parts = []
                    self.mark_gap(gate)
        return 0

    def _drain(self, wait_s: float) -> list[Delivery[Any]]:
        """Everything queued, waiting at most wait_s for the first item."""
        try:
            items = [self.inbox.get(timeout=max(0.0, min(wait_s, POLL_S)))]
        except queue.Empty:
            return []
        while True:
            try:
                items.append(self.inbox.get_nowait())
            except queue.Empty:
                return items

    def on_command_realtime(self, cmd: GainCommand, gate: RealtimeGains) -> None:
        if cmd.step > self.steps_done:
            self.reject("future_step")
            return
        if cmd.step <= gate.last_step:
            self.reject("stale_step")
            return
        gains, reason, _ = self.loop.vet_gains(cmd.gains, self.scenario.agent.gain_max)
        if gains is None:
            self.reject(reason)
            return
        ended = gate.offer(gains, cmd.step, self.steps_done)
        if ended:
            text = f"command gap ended at step {self.steps_done}"
            log.info("%s", text)  # the log says what the recording's Lifecycle says
            self.ctx.lifecycle("running", text)

    def mark_gap(self, gate: RealtimeGains) -> None:
        if gate.check_gap(self.steps_done):
            self.counts["gaps"] += 1
            held = "scenario.safe_gains" if gate.safe is not None else "the last good gains"
            text = (f"command gap: no GainCommand for {self.timeout_steps} steps at step "
                    f"{self.steps_done}; holding {held}")
            log.warning("%s", text)
            self.ctx.lifecycle("running", text)
