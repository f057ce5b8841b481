"""The plant service: one `ControlLoop` on the bus (protocol §2, §4 and the realtime mode).

Lockstep (reproduces `dqpid sim` bit for bit): on RunControl "start" the loop is reset with
`stream(seed, "plant", index)` and StepResult(step=0) is published; each GainCommand(step=k) from
its agent for the plant's current step k runs learning step k (`loop.step`), publishes
StepResult(step=k+1) (what the agent waits for) and then one PlantState per tick. Never more
than `steps` steps are run. With `services.pace` (pacing.py) each PlantState goes out at its
tick's paced wall time, stamped with it, and the StepResult after the step's last tick; the
ticks are computed as unpaced.

Realtime: after "start" the plant ticks on its own clock (one tick every control_dt_s /
time_scale wall seconds), publishes each tick's PlantState when it happens (stamped with its
wall time), applies the newest valid GainCommand at the next tick boundary and publishes a
StepResult every ticks_per_step ticks whatever the agent does. After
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
from dqpid.bus import Inbox, Publisher, Subscription
from dqpid.errors import ConfigError
from dqpid.plants.autotune import starts_with_autotune
from dqpid.plants.loop import ControlLoop
from dqpid.plants.loop import StepResult as LoopStep
from dqpid.plants.messages import step_result, tick_states
from dqpid.schemas.messages import (
    GainCommand,
    RunControl,
    StepResult,
    sim_time_ns,
)
from dqpid.schemas.scenario import Scenario
from dqpid.seeding import stream
from dqpid.services.context import ServiceContext
from dqpid.services.plant.pacing import Pacer
from dqpid.services.plant.realtime import RealtimeDriver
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
        pace = scenario.services.pace
        self.pacer = (Pacer(scenario.timing.control_dt_s, pace, ctx.stop, ctx.beat)
                      if pace and self.mode == "lockstep" else None)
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
        self.step_pub = Publisher(s, topics.plant_step(run, self.plant_id), seal=self.ctx.seal)
        self._open = [
            self.state_pub, self.step_pub,
            Subscription(s, topics.control(run), RunControl, inbox=self.inbox, rejects=rej,
                         seal=self.ctx.seal),
            # The lockstep loop waits in this channel itself (one wake-up per command).
            Subscription(s, topics.agent_gains(run, self.agent_id), GainCommand,
                         inbox=self.inbox, rejects=rej, wait=True, seal=self.ctx.seal),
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
        return RealtimeDriver(self).serve()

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
        """Reset; with an autotune start, run its prefix (lockstep: now; realtime: on the
        clock, StepResult(0) at its end); else StepResult(0) at once."""
        self.loop.reset()
        self.started = True
        if self.pacer is not None:
            self.pacer.restart()
        self.ctx.lifecycle("running", f"started ({self.mode})")
        self.step_pub.wait_matched(MATCH_WAIT_S)  # the agent's subscription, normally at once
        if starts_with_autotune(self.scenario):
            self.loop.start_autotune()
            log.info("autotune: relay experiment for the first %.0f s", self.loop.prefix_s)
            if self.mode != "lockstep":
                return
            while self.loop.autotuning:
                if not self.publish_ticks(self.loop.step()):
                    return  # stopped while paced
        self.publish_first()

    def publish_first(self) -> None:
        """StepResult(0): the observation learning starts from (after an autotune prefix, with
        the gains it found)."""
        tuned = self.loop.autotune_result
        if tuned is not None:
            text = f"autotune done at {self.loop.t_s:.0f} s: gains {list(tuned.gains)}"
            log.info("%s", text)
            self.ctx.lifecycle("running", text)
        self.publish_result(StepResult.from_observation(
            self.loop.observation(), plant_id=self.plant_id, step=0,
            t_ns=sim_time_ns(self.loop.t_s), wall_t_ns=time.time_ns(),
            autotune_gains=tuned.gains if tuned is not None else ()))

    def publish_ticks(self, res: LoopStep) -> bool:
        """The ticks of a step as PlantStates, in order (paced: each when due, stamped then);
        False if the plant was stopped while it waited."""
        first_tick = self.counts["ticks"]
        self.counts["ticks"] += len(res.t_s)
        for state in tick_states(res, self.plant_id, first_tick):
            if self.pacer is not None:
                if not self.pacer.wait_for(state.tick + 1):
                    return False
                state = msgspec.structs.replace(state, wall_t_ns=time.time_ns())
            self.state_pub.put(state)
        return True

    def publish_result(self, result: StepResult) -> None:
        self.last_result = result
        self.step_pub.put(result)

    def publish_step(self, res: LoopStep, ticks: bool = True) -> None:
        """The step's StepResult and (`ticks`) its ticks as PlantStates, in order.

        The learner waits for the StepResult; sending it first lets it learn and choose the
        next gains while the ten PlantStates (for the logger) are still going out. Paced, the
        ticks go first, each when due, and the StepResult when the step has ended. Realtime
        publishes each tick as it happens (`ticks=False` here).
        """
        self.counts["steps"] += 1
        if self.pacer is not None and ticks:
            if self.publish_ticks(res):
                self.publish_result(step_result(res, self.plant_id, self.steps_done))
            return
        self.publish_result(step_result(res, self.plant_id, self.steps_done))
        if ticks:
            self.publish_ticks(res)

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
