"""Plant configuration: which robot, its measurement noise and the plant changes of a scenario.

Limits live in the types (msgspec `Meta`) and in `__post_init__`, so a bad `[plant]` table fails
when the scenario is decoded, with the key path, not in the middle of a run.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from types import MappingProxyType
from typing import Annotated, Literal

import msgspec

# The simulators of `dqpid.plants.registry`, or "external": a plant of its own (a robot,
# another simulator) that joins a `dqpid run` over the bus (docs/plant-protocol.md).
PlantKind = Literal["husky", "quadrotor", "external"]
EXTERNAL: PlantKind = "external"
ChangeKind = Literal["friction", "torque_derate", "delay", "payload"]

# A tuned DOF is a velocity of the robot's body: linear v_* in m/s, angular w_* in rad/s
# (x forward, z up). The PID of DOF i reads its measurement and drives command u[i].
DofName = Literal["v_x", "v_y", "v_z", "w_x", "w_y", "w_z"]
# The DOFs each plant can tune, in the order of its commands; a scenario tunes a subset of them
# in this order ($.plant.dofs). A new tuned DOF is a new name here and in the simulator (its
# command and measurement), nothing else. An external plant speaks the plant protocol, which
# leaves the choice to it.
PLANT_DOFS: Mapping[str, tuple[DofName, ...]] = MappingProxyType({
    "husky": ("v_x", "w_z"),
    "quadrotor": ("v_x", "v_z", "w_z"),
    "external": ("v_x", "v_y", "v_z", "w_x", "w_y", "w_z"),
})
DEFAULT_DOFS: tuple[DofName, ...] = ("v_x", "w_z")  # what every plant tuned before $.plant.dofs

MAX_DELAY_TICKS = 50  # longest command delay a change may ask for (5 s at 10 Hz)
# A change applies at the first control tick whose start time t satisfies t_s <= t + this: tick
# times are k·T in floating point, so a change at t_s = k·T applies at tick k (the plant applies
# them by this rule, the per-phase metrics split a run by it).
CHANGE_DUE_EPS_S = 1e-9

NonNegative = Annotated[float, msgspec.Meta(ge=0.0)]
Positive = Annotated[float, msgspec.Meta(gt=0.0)]


class PlantChange(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """A change of the plant at a given time (a disturbance the learner must adapt to).

    Values are absolute, relative to the nominal plant: a later change of the same kind replaces
    an earlier one (friction 0.5 then friction 1.0 restores the nominal ground).
    """

    t_s: NonNegative  # simulated time from the start of learning at which the change applies
    kind: ChangeKind  # what changes; the meaning of `value` per kind:
    # friction: ground friction factor (quadrotor: aerodynamic drag factor), > 0
    # torque_derate: actuator torque range factor (quadrotor: thrust per command), in (0, 1.5]
    # delay: command delay in whole control ticks, 0 … MAX_DELAY_TICKS
    # payload: added chassis mass (and inertia) as a fraction of the chassis, > -1
    value: float

    @property
    def value_text(self) -> str:
        """The value as a reader takes it: a delay in its unit (ticks), a factor or fraction
        bare."""
        return f"{int(self.value)} ticks" if self.kind == "delay" else f"{self.value:g}"

    def __post_init__(self) -> None:
        v = self.value
        if not math.isfinite(v):
            raise ValueError(f"{self.kind} value must be finite, got {v}")
        if self.kind == "friction" and not v > 0:
            raise ValueError(f"friction factor must be > 0, got {v}")
        if self.kind == "torque_derate" and not 0 < v <= 1.5:
            raise ValueError(f"torque_derate factor must be in (0, 1.5], got {v}")
        if self.kind == "delay" and not (v == int(v) and 0 <= v <= MAX_DELAY_TICKS):
            raise ValueError(f"delay must be whole ticks in 0..{MAX_DELAY_TICKS}, got {v}")
        if self.kind == "payload" and not v > -1:
            raise ValueError(f"payload fraction must be > -1, got {v}")


class PlantConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Options of the simulated robot."""

    kind: PlantKind = "husky"  # "external": `dqpid run` starts no plant and waits for one
    model_version: Annotated[int, msgspec.Meta(ge=1)] = 1  # MJCF husky_v1.xml / quadrotor_v1.xml
    # Measurement noise std per control tick (white, Gaussian). 0.005 rad/s is the gyro noise
    # Clearpath's Gazebo descriptions give their IMU (hector_gazebo_ros_imu rateGaussianNoise
    # 0.005); 0.005 m/s is the same order for wheel odometry, whose encoder quantisation alone
    # would be ~3e-5 m/s at 10 Hz. (diff_drive_controller's declared twist covariance, 0.03 m/s
    # and 0.17 rad/s std, is a deliberately pessimistic EKF weight, not a noise level.)
    noise_v_mps: NonNegative = 0.005  # std of the measurement noise on v_x
    noise_w_radps: NonNegative = 0.005  # std of the measurement noise on w_z
    hover_s: NonNegative = 3.0  # quadrotor: take-off and hover before learning starts
    hover_z_m: Positive = 1.0  # quadrotor: hover altitude
    changes: tuple[PlantChange, ...] = ()
    # The DOFs the PIDs tune, a subset of the plant's (PLANT_DOFS) in its order. The quadrotor's
    # v_z replaces its internal altitude hold by a tuned climb-rate loop.
    dofs: tuple[DofName, ...] = DEFAULT_DOFS

    def noise_std(self) -> tuple[float, ...]:
        """Measurement noise std per tuned DOF: noise_v_mps on a v_*, noise_w_radps on a w_*."""
        return tuple(self.noise_v_mps if d[0] == "v" else self.noise_w_radps for d in self.dofs)
