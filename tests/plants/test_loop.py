"""ControlLoop contract: tick order, observations, set-point schedule, seeding, bad input."""

from __future__ import annotations

import subprocess
import sys
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dqpid.errors import PlantError
from dqpid.plants.loop import ControlLoop
from tests.plants.plant_helpers import MakeScenario, build_scenario


def test_first_tick_is_a_proportional_kick(make_scenario: MakeScenario) -> None:
    loop = ControlLoop(make_scenario("husky", 0.4, -0.2), 0)
    obs = loop.reset()
    assert obs.y.tolist() == [0.0, 0.0] and obs.ref.tolist() == [0.4, -0.2]
    result = loop.step([1.5, 0.0, 0.5, 0.0])
    assert result.u[0].tolist() == pytest.approx([1.5 * 0.4, 0.5 * -0.2])
    assert result.e_start.tolist() == [0.4, -0.2]


def test_tick_order_replayed_by_hand(make_scenario: MakeScenario) -> None:
    """measure → e = ref − filtered → PID → apply → filter the raw end-of-tick measurement."""
    scenario = make_scenario("husky", 0.3, 0.4, noise=True)
    loop = ControlLoop(scenario, 3)
    loop.reset()
    kp, ki, T, a = 0.7, 1.3, 0.1, scenario.timing.filter_alpha
    results = [loop.step([kp, ki, kp, ki]) for _ in range(2)]
    y_raw = np.concatenate([r.y_raw for r in results])
    u_rec = np.concatenate([r.u for r in results])
    y_f, u, e_prev = np.zeros(2), np.zeros(2), np.zeros(2)
    ref = np.array([0.3, 0.4])
    for k in range(len(y_raw)):
        e = ref - y_f
        u = np.clip(u + (kp + ki * T) * e - kp * e_prev, -0.8, 0.8)
        assert u_rec[k] == pytest.approx(u, abs=1e-12)
        y_f = (1 - a) * y_f + a * y_raw[k]
        e_prev = e
    assert results[-1].y_filt[-1] == pytest.approx(y_f, abs=1e-12)


def test_observation_fields(make_scenario: MakeScenario) -> None:
    scenario = make_scenario("husky", raw={"setpoint": {"schedule": [
        {"t_s": 0.0, "v_x": 0.2, "w_z": 0.0}, {"t_s": 2.0, "v_x": -0.3, "w_z": 0.5}]}})
    loop = ControlLoop(scenario, 0)
    loop.reset()
    first = loop.step([1, 1, 1, 1])
    obs = first.observation()
    assert obs.ref_step.tolist() == [0.2, 0.0] and obs.ref.tolist() == [0.2, 0.0]
    second = loop.step()
    obs2 = second.observation()
    assert obs2.ref.tolist() == [-0.3, 0.5]  # the next step is in the new segment
    assert obs2.y.tolist() == second.y_filt[-1].tolist()
    assert obs2.e_start.tolist() == (second.ref[0] - first.y_filt[-1]).tolist()
    assert obs2.e_ticks.shape == (10, 2)
    assert obs2.e_ticks.tolist() == (second.ref - second.y_filt).tolist()
    third = loop.step()
    assert third.ref[0].tolist() == [-0.3, 0.5]
    assert third.t_s.tolist() == pytest.approx([2.1 + 0.1 * k for k in range(10)])
    assert third.gains[0].tolist() == [1, 1, 1, 1]  # step() without gains holds the last ones


def test_same_seed_same_trajectory_bit_for_bit(make_scenario: MakeScenario) -> None:
    scenario = make_scenario("husky", 0.3, -0.2, noise=True)
    runs = []
    for _ in range(2):
        loop = ControlLoop(scenario, np.random.SeedSequence(42))
        loop.reset()
        runs.append([loop.step([1, 0.5, 1, 0.5]) for _ in range(3)])
    for a, b in zip(*runs, strict=True):
        for field in ("y_raw", "y_filt", "u", "pose"):
            assert np.array_equal(getattr(a, field), getattr(b, field))
    other = ControlLoop(scenario, 43)
    other.reset()
    assert not np.array_equal(other.step([1, 0.5, 1, 0.5]).y_raw, runs[0][0].y_raw)


