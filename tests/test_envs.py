"""The registered Gymnasium ids: made by id, by module-qualified id, with options, seeded."""

from __future__ import annotations

import importlib
import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium
import numpy as np
import pytest

import dqpid.envs
from dqpid.errors import ConfigError, PlantError
from dqpid.plants.env import MEASUREMENT_RANGE, DqpidEnv

ROOT = Path(__file__).resolve().parent.parent


@pytest.mark.parametrize(("env_id", "plant"), sorted(dqpid.envs.ENV_IDS.items()))
def test_make_by_id_builds_the_default_env(env_id: str, plant: str) -> None:
    env = gymnasium.make(env_id)
    inner = env.unwrapped
    assert isinstance(inner, DqpidEnv) and inner.spec is not None and inner.spec.id == env_id
    assert inner.scenario.plant.kind == plant and inner.max_steps == 400
    assert env.action_space.dtype == np.float64 and env.observation_space.dtype == np.float64
    assert np.all(env.action_space.low == -1.0) and np.all(env.action_space.high == 1.0)
    v, w = MEASUREMENT_RANGE[plant]
    assert env.observation_space.high.tolist() == [v, w, v, w]
    obs, _ = env.reset(seed=0)
    assert obs in env.observation_space
    obs, reward, terminated, truncated, info = env.step(np.zeros(4))
    assert obs in env.observation_space and np.isfinite(reward)
    assert (terminated, truncated) == (False, False) and info["t_s"] == pytest.approx(1.0)
    env.close()


def test_module_qualified_id_imports_the_registrations() -> None:
    """`gymnasium.make("dqpid.envs:dqpid/Husky-v1")` in a process that never imported dqpid."""
    code = ("import sys, gymnasium\n"
            "assert 'dqpid.envs' not in sys.modules\n"
            "env = gymnasium.make('dqpid.envs:dqpid/Husky-v1')\n"
            "print(env.unwrapped.spec.id, env.unwrapped.scenario.plant.kind)\n")
    out = subprocess.run([sys.executable, "-W", "error", "-c", code], capture_output=True,
                         text=True, timeout=60, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["dqpid/Husky-v1", "husky"]


def test_importing_twice_does_not_register_again() -> None:
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        importlib.reload(dqpid.envs)
        dqpid.envs.register_envs()
    assert [str(w.message) for w in caught] == []
    assert all(gymnasium.spec(env_id).entry_point == dqpid.envs.ENTRY_POINT
               for env_id in dqpid.envs.ENV_IDS)


def test_normalized_actions_map_onto_the_gain_range() -> None:
    env = gymnasium.make("dqpid/Husky-v1", noise=False).unwrapped
    gain_max = env.scenario.agent.gain_max
    env.reset(seed=0)
    env.step([-1.0, 1.0, 0.0, 0.5])
    assert env.last_result is not None
    assert env.last_result.gains[0].tolist() == pytest.approx(
        [0.0, gain_max, gain_max / 2, 0.75 * gain_max])
    with pytest.raises(PlantError, match=r"in \[-1, 1\]"):
        env.step([1.5, 0.0, 0.0, 0.0])
    raw = gymnasium.make("dqpid/Husky-v1", normalized_actions=False).unwrapped
    assert np.all(raw.action_space.low == 0.0) and np.all(raw.action_space.high == gain_max)


def test_setpoint_noise_and_max_steps_options() -> None:
    env = gymnasium.make("dqpid/Quadrotor-v1", setpoint=(0.1, -0.05), noise=False, max_steps=2)
    obs, info = env.reset(seed=3)
    assert obs[2:].tolist() == [0.1, -0.05] and info["ref"].tolist() == [0.1, -0.05]
    plant = env.unwrapped.scenario.plant
    assert (plant.noise_v_mps, plant.noise_w_radps) == (0.0, 0.0)
    flags = [env.step(np.zeros(4))[2:4] for _ in range(2)]
    assert flags == [(False, False), (False, True)]  # truncated, never terminated

    schedule = [(0.0, 0.2, 0.0), {"t_s": 2.0, "v_x": -0.1, "w_z": 0.3}]
    sched = gymnasium.make("dqpid/Husky-v1", setpoint=schedule, noise=(0.01, 0.02))
    refs = [sched.reset(seed=0)[0][2:].tolist()]
    refs += [sched.step(np.zeros(4))[0][2:].tolist() for _ in range(2)]
    assert refs == [[0.2, 0.0], [0.2, 0.0], [-0.1, 0.3]]  # obs carries the next step's ref
    noise = sched.unwrapped.scenario.plant
    assert (noise.noise_v_mps, noise.noise_w_radps) == (0.01, 0.02)


def test_scenario_file_option_and_bad_options(tmp_path: Path) -> None:
    env = gymnasium.make("dqpid/Husky-v1", scenario=str(ROOT / "scenarios/husky-schedule.toml"))
    assert env.unwrapped.scenario.name == "husky-schedule"
    assert env.unwrapped.scenario.plant.changes  # the file's friction drop is kept
    with pytest.raises(ConfigError, match=r"plant.kind.*'husky'.*'quadrotor'"):
        gymnasium.make("dqpid/Husky-v1", scenario=ROOT / "scenarios/quadrotor.toml")
    with pytest.raises(ConfigError, match="not found"):
        gymnasium.make("dqpid/Husky-v1", scenario=tmp_path / "missing.toml")
    with pytest.raises(ConfigError, match="noise"):
        gymnasium.make("dqpid/Husky-v1", noise=(0.1,))
    with pytest.raises(ConfigError, match=r"schedule\[1\].t_s: must increase"):
        gymnasium.make("dqpid/Husky-v1", setpoint=[(0.0, 0.1, 0.0), (0.0, 0.2, 0.0)])
    with pytest.raises(PlantError, match="measurement range"):
        gymnasium.make("dqpid/Husky-v1", setpoint=(3.0, 0.0))
    with pytest.raises(PlantError, match="max_steps"):
        gymnasium.make("dqpid/Husky-v1", max_steps=0)


@pytest.mark.parametrize("env_id", sorted(dqpid.envs.ENV_IDS))
def test_same_seed_same_episode(env_id: str) -> None:
    """Measurement noise on: equal seeds give equal episodes, another seed another one."""
    def episode(seed: int) -> np.ndarray:
        env = gymnasium.make(env_id)
        env.action_space.seed(seed)
        obs = [env.reset(seed=seed)[0]]
        obs += [env.step(env.action_space.sample())[0] for _ in range(3)]
        return np.array(obs)

    first = episode(7)
    assert np.array_equal(first, episode(7))
    assert not np.array_equal(first, episode(8))
