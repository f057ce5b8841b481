"""The wire messages a plant's learning step becomes (the plant service and `dqpid sim` alike)."""

from __future__ import annotations

import time

from dqpid.plants.loop import StepResult as LoopStep
from dqpid.schemas.messages import PlantState, StepResult, sim_time_ns, wire_floats


def step_result(res: LoopStep, plant_id: str, step: int) -> StepResult:
    """The StepResult that ends a loop step: the observation the learner waits for."""
    return StepResult.from_observation(res.observation(), plant_id=plant_id, step=step,
                                       t_ns=sim_time_ns(res.t_s[-1]), wall_t_ns=time.time_ns())


def tick_states(res: LoopStep, plant_id: str, first_tick: int) -> list[PlantState]:
    """One PlantState per tick of a loop step (rows in tick order)."""
    now = time.time_ns()
    return [
        PlantState(
            plant_id=plant_id, tick=first_tick + j, t_ns=sim_time_ns(res.t_s[j]), wall_t_ns=now,
            ref=wire_floats(res.ref[j]), y_raw=wire_floats(res.y_raw[j]),
            y_filt=wire_floats(res.y_filt[j]),
            u=wire_floats(res.u[j]), x_m=float(res.pose[j, 0]), y_m=float(res.pose[j, 1]),
            z_m=float(res.pose[j, 2]), yaw_rad=float(res.pose[j, 3]),
            roll_rad=float(res.pose[j, 4]), pitch_rad=float(res.pose[j, 5]),
            gains=wire_floats(res.gains[j]),
        )
        for j in range(len(res.t_s))
    ]