def test_reset_with_seed_replays_and_without_continues(make_scenario: MakeScenario) -> None:
    loop = ControlLoop(make_scenario("husky", 0.3, 0.0, noise=True), 5)
    loop.reset()
    a = loop.step([1, 1, 1, 1]).y_raw
    loop.reset()
    b = loop.step([1, 1, 1, 1]).y_raw
    loop.reset(seed=5)
    c = loop.step([1, 1, 1, 1]).y_raw
    assert not np.array_equal(a, b)  # the noise stream went on
    assert np.array_equal(a, c)


def test_noise_has_the_configured_std(make_scenario: MakeScenario) -> None:
    scenario = make_scenario("husky", 0.0, 0.0, noise=True)
    loop = ControlLoop(scenario, 1)
    loop.reset()
    r = [loop.step([0, 0, 0, 0]) for _ in range(30)]
    noise = np.concatenate([x.y_raw - x.y_true for x in r])
    expected = [scenario.plant.noise_v_mps, scenario.plant.noise_w_radps]
    assert noise.std(axis=0) == pytest.approx(expected, rel=0.15)


@pytest.mark.parametrize(
    ("gains", "fragment"),
    [
        ([1, 1, float("nan"), 1], "finite"),
        ([1, float("inf"), 1, 1], "finite"),
        ([1, -0.1, 1, 1], ">= 0"),
        ([1, 1, 1], "expected 4 gains"),
        ([[1, 1], [1, 1]], "expected 4 gains"),
        (["a", 1, 1, 1], "numbers"),
    ],
)
def test_bad_gains_are_rejected(make_scenario: MakeScenario, gains: Any,
                                fragment: str) -> None:
    loop = ControlLoop(make_scenario(), 0)
    loop.reset()
    with pytest.raises(PlantError, match=fragment):
        loop.step(gains)


GAIN = st.one_of(st.floats(min_value=-1e300, max_value=1e300),
                 st.sampled_from([float("nan"), float("inf"), -float("inf")]))


@settings(max_examples=50, deadline=None)
@given(st.lists(GAIN, min_size=4, max_size=4))
def test_gain_check_accepts_exactly_finite_non_negative(gains: list[float]) -> None:
    loop = ControlLoop(build_scenario(), 0)
    valid = all(np.isfinite(g) and g >= 0 for g in gains)
    try:
        loop.check_gains(gains)
        assert valid
    except PlantError:
        assert not valid


def test_pid_gain_form_takes_six_gains(make_scenario: MakeScenario) -> None:
    loop = ControlLoop(make_scenario(raw={"agent": {"gain_form": "pid"}}), 0)
    loop.reset()
    assert loop.step([1, 1, 0.1, 1, 1, 0.1]).gains.shape == (10, 6)
    with pytest.raises(PlantError, match="expected 6 gains"):
        loop.step([1, 1, 1, 1])


def test_step_before_reset_and_bad_seed(make_scenario: MakeScenario) -> None:
    with pytest.raises(PlantError, match="reset"):
        ControlLoop(make_scenario(), 0).step([1, 1, 1, 1])
    with pytest.raises(PlantError, match="seed"):
        ControlLoop(make_scenario(), -1)


@pytest.mark.parametrize("kind", ["husky", "quadrotor"])
def test_non_finite_state_is_detected(make_scenario: MakeScenario, kind: str) -> None:
    loop = ControlLoop(make_scenario(kind), 0)
    loop.reset()
    loop.step([1, 1, 1, 1])
    loop.plant.sim.data.qvel[0] = np.nan  # MuJoCo would silently reset the state here
    with pytest.raises(PlantError, match="unstable"):
        loop.step()
    with pytest.raises(PlantError, match="reset"):
        loop.step()  # never continue from a broken state
    loop.reset()
    assert np.all(np.isfinite(loop.step().y_filt))


def test_overflowing_gains_never_reach_the_plant(make_scenario: MakeScenario) -> None:
    """Finite gains can still overflow: kd/T = inf would make inf·0 = NaN in the first tick."""
    loop = ControlLoop(make_scenario(raw={"agent": {"gain_form": "pid"}}), 0)
    loop.reset()
    with pytest.raises(PlantError, match="overflow"):
        loop.step([1, 1, 1e308, 1, 1, 0])
    assert loop.plant.sim.data.time == pytest.approx(0.5)  # nothing was simulated past settling


def test_simulation_modules_do_not_import_zenoh() -> None:
    code = ("import sys; import dqpid.plants.loop, dqpid.plants.env, "
            "dqpid.plants.tuning; print('zenoh' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False"
