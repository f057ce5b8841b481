"""The plant service's realtime mode: the driver, tick deadlines and which gains a tick gets.

Pure bookkeeping on the monotonic clock and the commands the service accepted, tested without
a bus: a late plant skips ahead instead of bursting, and a command gap holds the safe gains.
"""

from __future__ import annotations

import logging
import queue
import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from dqpid.bus import Delivery
from dqpid.plants.loop import StepResult as LoopStep
from dqpid.plants.loop_step import merge_ticks
from dqpid.schemas.messages import GainCommand, RunControl

if TYPE_CHECKING:
    from dqpid.services.plant.service import PlantService

log = logging.getLogger("dqpid.plant")
POLL_S = 0.05


class RealtimeClock:
    """Tick deadlines on the monotonic clock; a late plant skips ahead instead of bursting."""

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self.next = time.monotonic()

    def restart(self) -> None:
        self.next = time.monotonic() + self.period_s

    def remaining(self) -> float:
        return self.next - time.monotonic()

    def due(self) -> bool:
        now = time.monotonic()
        if now < self.next:
            return False
        # More than one period late (a stalled machine): resume the cadence from now.
        self.next = max(self.next + self.period_s, now)
        return True


class RealtimeGains:
    """Which gains the next tick gets: the newest valid command, or the safe/held gains."""

    def __init__(self, timeout_steps: int, safe_gains: Sequence[float]) -> None:
        self.timeout_steps = timeout_steps
        self.safe = np.asarray(safe_gains, dtype=np.float64) if safe_gains else None
        self.last_step = -1  # step number of the newest accepted command
        self.last_at = 0  # plant step when it arrived (the start counts as one)
        self.in_gap = False
        self._new: np.ndarray | None = None

    def offer(self, gains: np.ndarray, step: int, at_step: int) -> bool:
        """Accept a valid command; True if it ends a marked gap."""
        self._new, self.last_step, self.last_at = gains, step, at_step
        ended, self.in_gap = self.in_gap, False
        return ended

    def take(self) -> np.ndarray | None:
        """Gains to set at this tick boundary (None: keep what the loop holds)."""
        gains, self._new = self._new, None
        return gains

    def check_gap(self, at_step: int) -> bool:
        """True once when a gap starts; queues the safe gains for the next tick."""
        if self.in_gap or at_step - self.last_at < self.timeout_steps:
            return False
        self.in_gap = True
        if self.safe is not None:
            self._new = self.safe
        return True


class RealtimeDriver:
    """The plant service's realtime mode: its loop ticks on the clock (see service.py)."""

    def __init__(self, plant: PlantService) -> None:
        self.plant = plant

    def serve(self) -> int:
        p = self.plant
        clock = RealtimeClock(p.scenario.timing.control_dt_s / p.time_scale)
        gate = RealtimeGains(p.timeout_steps, p.scenario.safe_gains)
        parts: list[LoopStep] = []
        while not p.ctx.stop.is_set():
            p.ctx.beat()
            for delivery in self._drain(clock.remaining() if p.started else POLL_S):
                msg = delivery.message
                if isinstance(msg, RunControl):
                    was_started = p.started
                    if not p.on_control(msg):
                        return 0
                    if p.started and not was_started:
                        clock.restart()
                elif isinstance(msg, GainCommand) and p.addressed(msg):
                    self.on_command_realtime(msg, gate)
            if p.started and clock.due():
                parts.append(p.loop.step(gate.take()))
                p.publish_ticks(parts[-1])  # when it happens, stamped with its wall time
                if len(parts) == p.scenario.timing.ticks_per_step:
                    merged, parts = merge_ticks(parts, p.steps_done), []
                    if merged.autotune:  # the prefix: ticks only, nothing learns from them
                        if not p.loop.autotuning:
                            p.publish_first()
                        continue
                    p.publish_step(merged, ticks=False)  # the step's ticks are out already
                    self.mark_gap(gate)
        return 0

    def _drain(self, wait_s: float) -> list[Delivery[Any]]:
        """Everything queued, waiting at most wait_s for the first item."""
        p = self.plant
        try:
            items = [p.inbox.get(timeout=max(0.0, min(wait_s, POLL_S)))]
        except queue.Empty:
            return []
        while True:
            try:
                items.append(p.inbox.get_nowait())
            except queue.Empty:
                return items

    def on_command_realtime(self, cmd: GainCommand, gate: RealtimeGains) -> None:
        p = self.plant
        if cmd.step > p.steps_done:
            p.reject("future_step")
            return
        if cmd.step <= gate.last_step:
            p.reject("stale_step")
            return
        gains, reason, _ = p.loop.vet_gains(cmd.gains, p.scenario.agent.gain_max)
        if gains is None:
            p.reject(reason)
            return
        ended = gate.offer(gains, cmd.step, p.steps_done)
        if ended:
            text = f"command gap ended at step {p.steps_done}"
            log.info("%s", text)  # the log says what the recording's Lifecycle says
            p.ctx.lifecycle("running", text)

    def mark_gap(self, gate: RealtimeGains) -> None:
        p = self.plant
        if gate.check_gap(p.steps_done):
            p.counts["gaps"] += 1
            held = "scenario.safe_gains" if gate.safe is not None else "the last good gains"
            text = (f"command gap: no GainCommand for {p.timeout_steps} steps at step "
                    f"{p.steps_done}; holding {held}")
            log.warning("%s", text)
            p.ctx.lifecycle("running", text)
