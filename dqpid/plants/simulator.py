"""The small interface every MuJoCo plant offers, and helpers the plants share.

A simulator knows nothing of PID gains, set points, noise or time of learning: it takes one
command per tuned DOF per control tick (u = (u1, u2) for the default (v_x, w_z); the order of
`config.dofs`), holds it for the tick (running its own fixed inner loops at 100 Hz), and
returns the noise-free reading (every velocity it measures, and the pose) at the tick's end;
`measure(reading, dofs)` picks the tuned DOFs' values from it.
Plant changes reach it as absolute factors relative to the nominal model, so applying the same
change twice is harmless and `reset()` restores the nominal plant.

Invariants: `reset()` must be called before `apply()`; a non-finite or unstable physics state
raises `PlantError` (MuJoCo itself would silently reset the state and carry on).
"""

from __future__ import annotations

import math
from typing import NamedTuple, Protocol

import mujoco

from dqpid.errors import PlantError
from dqpid.schemas.plant import DofName

INNER_RATE_S = 0.01  # fixed inner loops and command shaping run at 100 Hz

# MuJoCo resets mjData on these and only counts a warning; we refuse to continue instead.
_BAD_STATE_WARNINGS = (
    mujoco.mjtWarning.mjWARN_BADQPOS,
    mujoco.mjtWarning.mjWARN_BADQVEL,
    mujoco.mjtWarning.mjWARN_BADQACC,
    mujoco.mjtWarning.mjWARN_BADCTRL,
)


class Reading(NamedTuple):
    """Noise-free measurement and pose at the end of a tick (world frame, angles in rad, ZYX
    Euler angles: yaw about world z, then pitch, then roll)."""

    v_x: float  # forward speed, m/s (Husky: body frame; quadrotor: heading frame)
    w_z: float  # yaw rate, rad/s
    x: float
    y: float
    z: float
    yaw: float
    roll: float = 0.0
    pitch: float = 0.0
    v_z: float = 0.0  # climb rate, m/s (world frame), where the plant measures it

    @property
    def pose(self) -> tuple[float, float, float, float, float, float]:
        """x, y, z, yaw, roll, pitch."""
        return self.x, self.y, self.z, self.yaw, self.roll, self.pitch


def measure(reading: Reading, dofs: tuple[DofName, ...]) -> tuple[float, ...]:
    """The reading's value of each tuned DOF, in order (a DOF is a field of `Reading`)."""
    return tuple(getattr(reading, d) for d in dofs)


class Commands:
    """Which command slot drives each DOF a plant offers: the scenario tunes a subset of them
    (`config.dofs`, in the plant's order); an untuned DOF's command is 0."""

    def __init__(self, offered: tuple[DofName, ...], tuned: tuple[DofName, ...], kind: str):
        if not set(tuned) <= set(offered):
            raise PlantError(f"{kind} cannot tune {sorted(set(tuned) - set(offered))}; it "
                             f"offers {list(offered)}")
        self.tuned = tuned
        self._slots = tuple(tuned.index(d) if d in tuned else None for d in offered)

    def split(self, u: tuple[float, ...]) -> tuple[float, ...]:
        """The command of every offered DOF, in the plant's order."""
        if len(u) != len(self.tuned):
            raise PlantError(f"expected {len(self.tuned)} commands ({', '.join(self.tuned)}), "
                             f"got {len(u)}")
        return tuple(0.0 if i is None else u[i] for i in self._slots)


class Simulator(Protocol):
    """One plant: command in for a tick, reading out."""

    kind: str
    dofs: tuple[DofName, ...]  # the DOFs this plant can tune, in command order (PLANT_DOFS)
    tick_s: float
    model: mujoco.MjModel
    data: mujoco.MjData

    def reset(self) -> Reading:
        """Nominal plant at rest, ready for learning (settled on the ground, or hovering)."""
        ...

    def apply(self, *u: float) -> Reading:
        """Hold the command (one value per tuned DOF, `config.dofs` order) for one tick and
        return the reading at its end."""
        ...

    def set_friction(self, factor: float) -> None:
        """Ground friction (Husky) or aerodynamic drag (quadrotor) = nominal × factor."""
        ...

    def set_torque_derate(self, factor: float) -> None:
        """Actuator torque range (Husky) or thrust per command (quadrotor) = nominal × factor."""
        ...

    def set_payload(self, fraction: float) -> None:
        """Chassis mass and inertia = nominal × (1 + fraction)."""
        ...


def substeps(model: mujoco.MjModel, tick_s: float) -> tuple[int, int]:
    """(inner-loop periods per tick, physics steps per inner period), checked to be integers."""
    per_inner = INNER_RATE_S / model.opt.timestep
    per_tick = tick_s / INNER_RATE_S
    for value, what in ((per_inner, "inner period / timestep"), (per_tick, "tick / inner period")):
        if abs(value - round(value)) > 1e-9 or round(value) < 1:
            raise PlantError(f"{what} must be a whole number >= 1, got {value:.6g} "
                             f"(tick {tick_s} s)")
    return round(per_tick), round(per_inner)


class StateGuard:
    """Detects MuJoCo's bad-state warnings raised since the last check."""

    def __init__(self, data: mujoco.MjData):
        self._data = data
        self._seen = self._counts()

    def _counts(self) -> tuple[int, ...]:
        return tuple(int(self._data.warning[w].number) for w in _BAD_STATE_WARNINGS)

    def rearm(self) -> None:
        self._seen = self._counts()

    def check(self, kind: str) -> None:
        counts = self._counts()
        if counts != self._seen:
            names = [w.name for w, a, b in zip(_BAD_STATE_WARNINGS, counts, self._seen, strict=True)
                     if a != b]
            self._seen = counts
            raise PlantError(f"{kind} simulation became unstable ({', '.join(names)} at "
                             f"t = {self._data.time:.3f} s): non-finite or huge state")


def check_reading(reading: Reading, kind: str) -> Reading:
    """The reading itself, or PlantError when any value is NaN or infinite."""
    if not all(math.isfinite(v) for v in reading):
        raise PlantError(f"{kind} reading is not finite: {reading}")
    return reading


def yaw_of(qw: float, qx: float, qy: float, qz: float) -> float:
    """Heading (rotation about world z) of a unit quaternion (w, x, y, z), ZYX convention."""
    return math.atan2(2.0 * (qw * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))


def roll_pitch_of(qw: float, qx: float, qy: float, qz: float) -> tuple[float, float]:
    """Roll and pitch of a unit quaternion (w, x, y, z), ZYX convention (as `yaw_of`)."""
    roll = math.atan2(2.0 * (qw * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (qw * qy - qx * qz))))
    return roll, pitch


def refresh_constants(model: mujoco.MjModel) -> None:
    """Recompute mass-dependent model constants (invweight0 etc.) after a mass change.

    mj_setConst writes into the data it is given, so it gets a scratch MjData and the running
    state is left untouched.
    """
    mujoco.mj_setConst(model, mujoco.MjData(model))
