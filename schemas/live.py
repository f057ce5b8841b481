"""What the live view adds for plotting, and the `[HOST:]PORT` it serves on.

The live view (`dqpid run --live`) serves the run's own channels with the MCAP's JSON Schemas;
these two messages are derived from them so that a Foxglove Plot panel needs one short path
per line (`…/tracking.v_x.set_point` against `….v_x.measurement`) instead of array indices.
They are never on the bus and never recorded: the recording's PlantState and AgentStatus hold
the same numbers. DOFs are named by the scenario's `plant.dofs` (default v_x, w_z); a value
beyond them gets `dof2`, ...
"""

from __future__ import annotations

import re
from collections.abc import Sequence

import msgspec

from dqpid.schemas.messages import AgentStatus, PlantState
from dqpid.schemas.plant import DEFAULT_DOFS

DOF_NAMES: tuple[str, ...] = DEFAULT_DOFS
LIVE_HOST = "127.0.0.1"  # loopback unless the address names another host
_ADDRESS = re.compile(r"(?:(?P<host>[^\s:]+|\[[0-9A-Fa-f:.]+\]):)?(?P<port>\d{1,5})")


class DofTracking(msgspec.Struct, frozen=True, kw_only=True):
    set_point: float
    measurement: float  # filtered: what the PID and the learner see
    raw: float  # the noisy measurement
    error: float  # set_point - measurement
    u: float  # PID output after clamping
    kp: float
    ki: float
    kd: float  # 0 for a PI


class PlantTracking(msgspec.Struct, frozen=True, kw_only=True):
    """One tick of one plant, per DOF by name."""

    plant_id: str
    tick: int
    t_s: float  # simulated time
    dofs: dict[str, DofTracking]


class LearnerProgress(msgspec.Struct, frozen=True, kw_only=True):
    reward: float
    epsilon: float
    depth: int  # depth of the table the action came from
    max_depth: int
    tables: int


class AgentLearning(msgspec.Struct, frozen=True, kw_only=True):
    """One learning step of one agent, per learner (one per DOF) by DOF name."""

    agent_id: str
    step: int
    t_s: float
    learners: dict[str, LearnerProgress]


def dof_name(index: int, dofs: Sequence[str] = DOF_NAMES) -> str:
    return dofs[index] if index < len(dofs) else f"dof{index}"


def tracking_from_state(state: PlantState, dofs: Sequence[str] = DOF_NAMES) -> PlantTracking:
    n = len(state.ref)
    per = len(state.gains) // n if n else 0
    per_dof = {}
    for d in range(n):
        g = state.gains[d * per:(d + 1) * per]
        per_dof[dof_name(d, dofs)] = DofTracking(
            set_point=state.ref[d], measurement=state.y_filt[d], raw=state.y_raw[d],
            error=state.ref[d] - state.y_filt[d], u=state.u[d],
            kp=g[0] if per > 0 else 0.0, ki=g[1] if per > 1 else 0.0,
            kd=g[2] if per > 2 else 0.0)
    return PlantTracking(plant_id=state.plant_id, tick=state.tick, t_s=state.t_ns * 1e-9,
                         dofs=per_dof)


def learning_from_status(status: AgentStatus, dofs: Sequence[str] = DOF_NAMES) -> AgentLearning:
    def at(values: tuple[float, ...] | tuple[int, ...], i: int) -> float:
        return values[i] if i < len(values) else 0

    learners = {
        dof_name(i, dofs): LearnerProgress(
            reward=float(status.reward[i]), epsilon=float(at(status.epsilon, i)),
            depth=int(at(status.depth, i)), max_depth=int(at(status.max_depth, i)),
            tables=int(at(status.tables, i)))
        for i in range(len(status.reward))
    }
    return AgentLearning(agent_id=status.agent_id, step=status.step, t_s=status.t_ns * 1e-9,
                         learners=learners)


def live_address(text: str) -> tuple[str, int]:
    """`[HOST:]PORT` as (host, port), loopback when no host is given; ValueError naming the
    expected form."""
    m = _ADDRESS.fullmatch(text.strip())
    port = int(m["port"]) if m else 0
    if m is None or not 1 <= port <= 65535:
        raise ValueError(f"expected [HOST:]PORT with a port in 1..65535 (e.g. 8765 or "
                         f"0.0.0.0:8765), got {text!r}")
    return (m["host"] or LIVE_HOST).strip("[]"), port
