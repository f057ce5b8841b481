"""The Gymnasium-compatible environment: spaces, API, reward, truncation, seeding, the checker."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

from dqpid.errors import PlantError
from dqpid.plants.env import BoxSpace, DqpidEnv
from tests.plants.plant_helpers import MakeScenario


def test_spaces_and_dt(make_scenario: MakeScenario) -> None:
    env = DqpidEnv(make_scenario(raw={"agent": {"gain_max": 20.0}}))
    assert env.action_space.shape == (4,)
    assert np.all(env.action_space.low == 0.0) and np.all(env.action_space.high == 20.0)
    assert env.observation_space.shape == (4,)
    assert env.dt == pytest.approx(1.0)
    raw = {"agent": {"gain_form": "pid"}, "timing": {"ticks_per_step": 5}}
    pid = DqpidEnv(make_scenario(raw=raw))
    assert pid.action_space.shape == (6,) and pid.dt == pytest.approx(0.5)


def test_reset_step_reward_and_truncation(make_scenario: MakeScenario) -> None:
    env = DqpidEnv(make_scenario("husky", 0.3, -0.2, raw={"steps": 3}))
    obs, info = env.reset(seed=1)
    assert obs.tolist() == [0.0, 0.0, 0.3, -0.2] and info["t_s"] == 0.0
    flags = []
    for _ in range(3):
        obs, reward, terminated, truncated, info = env.step(np.ones(4))
        ticks = info["ticks"]
        e = ticks["ref"] - ticks["y_filt"]
        assert reward == pytest.approx(-np.mean(np.abs(e)))
        assert obs.tolist() == [*ticks["y_filt"][-1], 0.3, -0.2]
        assert not terminated
        flags.append(truncated)
    assert flags == [False, False, True]
    assert info["t_s"] == pytest.approx(3.0)
    assert env.last_result is not None and env.last_result.step == 2


def test_seeded_resets_reproduce(make_scenario: MakeScenario) -> None:
    env = DqpidEnv(make_scenario(noise=True))
    runs = []
    for _ in range(2):
        env.reset(seed=9)
        runs.append([env.step([1, 2, 1, 2])[0] for _ in range(3)])
    assert np.array_equal(np.array(runs[0]), np.array(runs[1]))


def test_bad_actions_and_order(make_scenario: MakeScenario) -> None:
    env = DqpidEnv(make_scenario())
    with pytest.raises(PlantError, match="reset"):
        env.step(np.ones(4))
    env.reset()
    with pytest.raises(PlantError, match=">= 0"):
        env.step([-1, 1, 1, 1])
    with pytest.raises(PlantError, match="render_mode"):
        DqpidEnv(make_scenario(), render_mode="human")
    assert env.render() is None  # no render mode asked for


def test_fallback_box_space() -> None:
    box = BoxSpace(0.0, [1.0, 2.0], (2,), seed=3)
    draws = np.array([box.sample() for _ in range(200)])
    assert np.all(draws >= 0) and np.all(draws <= [1.0, 2.0])
    assert draws[:, 1].max() > 1.0
    assert box.contains([0.5, 1.5]) and [0.5, 1.5] in box
    assert not box.contains([0.5, 2.5]) and not box.contains([0.5])
    box.seed(3)
    first = box.sample()
    box.seed(3)
    assert np.array_equal(first, box.sample())


def test_gymnasium_checker_accepts_the_env_when_installed(make_scenario: MakeScenario) -> None:
    """With gymnasium: both registered ids pass its whole checker (render and close checks
    included) without a single warning. Without it: the fallback spaces."""
    env = DqpidEnv(make_scenario(raw={"steps": 5}))
    try:
        import gymnasium
    except ImportError:
        assert isinstance(env.action_space, BoxSpace)
        assert isinstance(env.observation_space, BoxSpace)
        return
    from gymnasium.utils.env_checker import check_env

    import dqpid.envs

    assert isinstance(env, gymnasium.Env)
    assert isinstance(env.action_space, gymnasium.spaces.Box)
    for env_id in dqpid.envs.ENV_IDS:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            made = gymnasium.make(env_id, max_steps=5)
            assert made.unwrapped.spec is not None and made.unwrapped.spec.id == env_id
            check_env(made.unwrapped)
            made.close()
        assert [str(w.message) for w in caught] == [], env_id


def test_no_render_modes(make_scenario: MakeScenario) -> None:
    """The env does not render: it declares no render mode and refuses any."""
    assert DqpidEnv.metadata["render_modes"] == []
    with pytest.raises(PlantError, match="render_mode must be None"):
        DqpidEnv(make_scenario(), render_mode="rgb_array")
