"""When a run begins with the relay autotune, and how long that prefix is (no simulator here,
so the supervisor and the agent can ask without loading MuJoCo).

The prefix itself runs in `dqpid.plants.loop.ControlLoop` (see its docstring): a conservative
PI for `AUTOTUNE_APPROACH_S`, then the relay (`dqpid.plants.relay`) for at least
`AUTOTUNE_RELAY_S`, ending on a learning-step boundary.
"""

from __future__ import annotations

import math

from dqpid.schemas.scenario import Scenario

AUTOTUNE_APPROACH_S = 20.0  # conservative PI to the first set point before the relay
AUTOTUNE_APPROACH_GAINS = (1.0, 0.3)  # (kp, ki) per DOF (kd 0) while approaching
AUTOTUNE_RELAY_S = 60.0  # relay experiment (at least; the prefix ends on a step boundary)
AUTOTUNE_RELAY_H = 0.1  # relay half-height as a fraction of u_max


def starts_with_autotune(scenario: Scenario, baseline: str | None = None) -> bool:
    """Whether a run begins with the autotune prefix: the learner starts from its gains, the
    fixed-autotune baseline holds them, the adaptive baseline starts from them. The
    fixed-initial baseline holds the learner's initial gains, so where those are the
    autotune's it runs the same prefix (and is then fixed-autotune)."""
    from_autotune = scenario.agent.initial_gains == "autotune"
    if baseline is not None:
        return baseline in ("fixed-autotune", "adaptive") or (baseline == "fixed-initial"
                                                              and from_autotune)
    return from_autotune


def autotune_wall_s(scenario: Scenario) -> float:
    """Wall seconds the autotune prefix takes before StepResult(0) in realtime (0: none, or
    lockstep, where it runs as fast as the plant can)."""
    if scenario.mode != "realtime" or not starts_with_autotune(scenario):
        return 0.0
    return autotune_steps(scenario) * scenario.step_s / scenario.timing.time_scale


def autotune_steps(scenario: Scenario) -> int:
    """Learning-step-sized blocks the autotune prefix takes (whole steps, rounded up)."""
    return math.ceil((AUTOTUNE_APPROACH_S + AUTOTUNE_RELAY_S) / scenario.step_s - 1e-9)
