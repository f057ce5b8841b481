"""Quadrotor: take-off and hover, and the open-loop responses of plants.md §4.2."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dqpid.plants.quadrotor import C_MZ, C_WXY, QuadrotorSim
from dqpid.schemas.plant import PlantConfig

MASS_KG = 1.477


def test_takes_off_and_holds_hover() -> None:
    sim = QuadrotorSim(PlantConfig(hover_s=3.0, hover_z_m=1.0))
    assert sim.data.qpos[2] < 0.1  # it starts on the ground
    start = sim.reset()
    assert start.z == pytest.approx(1.0, abs=0.02)
    assert abs(start.v_x) < 1e-3 and abs(start.w_z) < 1e-3
    zs = [sim.apply(0.0, 0.0).z for _ in range(50)]
    assert max(abs(z - 1.0) for z in zs) < 0.02


def test_hover_altitude_follows_config() -> None:
    start = QuadrotorSim(PlantConfig(hover_s=4.0, hover_z_m=2.0)).reset()
    assert start.z == pytest.approx(2.0, abs=0.03)


def test_forward_acceleration_command_open_loop() -> None:
    sim = QuadrotorSim(PlantConfig())
    sim.reset()
    readings = [sim.apply(1.0, 0.0) for _ in range(150)]
    assert readings[19].v_x == pytest.approx(1.65, abs=0.03)  # at 2 s
    terminal = math.sqrt(MASS_KG * 1.0 / C_WXY)  # drag balance, 3.51 m/s
    assert readings[-1].v_x == pytest.approx(terminal, abs=0.03)
    assert max(abs(r.z - 1.0) for r in readings) < 0.02
    assert max(abs(r.w_z) for r in readings) < 1e-3


def test_yaw_torque_command_open_loop() -> None:
    sim = QuadrotorSim(PlantConfig())
    sim.reset()
    readings = [sim.apply(0.0, 0.05) for _ in range(30)]
    assert readings[19].w_z == pytest.approx(0.99, abs=0.02)
    assert readings[-1].w_z == pytest.approx(math.sqrt(0.05 / C_MZ), abs=0.01)
    assert max(abs(r.z - 1.0) for r in readings) < 0.02


def test_large_yaw_torque_saturates_in_the_mixer_without_losing_altitude() -> None:
    sim = QuadrotorSim(PlantConfig())
    sim.reset()
    readings = [sim.apply(0.0, 1.0) for _ in range(40)]
    assert np.all(sim.data.ctrl >= 0.0) and np.all(sim.data.ctrl <= 7.5)
    assert max(abs(r.z - 1.0) for r in readings) < 0.05
    # yaw headroom at hover ~0.145 N·m, so the yaw rate ends near sqrt(0.145 / C_MZ) ≈ 1.7
    assert 1.5 < readings[-1].w_z < 1.8


def test_reset_clears_drag_and_restores_the_ground_start() -> None:
    sim = QuadrotorSim(PlantConfig())
    sim.reset()
    for _ in range(20):
        sim.apply(0.8, 0.1)
    assert np.any(sim.data.xfrc_applied != 0.0)
    first = sim.reset()
    again = QuadrotorSim(PlantConfig()).reset()
    assert first == again  # same state as a fresh simulator: nothing carried over


def test_the_reading_carries_the_attitude_the_inner_loops_hold() -> None:
    sim = QuadrotorSim(PlantConfig())
    level = sim.reset()
    assert abs(level.roll) < 1e-3 and abs(level.pitch) < 1e-3
    # A forward acceleration command of 1 m/s^2 is a pitch set point of asin(1/g), nose down.
    pitched = [sim.apply(1.0, 0.0) for _ in range(10)][-1]
    assert pitched.pitch == pytest.approx(math.asin(1.0 / 9.81), abs=0.01)
    assert abs(pitched.roll) < 0.01
