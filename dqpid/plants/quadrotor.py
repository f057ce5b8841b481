"""Hector-like quadrotor as a `Simulator`: forward acceleration, (climb,) yaw torque in.

Control split (plants.md §3.2): the learned PID replaces Hector's velocity and yaw-rate loops,
so u1 is a forward acceleration command [m/s²] in the heading frame, turned into a pitch set
point asin(u1/g) (argument clipped to ±0.707), and u2 is a yaw torque [N·m] clipped to ±1.
Fixed inner loops run at 100 Hz: attitude PD τ = I·(100·e − 20·ω) on roll and pitch, a v_z PI
(p 5, i 1) under an altitude P loop holding `hover_z_m`, a lateral-velocity PI (Hector's xy
p 2, i 1) through roll, a "+" mixer clipped to [0, 7.5] N per rotor, and Hector's quadratic
drag applied through `xfrc_applied` (world frame, held for the 100 Hz period).

The mixer gives thrust and roll/pitch torque priority and grants yaw only the rotor headroom
left (0.01 N·m per N of differential thrust): at hover that caps the yaw torque at about
0.145 N·m, far below the ±1 N·m clip, so large u2 saturates in the mixer.
Measurements are taken from the state at the tick's end: heading-frame forward speed
[cos ψ, sin ψ]·v_xy, the world-frame climb rate v_z and the body yaw rate.

A scenario that tunes v_z (`plant.dofs = ["v_x", "v_z", "w_z"]`) hands the climb rate to the
learned PID: after take-off and hover (still under the altitude hold), its command is a
vertical acceleration [m/s²] about hover, clipped to ±CLIMB_ACCEL_MAX_MPS2, so the collective
thrust is m·(g + u)·tilt and the altitude loop and v_z PI above are off. Otherwise they hold
`hover_z_m` as before and v_z is only measured.
"""

from __future__ import annotations

import math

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

ATT_KP, ATT_KD = 100.0, 20.0  # attitude PD, in units of the inertia (ω_n 10 rad/s, ζ 1)
VZ_KP, VZ_KI = 5.0, 1.0  # Hector z velocity loop
Z_KP, VZ_MAX_MPS = 2.0, 1.0  # altitude P loop on top of it (ours: Hector has none)
LAT_KP, LAT_KI = 2.0, 1.0  # Hector xy velocity loop, used to hold v_lateral = 0
I_CLAMP = 5.0  # lateral integrator clamp (Hector's i_clamp), m/s
VZ_I_CLAMP = 10.0  # vertical integrator clamp: room to hold altitude with up to 2× the weight
TILT_ARG_MAX = 0.707  # asin argument limit: at most 45° of roll or pitch
LOAD_FACTOR_MAX = 1.5
YAW_TORQUE_MAX_NM = 1.0
CLIMB_ACCEL_MAX_MPS2 = 5.0  # a tuned v_z: vertical acceleration command limit, about g / 2
# Hector quadratic drag: force −C·‖v‖·v (body frame), torque −C·‖ω‖·ω
C_WXY, C_WZ, C_MXY, C_MZ = 0.12, 0.1, 0.07416, 0.05064


def _clip(x: float, lo: float, hi: float) -> float:
    return lo if x < lo else hi if x > hi else x


