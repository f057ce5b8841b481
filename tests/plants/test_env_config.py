"""The envs' default scenarios and keyword options, without gymnasium."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from dqpid.errors import ConfigError
from dqpid.plants.env_config import default_scenario, env_scenario
from dqpid.schemas.scenario import load_scenario

ROOT = Path(__file__).resolve().parents[2]


@pytest.mark.parametrize("plant", ["husky", "quadrotor"])
def test_defaults_are_the_scenario_files(plant: str) -> None:
    """The code's defaults and scenarios/<plant>.toml are the same scenario."""
    assert default_scenario(plant) == load_scenario(ROOT / "scenarios" / f"{plant}.toml")  # type: ignore[arg-type]


def test_options_apply_to_the_scenario_given() -> None:
    base = load_scenario(ROOT / "scenarios/quadrotor-schedule.toml")
    assert env_scenario(None, base) == base
    quiet = env_scenario("quadrotor", base, noise=False, setpoint=(0.0, 0.1))
    assert (quiet.plant.noise_v_mps, quiet.plant.noise_w_radps) == (0.0, 0.0)
    assert quiet.setpoint.segments()[0].v_x == 0.0 and not quiet.setpoint.schedule
    assert quiet.plant.changes == base.plant.changes and quiet.steps == base.steps
    assert env_scenario(None).plant.kind == "husky"
    with pytest.raises(ConfigError, match="plant"):
        default_scenario("boat")  # type: ignore[arg-type]
    with pytest.raises(ConfigError, match=r"setpoint\[0\]"):
        env_scenario("husky", setpoint=[(1.0, 2.0, 3.0, 4.0)])


def test_the_env_works_without_gymnasium() -> None:
    """gymnasium is the envs' dependency, not the library's: the env falls back to BoxSpace."""
    code = ("import sys; sys.modules['gymnasium'] = None\n"
            "from dqpid.plants.env import BoxSpace, DqpidEnv\n"
            "env = DqpidEnv(plant='quadrotor', normalized_actions=True, max_steps=1)\n"
            "assert isinstance(env.action_space, BoxSpace)\n"
            "env.reset(seed=1); print(env.step([0, 0, 0, 0])[3])\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         timeout=60, cwd=ROOT)
    assert out.returncode == 0, out.stderr
    assert out.stdout.strip() == "True"
