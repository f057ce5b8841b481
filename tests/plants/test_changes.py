"""Plant changes: they apply at their time, restore on reset, and measurably degrade fixed gains.

Effect sizes (filtered IAE ratio changed/nominal over 30 s from rest, gains (1, 1, 1, 1),
set point Husky (0.5, 0.5), quadrotor (0.3, 0.5)) are asserted loosely below; the measured
numbers are in the comments next to each threshold.
"""

from __future__ import annotations

import numpy as np
import pytest

from dqpid.plants.husky import HuskySim
from dqpid.plants.loop import ControlLoop
from dqpid.plants.quadrotor import QuadrotorSim
from dqpid.schemas.plant import PlantConfig
from tests.plants.plant_helpers import MakeScenario, build_scenario, iae, run_fixed

ONES = [1.0, 1.0, 1.0, 1.0]


@pytest.mark.parametrize(
    ("kind", "change", "value"),
    [("husky", "friction", 0.25), ("husky", "torque_derate", 0.15), ("husky", "payload", 1.0),
     ("quadrotor", "payload", 0.5), ("quadrotor", "delay", 2)],
)
def test_change_applies_exactly_at_its_time(make_scenario: MakeScenario, kind: str, change: str,
                                            value: float) -> None:
    base = run_fixed(make_scenario(kind), ONES, 4)
    changed_scenario = make_scenario(kind, changes=[{"t_s": 2.0, "kind": change, "value": value}])
    changed = run_fixed(changed_scenario, ONES, 4)
    assert np.array_equal(base.y_true[:20], changed.y_true[:20])  # ticks starting before 2.0 s
    assert not np.array_equal(base.y_true[20:], changed.y_true[20:])
    assert [c.kind for c in changed.changes] == [change]


def test_change_is_reported_in_its_step(make_scenario: MakeScenario) -> None:
    loop = ControlLoop(make_scenario(changes=[{"t_s": 1.5, "kind": "friction", "value": 0.5}]), 0)
    loop.reset()
    assert [len(loop.step(ONES).changes) for _ in range(3)] == [0, 1, 0]


def test_delay_shifts_the_applied_command_by_whole_ticks(make_scenario: MakeScenario) -> None:
    r = run_fixed(make_scenario(changes=[{"t_s": 2.0, "kind": "delay", "value": 3}]), ONES, 4)
    assert np.array_equal(r.u_applied[:20], r.u[:20])
    assert np.array_equal(r.u_applied[20:], r.u[17:-3])


def test_later_change_of_a_kind_replaces_the_earlier(make_scenario: MakeScenario) -> None:
    back = [{"t_s": 0.0, "kind": "delay", "value": 2}, {"t_s": 1.0, "kind": "delay", "value": 0}]
    r = run_fixed(make_scenario(changes=back), ONES, 2)
    assert np.array_equal(r.u_applied[10:], r.u[10:])


def test_husky_model_values_change_and_reset_restores_them() -> None:
    sim = HuskySim(PlantConfig())
    nominal = (sim.model.geom_friction.copy(), sim.model.actuator_forcerange.copy(),
               sim.model.body_mass.copy())
    sim.reset()
    sim.set_friction(0.5)
    sim.set_torque_derate(0.25)
    sim.set_payload(0.5)
    assert np.allclose(sim.model.geom_friction[:, 0], 0.5 * nominal[0][:, 0])
    assert np.allclose(sim.model.actuator_forcerange, 0.25 * nominal[1])
    chassis = sim.model.body("chassis").id
    assert sim.model.body_mass[chassis] == pytest.approx(1.5 * 46.034)
    sim.reset()
    for now, then in zip((sim.model.geom_friction, sim.model.actuator_forcerange,
                          sim.model.body_mass), nominal, strict=True):
        assert np.array_equal(now, then)


def test_quadrotor_model_values_change_and_reset_restores_them() -> None:
    sim = QuadrotorSim(PlantConfig())
    gear, mass = sim.model.actuator_gear.copy(), sim.model.body_mass.copy()
    sim.reset()
    sim.set_torque_derate(0.7)
    sim.set_payload(0.25)
    assert np.allclose(sim.model.actuator_gear, 0.7 * gear)
    assert sim.model.body_mass[1] == pytest.approx(1.25 * 1.477)
    sim.reset()
    assert np.array_equal(sim.model.actuator_gear, gear)
    assert np.array_equal(sim.model.body_mass, mass)


def _ratio(kind: str, v: float, w: float, change: str, value: float,
           gains: list[float] = ONES) -> np.ndarray:
    nominal = iae(run_fixed(build_scenario(kind, v, w), gains, 30))
    changes = [{"t_s": 0.0, "kind": change, "value": value}]
    return iae(run_fixed(build_scenario(kind, v, w, changes=changes), gains, 30)) / nominal


@pytest.mark.parametrize(
    ("change", "value", "min_ratio_w"),
    [("friction", 0.25, 1.5),  # measured 2.35 (slippery ground: yaw gain and chatter)
     ("torque_derate", 0.15, 5.0),  # 18.2: 9 N·m < the ~15 N·m a turn in place needs
     ("delay", 5, 1.1)],  # 1.27 (the 1 s filter dominates the loop at these gains)
)
def test_husky_changes_degrade_fixed_gains(change: str, value: float, min_ratio_w: float) -> None:
    assert _ratio("husky", 0.5, 0.5, change, value)[1] > min_ratio_w


def test_husky_delay_hurts_aggressive_gains_more() -> None:
    tuned = [2.8, 5.6, 4.0, 5.6]  # the grid-search optimum near this set point
    assert _ratio("husky", 0.5, 0.5, "delay", 3, tuned).min() > 1.5  # measured 2.08 / 5.0
    assert _ratio("husky", 0.5, 0.5, "delay", 3).max() < 1.1  # measured 1.02 / 1.05


def test_husky_payload_is_nearly_invisible() -> None:
    """Stiff wheel-speed servos with torque to spare: +100 % chassis mass barely shows."""
    assert _ratio("husky", 0.5, 0.5, "payload", 1.0) == pytest.approx([1.0, 1.0], abs=0.1)


@pytest.mark.parametrize(
    ("change", "value", "min_ratio_w"),
    [("friction", 0.25, 1.5),  # drag factor; measured 2.52
     ("torque_derate", 0.5, 5.0),  # 29: hover takes 97 % of the thrust, no yaw headroom left
     ("delay", 1, 5.0),  # 21: the yaw loop at kp 1 loses its margin
     ("payload", 1.0, 5.0)],  # 16.9: hover near the thrust limit
)
def test_quadrotor_changes_degrade_fixed_gains(change: str, value: float,
                                               min_ratio_w: float) -> None:
    assert _ratio("quadrotor", 0.3, 0.5, change, value)[1] > min_ratio_w
