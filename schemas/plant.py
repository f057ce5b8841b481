"""Plant configuration: which robot, its measurement noise and the plant changes of a scenario."""

from __future__ import annotations

from typing import Literal

import msgspec

PlantKind = Literal["husky", "quadrotor"]
ChangeKind = Literal["friction", "torque_derate", "delay", "payload"]


class PlantChange(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """A change of the plant at a given time (a disturbance the learner must adapt to)."""

    t_s: float  # simulated time at which the change applies
    kind: ChangeKind  # friction: ground friction factor; torque_derate: actuator torque factor;
    # delay: command delay in control ticks; payload: added mass fraction of the chassis
    value: float


class PlantConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Options of the simulated robot."""

    kind: PlantKind = "husky"
    model_version: int = 1  # MJCF file husky_v1.xml / quadrotor_v1.xml
    noise_v_mps: float = 0.005  # std of the measurement noise on v_x
    noise_w_radps: float = 0.01  # std of the measurement noise on w_z
    hover_s: float = 3.0  # quadrotor: take-off and hover before learning starts
    hover_z_m: float = 1.0  # quadrotor: hover altitude
    changes: tuple[PlantChange, ...] = ()
