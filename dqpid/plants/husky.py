"""Clearpath Husky as a `Simulator`: cmd_vel in, body-frame (v_x, w_z) out.

The command is treated like ROS's diff_drive_controller treats `cmd_vel`: saturated to
±1 m/s and ±2 rad/s, rate-limited to 3 m/s² and 6 rad/s² at 100 Hz inside the tick, then turned
into wheel speeds ω_L,R = (v ∓ ω·S/2)/r with S = 1.875 × track (Clearpath's
wheel_separation_multiplier, which compensates the skid-steer yaw deficit). The wheel servos
are MuJoCo velocity actuators (kv 200, ±60 N·m).

Speed: once the rate limiter has reached the command, the rest of the tick is one
`mj_step(nstep=…)` call, so Python work per physics step is near zero in steady state.
Measurements come from the `imu` site sensors (velocimeter x, gyro z), which MuJoCo evaluates
at the start of the last physics step of the tick (2 ms before its end).
"""

from __future__ import annotations

import mujoco

from dqpid.plants.mjcf import load_model
from dqpid.plants.simulator import (
    INNER_RATE_S,
    Commands,
    Reading,
    StateGuard,
    check_reading,
    refresh_constants,
    roll_pitch_of,
    substeps,
    yaw_of,
)
from dqpid.schemas.plant import PLANT_DOFS, PlantConfig

V_MAX_MPS = 1.0
W_MAX_RADPS = 2.0
A_MAX_MPS2 = 3.0
ALPHA_MAX_RADPS2 = 6.0
SEPARATION_MULTIPLIER = 1.875  # Clearpath husky_control: wheel_separation_multiplier
SETTLE_S = 0.5  # rest on the ground before learning, so contacts are settled at t = 0


def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


def _toward(x: float, target: float, step: float) -> float:
    """x moved toward target by at most step; lands exactly on target when within reach."""
    if abs(target - x) <= step:
        return target
    return x + step if target > x else x - step


class HuskySim:
    """The H4 skid-steer model of plants.md §3.1."""

    kind = "husky"
    dofs = PLANT_DOFS["husky"]  # u1 → v_x, u2 → w_z

    def __init__(self, config: PlantConfig, tick_s: float = 0.1,
                 separation_multiplier: float = SEPARATION_MULTIPLIER):
        self.tick_s = tick_s
        self._commands = Commands(self.dofs, config.dofs, self.kind)
        self.model = load_model("husky", config.model_version)
        self.data = mujoco.MjData(self.model)
        self._n_inner, self._steps_inner = substeps(self.model, tick_s)
        m = self.model
        wheel = m.geom("front_left_wheel")
        self._radius = float(wheel.size[0])
        track = 2.0 * abs(float(m.body("front_left_wheel").pos[1]))
        self._half_sep = 0.5 * separation_multiplier * track
        self._chassis = m.body("chassis").id
        self._nominal_friction = m.geom_friction.copy()
        self._nominal_forcerange = m.actuator_forcerange.copy()
        self._nominal_mass = float(m.body_mass[self._chassis])
        self._nominal_inertia = m.body_inertia[self._chassis].copy()
        self._mass_changed = False
        self._v = 0.0  # rate-limited command state (what diff_drive_controller last sent)
        self._w = 0.0
        self._guard = StateGuard(self.data)

    @property
    def separation_m(self) -> float:
        """Effective wheel separation S used in the wheel-speed mapping."""
        return 2.0 * self._half_sep

    @property
    def command_state(self) -> tuple[float, float]:
        """The saturated, rate-limited (v, ω) the wheels are driven with right now."""
        return self._v, self._w

    def reset(self) -> Reading:
        m, d = self.model, self.data
        m.geom_friction[:] = self._nominal_friction
        m.actuator_forcerange[:] = self._nominal_forcerange
        if self._mass_changed:
            self.set_payload(0.0)
        mujoco.mj_resetData(m, d)
        mujoco.mj_forward(m, d)
        self._guard.rearm()
        self._v = self._w = 0.0
        mujoco.mj_step(m, d, nstep=round(SETTLE_S / m.opt.timestep))
        return self._reading()

    def apply(self, *u: float) -> Reading:
        m, d = self.model, self.data
        u1, u2 = self._commands.split(u)
        v_cmd = _clip(u1, -V_MAX_MPS, V_MAX_MPS)
        w_cmd = _clip(u2, -W_MAX_RADPS, W_MAX_RADPS)
        dv, dw = A_MAX_MPS2 * INNER_RATE_S, ALPHA_MAX_RADPS2 * INNER_RATE_S
        for k in range(self._n_inner):
            settled = self._v == v_cmd and self._w == w_cmd
            self._v = _toward(self._v, v_cmd, dv)
            self._w = _toward(self._w, w_cmd, dw)
            self._write_wheels()
            # A reached command stays constant: finish the tick in one call.
            n = (self._n_inner - k) * self._steps_inner if settled else self._steps_inner
            mujoco.mj_step(m, d, nstep=n)
            if settled:
                break
        return self._reading()

    def _write_wheels(self) -> None:
        left = (self._v - self._w * self._half_sep) / self._radius
        right = (self._v + self._w * self._half_sep) / self._radius
        self.data.ctrl[:] = (left, right, left, right)

    def _reading(self) -> Reading:
        self._guard.check(self.kind)
        s = self.data.sensordata
        q = self.data.qpos[:7].tolist()
        r = Reading(float(s[0]), float(s[5]), q[0], q[1], q[2], yaw_of(*q[3:7]),
                    *roll_pitch_of(*q[3:7]))
        return check_reading(r, self.kind)

    def set_friction(self, factor: float) -> None:
        self.model.geom_friction[:, 0] = self._nominal_friction[:, 0] * factor

    def set_torque_derate(self, factor: float) -> None:
        self.model.actuator_forcerange[:] = self._nominal_forcerange * factor

    def set_payload(self, fraction: float) -> None:
        m = self.model
        m.body_mass[self._chassis] = self._nominal_mass * (1.0 + fraction)
        m.body_inertia[self._chassis] = self._nominal_inertia * (1.0 + fraction)
        refresh_constants(m)
        self._mass_changed = fraction != 0.0
