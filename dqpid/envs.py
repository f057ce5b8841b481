"""Gymnasium ids of the DQPID plants: `import dqpid.envs`, then `gymnasium.make(ENV_ID)`.

    import gymnasium
    import dqpid.envs  # noqa: F401  (registers the ids)
    env = gymnasium.make("dqpid/Husky-v1", setpoint=(0.5, 0.0), max_steps=200)
    # or, without the import: gymnasium.make("dqpid.envs:dqpid/Quadrotor-v1")

Each id is `dqpid.plants.env.DqpidEnv` with that plant's default scenario (the settings of
scenarios/husky.toml and scenarios/quadrotor.toml) and normalized actions in [-1, 1] (the form
Gymnasium's checker and most RL libraries expect; `normalized_actions=False` gives raw gains);
every keyword of `DqpidEnv` is an option of `gymnasium.make`. The version follows the model
file (`husky_v1.xml`, `quadrotor_v1.xml`) and goes up when the env's dynamics, spaces or
reward change, as Gymnasium versions its own envs.

Registering is what importing this module is for; it is idempotent (an id already registered
is left alone, so a second import or `importlib.reload` gives no re-registration warning).
Nothing else in the library imports this module, so only it needs gymnasium.
"""

from __future__ import annotations

import gymnasium

ENTRY_POINT = "dqpid.plants.env:DqpidEnv"
# id -> plant kind
ENV_IDS: dict[str, str] = {"dqpid/Husky-v1": "husky", "dqpid/Quadrotor-v1": "quadrotor"}


def register_envs() -> None:
    """Register every id of ENV_IDS that is not registered yet."""
    for env_id, plant in ENV_IDS.items():
        if env_id in gymnasium.registry:
            continue
        gymnasium.register(id=env_id, entry_point=ENTRY_POINT,
                           kwargs={"plant": plant, "normalized_actions": True})


register_envs()
