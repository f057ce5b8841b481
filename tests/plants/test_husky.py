"""Husky open loop against the numbers measured in plants.md §4.1, and its command shaping."""

from __future__ import annotations

import numpy as np
import pytest

from dqpid.plants.husky import HuskySim
from dqpid.plants.simulator import Reading
from dqpid.schemas.plant import PlantConfig

TRACK_M = 0.5708


def hold(sim: HuskySim, u1: float, u2: float, ticks: int = 60) -> list[Reading]:
    sim.reset()
    return [sim.apply(u1, u2) for _ in range(ticks)]


def tail_mean(readings: list[Reading], n: int = 10) -> tuple[float, float]:
    return (float(np.mean([r.v_x for r in readings[-n:]])),
            float(np.mean([r.w_z for r in readings[-n:]])))


def test_straight_line_speed_gain() -> None:
    v, w = tail_mean(hold(HuskySim(PlantConfig()), 0.5, 0.0))
    assert v == pytest.approx(0.495, abs=0.005)
    assert w == pytest.approx(0.0, abs=0.005)


def test_turn_in_place_with_clearpath_multiplier() -> None:
    sim = HuskySim(PlantConfig())
    assert sim.separation_m == pytest.approx(1.875 * TRACK_M)
    v, w = tail_mean(hold(sim, 0.0, 1.0))
    assert w == pytest.approx(0.96, abs=0.02)
    assert v == pytest.approx(0.0, abs=0.02)


def test_yaw_deficit_without_multiplier() -> None:
    """Kinematic mapping with the true track: skid-steer yields only ~53 % of the yaw rate."""
    sim = HuskySim(PlantConfig(), separation_multiplier=1.0)
    _, w = tail_mean(hold(sim, 0.0, 1.0, ticks=80), n=40)
    assert w == pytest.approx(0.53, abs=0.02)
    assert w < 1 / (1 + (0.512 / TRACK_M) ** 2) + 0.01  # Coulomb theory bound 0.554


def test_commands_are_saturated() -> None:
    v, _ = tail_mean(hold(HuskySim(PlantConfig()), 5.0, 0.0))
    assert v == pytest.approx(0.99, abs=0.01)  # 1 m/s limit, as (1.0, 0) in plants.md
    sim = HuskySim(PlantConfig())
    hold(sim, -3.0, 9.0, ticks=5)
    assert sim.command_state == (-1.0, 2.0)


def test_rate_limit_acts_inside_the_tick() -> None:
    sim = HuskySim(PlantConfig())
    sim.reset()
    sim.apply(1.0, -2.0)
    v, w = sim.command_state  # 10 periods of 10 ms at 3 m/s² and 6 rad/s²
    assert v == pytest.approx(0.3) and w == pytest.approx(-0.6)
    half_sep = 0.5 * 1.875 * TRACK_M
    left, right = (v - w * half_sep) / 0.1651, (v + w * half_sep) / 0.1651
    assert sim.data.ctrl.tolist() == pytest.approx([left, right, left, right])
    for _ in range(3):
        sim.apply(1.0, -2.0)
    assert sim.command_state == (1.0, -2.0)


def test_reset_restores_rest_and_pose() -> None:
    sim = HuskySim(PlantConfig())
    hold(sim, 0.8, 0.8, ticks=30)
    r = sim.reset()
    assert abs(r.v_x) < 1e-3 and abs(r.w_z) < 1e-3
    assert (r.x, r.y, r.yaw) == pytest.approx((0.0, 0.0, 0.0), abs=1e-4)
    assert sim.command_state == (0.0, 0.0)
