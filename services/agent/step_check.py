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

A StepResult whose per-DOF vectors do not have one value per tuned DOF is "wrong_shape". One
such among valid ones is a bad message (corrupted, or forged on an open bus): counted, and the
run goes on. A plant that speaks another layout (written for two DOFs, run with one) sends
nothing else, so `LayoutWatch` ends the run instead of letting it wait for a step that never
comes: when the plant's first `LAYOUT_EVIDENCE` StepResults (its own plant id) are all
wrong_shape with the same lengths and none fitted. Any StepResult of the right shape before
that, or ever after, disarms it for good, so it cannot end a run that was going.
"""

from __future__ import annotations

import json
import math

from dqpid.bus import RejectCounter
from dqpid.errors import MismatchError
from dqpid.plant_protocol import LAYOUT_EVIDENCE  # the protocol page states the rule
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


def vector_lengths(msg: StepResult) -> dict[str, int]:
    """The length of each per-DOF vector of `msg` (a row of e_ticks of another length than the
    first row is reported as e_ticks[j])."""
    lengths = {"y": len(msg.y), "ref": len(msg.ref), "ref_step": len(msg.ref_step),
               "e_start": len(msg.e_start)}
    for j, row in enumerate(msg.e_ticks):
        if j == 0 or len(row) != len(msg.e_ticks[0]):
            lengths["e_ticks rows" if j == 0 else f"e_ticks[{j}]"] = len(row)
    return lengths


def layout_reason(plant_id: str, lengths: dict[str, int], dofs: tuple[str, ...]) -> str:
    """One line: which fields of the plant's StepResults have which lengths, against the
    scenario's DOFs."""
    wrong = {name: n for name, n in lengths.items() if n != len(dofs)}
    if len(set(wrong.values())) == 1:
        (n,) = set(wrong.values())
        what = f"per-DOF vectors of {n} value{'s' * (n != 1)} (StepResult {', '.join(wrong)})"
    else:
        what = "StepResults with " + ", ".join(f"{name} of {n}" for name, n in wrong.items())
    tuned = f"{len(dofs)} DOF{'s' * (len(dofs) != 1)}"
    return (f"{plant_id} sends {what}; this scenario tunes {tuned} "
            f"(plant.dofs = {json.dumps(list(dofs))}): {LAYOUT_EVIDENCE} of its StepResults, "
            "none of the right shape, were rejected as wrong_shape")


class LayoutWatch:
    """Whether the plant speaks another layout than the scenario (see the module docstring)."""

    def __init__(self, plant_id: str, dofs: tuple[str, ...],
                 evidence: int = LAYOUT_EVIDENCE) -> None:
        self.plant_id, self.dofs, self.evidence = plant_id, dofs, evidence
        self.fitted = False  # a StepResult of the right shape came: never judge again
        self.layout: tuple[int, ...] = ()  # y, ref, ref_step, e_start lengths of the streak
        self.streak = 0

    @property
    def doubting(self) -> bool:
        """Wrong-shaped StepResults came and none fitted yet: worth asking the plant again."""
        return not self.fitted and self.streak > 0

    def check(self, msg: StepResult, problem: str, rejects: RejectCounter) -> bool:
        """`note` for the agent's loop: MismatchError (counted as `problem` first) when the run
        must stop; else whether to ask the plant again at once (`doubting`), so the watch has
        its evidence in milliseconds, not one --resend-s apart."""
        mismatch = self.note(msg, problem)
        if mismatch:  # the supervisor fails the run with this line
            rejects.add(problem)
            raise MismatchError(mismatch)
        return self.doubting

    def note(self, msg: StepResult, problem: str) -> str:
        """Take the shape check's verdict (`step_problem`) on a StepResult of this plant; the
        one-line reason the run must stop, or ""."""
        if self.fitted:
            return ""
        if problem != "wrong_shape":
            self.fitted = True
            return ""
        # StepResult 0 has no ticks: the layout is that of the vectors every step has.
        layout = (len(msg.y), len(msg.ref), len(msg.ref_step), len(msg.e_start))
        if layout != self.layout:
            self.layout, self.streak = layout, 0
        self.streak += 1
        if self.streak < self.evidence:
            return ""
        return layout_reason(self.plant_id, vector_lengths(msg), self.dofs)
