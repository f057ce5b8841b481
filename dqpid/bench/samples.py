"""Realistic messages for the bench: the sizes and shapes a Husky run puts on the wire.

Values vary from message to message (drawn from a seeded generator), so compression and
encoding see data like a run's, not one repeated record.
"""

from __future__ import annotations

import numpy as np

from dqpid.core.observation import Hint as CoreHint
from dqpid.core.observation import Transition as CoreTransition
from dqpid.schemas.messages import GainCommand, PlantState, StepResult, Transition

AGENT = "agent0"
PLANT = "plant0"
SOURCE = "agent0"
TICKS_PER_STEP = 10
GAINS = (1.02, 1.90, 0.29, 1.90)


def _pair(rng: np.random.Generator, scale: float = 0.1) -> tuple[float, float]:
    a, b = rng.normal(0.0, scale, 2)
    return float(a), float(b)


def gain_command(step: int) -> GainCommand:
    return GainCommand(agent_id=AGENT, plant_id=PLANT, step=step, gains=GAINS,
                       t_ns=step * 1_000_000_000)


def step_result(step: int, seed: int = 0) -> StepResult:
    """A StepResult with one learning step's ticks, like the plant publishes."""
    rng = np.random.default_rng([seed, step])
    ticks = tuple(_pair(rng, 0.05) for _ in range(TICKS_PER_STEP))
    return StepResult(plant_id=PLANT, step=step, t_ns=step * 1_000_000_000,
                      y=_pair(rng), ref=(0.33, -0.19), ref_step=(0.33, -0.19),
                      e_start=_pair(rng), e_ticks=ticks)


def plant_states(n: int, seed: int = 0) -> list[PlantState]:
    rng = np.random.default_rng(seed)
    states = []
    for tick in range(n):
        x, y = rng.normal(0.0, 5.0, 2)
        states.append(PlantState(
            plant_id=PLANT, tick=tick, t_ns=tick * 100_000_000,
            wall_t_ns=1_700_000_000_000_000_000 + tick, ref=(0.33, -0.19), y_raw=_pair(rng),
            y_filt=_pair(rng), u=_pair(rng, 0.4), x_m=float(x), y_m=float(y), z_m=0.13,
            yaw_rad=float(rng.uniform(-3.1, 3.1)), gains=GAINS,
        ))
    return states


def core_transitions(n: int, seed: int = 0) -> list[CoreTransition]:
    """A learner's transitions in seq order (two DOF, joint factoring: one reward, one hint)."""
    rng = np.random.default_rng(seed)
    out = []
    for seq in range(n):
        out.append(CoreTransition(
            source=SOURCE, seq=seq, y=_pair(rng), ref=(0.33, -0.19), gains=GAINS,
            reward=(float(rng.uniform()),), y_next=_pair(rng), ref_next=(0.33, -0.19),
            excited=(True, True), hints=(CoreHint(0, int(rng.integers(0, 81)), 0, seq % 2 == 0),),
        ))
    return out


def wire_transitions(n: int, seed: int = 0) -> list[Transition]:
    return [Transition.from_core(t) for t in core_transitions(n, seed)]

