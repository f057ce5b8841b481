"""When a run begins with the relay autotune, how long that prefix is and how its span is said
(no simulator here, so the supervisor and the agent can ask without loading MuJoCo).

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


def autotune_prefix_s(scenario: Scenario, baseline: str | None = None) -> float:
    """Simulated seconds of the autotune prefix a run begins with (0.0: none); learning time
    starts there (the control loop's `prefix_s` once it ran)."""
    if not starts_with_autotune(scenario, baseline):
        return 0.0
    return autotune_steps(scenario) * scenario.step_s


def learning_starts_text(prefix_s: float) -> str:
    """Where learning time starts after an autotune prefix, worded alike in the summary, the
    report and the progress lines (a step counts learning time, the sim time the prefix too)."""
    return f"learning time starts at {prefix_s:.0f} s"


def autotune_span_text(prefix_s: float) -> str:
    """The relay prefix a run began with, and when learning time starts (summary, report)."""
    return (f"autotune relay experiment 0–{prefix_s:.0f} s (counted in the IAE); "
            f"{learning_starts_text(prefix_s)}")


def sim_time_text(steps_done: int, step_s: float, prefix_s: float = 0.0) -> str:
    """The sim time after `steps_done` learning steps, and where learning time starts when
    a prefix ran: "sim time 380 s; learning time starts at 80 s"."""
    text = f"sim time {prefix_s + steps_done * step_s:.0f} s"
    return f"{text}; {learning_starts_text(prefix_s)}" if prefix_s > 0 else text
