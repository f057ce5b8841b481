"""One learning step of the control loop, tick by tick: what `ControlLoop.step` returns.

Per-tick arrays are sampled at the end of each tick: t_s is that time, ref the set point that
was in force during the tick, y_* the measurement at its end, u the PID output (u_applied the
command the plant actually got, which differs under a delay change).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dqpid.core.observation import StepObservation
from dqpid.schemas.plant import PlantChange

Array = NDArray[np.float64]
PER_DOF = ("ref", "y_raw", "y_true", "y_filt", "u", "u_applied")  # one column per tuned DOF


@dataclass(frozen=True)
class StepResult:
    """One learning step, tick by tick (row k = end of tick k)."""

    step: int  # learning step index, from 0
    t_s: Array  # (ticks,) simulated time at the end of each tick, from the start of learning
    # Per-DOF columns hold one value per tuned DOF (scenario.dofs, in that order).
    ref: Array  # (ticks, n_dof) set point in force during the tick
    y_raw: Array  # (ticks, n_dof) noisy measurement at the tick's end (what the filter got)
    y_true: Array  # (ticks, n_dof) noise-free value at the tick's end
    y_filt: Array  # (ticks, n_dof) filtered measurement after the tick
    u: Array  # (ticks, n_dof) PID output
    u_applied: Array  # (ticks, n_dof) command the simulator got (delayed u under a delay change)
    pose: Array  # (ticks, 6) x, y, z, yaw, roll, pitch at the tick's end (m, rad)
    gains: Array  # (ticks, n_gains) gains held during the tick
    e_start: Array  # (n_dof,) error at the first tick (ref − filtered before the PID ran)
    ref_next: Array  # (n_dof,) set point for the next step's first tick
    changes: tuple[PlantChange, ...] = ()  # plant changes that took effect during the step
    autotune: bool = False  # a step of the autotune prefix (relay experiment), not learning

    def observation(self) -> StepObservation:
        return StepObservation(
            y=self.y_filt[-1].copy(),
            ref=self.ref_next.copy(),
            ref_step=self.ref[0].copy(),
            e_start=self.e_start.copy(),
            e_ticks=self.ref - self.y_filt,
        )


def merge_ticks(parts: Sequence[StepResult], step: int) -> StepResult:
    """Single-tick loop steps joined into one learning step (what a multi-tick step returns)."""
    columns = ("t_s", "ref", "y_raw", "y_true", "y_filt", "u", "u_applied", "pose", "gains")
    merged = {c: np.concatenate([getattr(p, c) for p in parts]) for c in columns}
    return StepResult(step=step, e_start=parts[0].e_start, ref_next=parts[-1].ref_next,
                      changes=tuple(c for p in parts for c in p.changes),
                      autotune=all(p.autotune for p in parts), **merged)