class QuadrotorSim:
    """Free-flying body with 4 thrust sites and the fixed inner loops described above."""

    kind = "quadrotor"
    dofs = PLANT_DOFS["quadrotor"]  # forward acceleration, climb acceleration, yaw torque

    def __init__(self, config: PlantConfig, tick_s: float = 0.1):
        self.tick_s = tick_s
        self._commands = Commands(self.dofs, config.dofs, self.kind)
        self._climb = "v_z" in config.dofs  # the learned PID commands climb, not the hold
        self.model = load_model("quadrotor", config.model_version)
        self.data = mujoco.MjData(self.model)
        self._n_inner, self._steps_inner = substeps(self.model, tick_s)
        m = self.model
        self._body = m.body("base").id
        self._g = -float(m.opt.gravity[2])
        self._mass = float(m.body_mass[self._body])  # what the controller believes
        self._ixx, self._iyy = (float(v) for v in m.body_inertia[self._body][:2])
        self._arm = abs(float(m.site("thrust1").pos[0]))
        self._k_yaw = abs(float(m.actuator_gear[0, 5]))
        self._f_max = float(m.actuator_ctrlrange[0, 1])
        self._hover_s, self._z_ref = config.hover_s, config.hover_z_m
        self._nominal_gear = m.actuator_gear.copy()
        self._nominal_inertia = m.body_inertia[self._body].copy()
        self._drag = 1.0
        self._mass_changed = False
        self._i_z = self._i_lat = 0.0
        self._guard = StateGuard(self.data)

    def reset(self) -> Reading:
        """Nominal plant on the ground, then take-off and hover for `hover_s`."""
        m, d = self.model, self.data
        m.actuator_gear[:] = self._nominal_gear
        self._drag = 1.0
        if self._mass_changed:
            self.set_payload(0.0)
        mujoco.mj_resetData(m, d)
        d.xfrc_applied[:] = 0.0  # it persists across steps; never carry drag over a reset
        mujoco.mj_forward(m, d)
        self._guard.rearm()
        self._i_z = self._i_lat = 0.0
        for _ in range(round(self._hover_s / INNER_RATE_S)):
            self._inner_period(0.0, 0.0)
        return self._reading()

    def apply(self, *u: float) -> Reading:
        u1, u_climb, u2 = self._commands.split(u)
        pitch_des = math.asin(_clip(u1 / self._g, -TILT_ARG_MAX, TILT_ARG_MAX))
        tau_z = _clip(u2, -YAW_TORQUE_MAX_NM, YAW_TORQUE_MAX_NM)
        a_climb = (_clip(u_climb, -CLIMB_ACCEL_MAX_MPS2, CLIMB_ACCEL_MAX_MPS2) if self._climb
                   else None)
        for _ in range(self._n_inner):
            self._inner_period(pitch_des, tau_z, a_climb)
        return self._reading()

    def _inner_period(self, pitch_des: float, tau_z: float, a_climb: float | None = None
                      ) -> None:
        """One 100 Hz period: attitude, altitude (or the commanded climb `a_climb`, m/s²) and
        lateral loops, mixer, drag, physics."""
        d = self.data
        _, _, z, qw, qx, qy, qz = d.qpos.tolist()
        vx, vy, vz, p, q, r = d.qvel.tolist()
        rot = _rotation(qw, qx, qy, qz)
        roll = math.atan2(rot[7], rot[8])
        pitch = math.asin(_clip(-rot[6], -1.0, 1.0))
        yaw = math.atan2(rot[3], rot[0])
        dt = INNER_RATE_S
        e_lat = -(-math.sin(yaw) * vx + math.cos(yaw) * vy)
        self._i_lat = _clip(self._i_lat + e_lat * dt, -I_CLAMP, I_CLAMP)
        a_lat = LAT_KP * e_lat + LAT_KI * self._i_lat
        roll_des = -math.asin(_clip(a_lat / self._g, -TILT_ARG_MAX, TILT_ARG_MAX))
        if a_climb is None:
            e_z = _clip(Z_KP * (self._z_ref - z), -VZ_MAX_MPS, VZ_MAX_MPS) - vz
            self._i_z = _clip(self._i_z + e_z * dt, -VZ_I_CLAMP, VZ_I_CLAMP)
            a_z = VZ_KP * e_z + VZ_KI * self._i_z
        else:
            a_z = a_climb
        tilt = 1.0 / rot[8] if rot[8] > 1.0 / LOAD_FACTOR_MAX else LOAD_FACTOR_MAX
        thrust = _clip(self._mass * (self._g + a_z) * tilt, 0.0, 4.0 * self._f_max)
        tau_x = self._ixx * (ATT_KP * (roll_des - roll) - ATT_KD * p)
        tau_y = self._iyy * (ATT_KP * (pitch_des - pitch) - ATT_KD * q)
        d.ctrl[:] = self._mix(thrust, tau_x, tau_y, tau_z)
        d.xfrc_applied[self._body] = self._drag_wrench(rot, vx, vy, vz, p, q, r)
        mujoco.mj_step(self.model, d, nstep=self._steps_inner)

    def _mix(self, thrust: float, tau_x: float, tau_y: float, tau_z: float) -> tuple[float, ...]:
        """Rotor forces (1 +x, 2 +y, 3 −x, 4 −y); yaw gets only the headroom that is left."""
        base, f_max = 0.25 * thrust, self._f_max
        fx, fy = tau_x / (2.0 * self._arm), tau_y / (2.0 * self._arm)
        f1, f2, f3, f4 = base - fy, base + fx, base + fy, base - fx
        lo = max(-min(f1, f3), max(f2, f4) - f_max)  # yaw share d adds to 1, 3 and leaves 2, 4
        hi = min(f_max - max(f1, f3), min(f2, f4))
        share = _clip(tau_z / (4.0 * self._k_yaw), lo, hi) if lo <= hi else 0.0
        return (_clip(f1 + share, 0.0, f_max), _clip(f2 - share, 0.0, f_max),
                _clip(f3 + share, 0.0, f_max), _clip(f4 - share, 0.0, f_max))

    def _drag_wrench(self, rot: tuple[float, ...], vx: float, vy: float, vz: float,
                     p: float, q: float, r: float) -> tuple[float, ...]:
        """Hector drag in the body frame, rotated to the world frame for xfrc_applied."""
        bx = rot[0] * vx + rot[3] * vy + rot[6] * vz
        by = rot[1] * vx + rot[4] * vy + rot[7] * vz
        bz = rot[2] * vx + rot[5] * vy + rot[8] * vz
        speed = math.sqrt(vx * vx + vy * vy + vz * vz) * self._drag
        spin = math.sqrt(p * p + q * q + r * r) * self._drag
        fb = (-C_WXY * speed * bx, -C_WXY * speed * by, -C_WZ * speed * bz)
        tb = (-C_MXY * spin * p, -C_MXY * spin * q, -C_MZ * spin * r)
        return (*_to_world(rot, fb), *_to_world(rot, tb))

    def _reading(self) -> Reading:
        self._guard.check(self.kind)
        x, y, z, qw, qx, qy, qz = self.data.qpos.tolist()
        vx, vy, vz, _, _, r = self.data.qvel.tolist()
        yaw = yaw_of(qw, qx, qy, qz)
        forward = math.cos(yaw) * vx + math.sin(yaw) * vy
        return check_reading(Reading(forward, r, x, y, z, yaw, *roll_pitch_of(qw, qx, qy, qz),
                                     v_z=vz), self.kind)

    def set_friction(self, factor: float) -> None:
        self._drag = factor  # no ground contact in flight: "friction" is the air's drag

    def set_torque_derate(self, factor: float) -> None:
        self.model.actuator_gear[:] = self._nominal_gear * factor  # less thrust per command

    def set_payload(self, fraction: float) -> None:
        m = self.model
        m.body_mass[self._body] = self._mass * (1.0 + fraction)
        m.body_inertia[self._body] = self._nominal_inertia * (1.0 + fraction)
        refresh_constants(m)
        self._mass_changed = fraction != 0.0


def _rotation(qw: float, qx: float, qy: float, qz: float) -> tuple[float, ...]:
    """Row-major 3×3 rotation matrix (body to world) of a unit quaternion."""
    xx, yy, zz = qx * qx, qy * qy, qz * qz
    xy, xz, yz, wx, wy, wz = qx * qy, qx * qz, qy * qz, qw * qx, qw * qy, qw * qz
    return (1 - 2 * (yy + zz), 2 * (xy - wz), 2 * (xz + wy),
            2 * (xy + wz), 1 - 2 * (xx + zz), 2 * (yz - wx),
            2 * (xz - wy), 2 * (yz + wx), 1 - 2 * (xx + yy))


def _to_world(rot: tuple[float, ...], v: tuple[float, float, float]) -> tuple[float, float, float]:
    return (rot[0] * v[0] + rot[1] * v[1] + rot[2] * v[2],
            rot[3] * v[0] + rot[4] * v[1] + rot[5] * v[2],
            rot[6] * v[0] + rot[7] * v[1] + rot[8] * v[2])
