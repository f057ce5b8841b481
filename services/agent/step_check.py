"""Which StepResult an agent may take: the next step of its own plant, never beyond the run.

Pure (no bus, no clock of its own), so it is tested without processes. A StepResult is the
plant's word on what happened; a forged one (a number far ahead, or past the run's `steps`)
would end the learner's run at once or skip its steps, so it is refused and counted by reason:

- "beyond_steps": its step is past the run's last (`steps`): no plant sends one;
- "old_step": already answered (a resent or duplicated result);
- "future_step": in lockstep anything but the very next step (the plant runs a step only when
  the agent's command for the one before arrives, so it can never be ahead); in realtime a
  step the plant's clock cannot have reached yet: more than it runs in the wall time since the
  run's start (plus `REALTIME_SLACK` for jitter). The bound is the start, not the last step
  heard: after a partition the queued results arrive late and the plant is further ahead than
  the time since the agent last heard it says.
"""

from __future__ import annotations

import math

from dqpid.schemas.messages import StepResult

REALTIME_SLACK = 2  # steps a realtime plant may be ahead beyond what the clock allows


def steps_possible(elapsed_s: float, time_scale: float, step_s: float) -> int:
    """The furthest step a realtime plant can have reached `elapsed_s` wall seconds after its
    clock started (with REALTIME_SLACK for jitter)."""
    return math.ceil(max(elapsed_s, 0.0) * time_scale / step_s) + REALTIME_SLACK


def step_reject(k: int, expect: int, steps: int, ahead: int | None) -> str:
    """Why StepResult(k) is refused ("" if it may be taken). `expect`: the next step the agent
    waits for; `ahead`: how far past it a realtime plant may be (None: lockstep, not at all)."""
    if k > steps:
        return "beyond_steps"
    if k < expect:
        return "old_step"
    if k > expect + (ahead or 0):
        return "future_step"
    return ""


def step_problem(msg: StepResult, n_dof: int) -> str:
    """Why a StepResult cannot be an observation of a plant tuning `n_dof` DOFs ("" if it
    can)."""
    if (not len(msg.y) == len(msg.ref) == len(msg.ref_step) == len(msg.e_start) == n_dof
            or any(len(row) != n_dof for row in msg.e_ticks)):
        return "wrong_shape"
    if msg.step > 0 and not msg.e_ticks:
        return "no_ticks"
    return ""
