"""What the learner sees of the loop, and the transition it learns from.

A `StepObservation` is produced once per learning step by whoever runs the plant (in-process
runner or the plant service). A `Transition` is learner-independent (measurements, set points,
gains, rewards) plus hints only its own learner can use (tables and action indices it chose),
so that a shared replay memory can carry it to other learners.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import msgspec
import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]


@dataclass(frozen=True)
class StepObservation:
    """The loop after one learning step (or at the start of the run, with no ticks yet).

    y: filtered measurement at the step's end, per DOF.
    ref: set point in force for the coming step, per DOF.
    ref_step: set point during the step just run.
    e_start: error (ref_step - filtered) at the first tick of the step just run.
    e_ticks: error after each tick of the step just run, shape (ticks, DOF).
    """

    y: Array
    ref: Array
    ref_step: Array
    e_start: Array
    e_ticks: Array = field(default_factory=lambda: np.zeros((0, 2)))

    @staticmethod
    def initial(y: Array, ref: Array) -> StepObservation:
        n = len(y)
        e0 = np.asarray(ref, float) - np.asarray(y, float)
        return StepObservation(
            y=np.asarray(y, float),
            ref=np.asarray(ref, float),
            ref_step=np.asarray(ref, float),
            e_start=e0,
            e_ticks=np.zeros((0, n)),
        )


class Hint(msgspec.Struct, frozen=True, array_like=True):
    """One sub-learner's own bookkeeping for a transition (meaningless to other learners)."""

    table: int  # table the action was chosen in
    action: int  # action index within that table
    next_table: int  # table the next state was found in
    use_a: bool  # A/B draw: True updates QA, False updates QB


class Transition(msgspec.Struct, frozen=True):
    """One learning step, in learner-independent form plus the source learner's hints."""

    source: str  # learner id
    seq: int  # learner's step number, from 0
    y: tuple[float, ...]  # filtered measurement at the step's start
    ref: tuple[float, ...]  # set point during the step
    gains: tuple[float, ...]  # gains applied during the step (flat, per DOF)
    reward: tuple[float, ...]  # one per sub-learner (1 when joint, DOF count when per_dof)
    y_next: tuple[float, ...]  # filtered measurement at the step's end
    ref_next: tuple[float, ...]  # set point for the next step
    excited: tuple[bool, ...]  # per DOF: the step started outside the settling band
    hints: tuple[Hint, ...] = ()  # one per sub-learner
