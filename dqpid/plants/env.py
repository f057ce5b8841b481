"""A Gymnasium environment over `ControlLoop`: one env step = one learning step.

Built from a scenario (a `Scenario`, a TOML path, or by default the plant's default scenario,
see `dqpid.plants.env_config`), with keyword options for what an RL user varies: `noise`,
`setpoint` (a constant or a schedule), `normalized_actions`, `max_steps`. `dqpid.envs`
registers it as `dqpid/Husky-v1` and `dqpid/Quadrotor-v1`.

Action: the flat gain vector (kp, ki[, kd] per DOF), in [0, agent.gain_max]; with
`normalized_actions` it is in [-1, 1] instead, mapped affinely onto [0, agent.gain_max]
(−1 → 0, 1 → gain_max). Out-of-range, non-finite or wrongly sized actions raise `PlantError`
(they are not clipped silently).
Observation: (y_v, y_w, ref_v, ref_w) (one y and one ref per tuned DOF of `plant.dofs`): the
filtered measurement at the step's end and the set point for the next step, in a Box whose
bounds are the measurement's full scale per plant (`MEASUREMENT_RANGE`): a measurement beyond
it is reported saturated at the bound, as a real sensor's would be; `info["ticks"]` keeps the
unsaturated values. Set points must lie inside it.
Reward: −mean over the step's ticks and the DOFs of |ref − filtered| (units mixed on purpose:
m/s and rad/s weigh alike, as in the metrics).
The task is continuing (one online run), so `terminated` is always False; `truncated` is True
at the step that completes `max_steps` (default `scenario.steps`). `info["ticks"]` holds the
step's per-tick arrays (as in `StepResult`, plain arrays so that Gymnasium can compare infos);
`last_result` keeps the `StepResult` itself.

Seeding: `reset(seed=s)` starts new measurement noise from s (and seeds `np_random`, as
Gymnasium expects); `reset()` continues the stream; the first `reset()` without a seed uses
the constructor's `seed`, else the scenario's, so a run is reproducible by default.
No rendering: `render_mode` must be None (metadata declares no render modes).

gymnasium is optional for this module: when it is installed the class subclasses
`gymnasium.Env` and its spaces are `gymnasium.spaces.Box`; otherwise a minimal `BoxSpace`
stands in and the class works the same (the library never needs gymnasium; `dqpid.envs` does).
"""

from __future__ import annotations

import importlib.util
from dataclasses import fields
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dqpid.errors import PlantError
from dqpid.plants.env_config import Noise, SetPointOption, env_scenario
from dqpid.plants.husky import V_MAX_MPS, W_MAX_RADPS
from dqpid.plants.loop import ControlLoop, StepResult
from dqpid.schemas.plant import PlantKind
from dqpid.schemas.scenario import Scenario

Array = NDArray[np.float64]

# Full scale of a linear (v_*, m/s) and an angular (w_*, rad/s) measurement per plant: the
# observation's bounds.
# Husky: twice its cmd_vel saturation. Quadrotor: above the ~11 m/s its drag allows at the
# 45° tilt limit, and the yaw rate its 1 N·m torque clip allows against drag.
MEASUREMENT_RANGE: dict[str, tuple[float, float]] = {
    "husky": (2 * V_MAX_MPS, 2 * W_MAX_RADPS),
    "quadrotor": (20.0, 10.0),
}

if importlib.util.find_spec("gymnasium") is not None:
    import gymnasium

    _EnvBase: type = gymnasium.Env
else:
    gymnasium = None  # type: ignore[assignment,unused-ignore]
    _EnvBase = object


class BoxSpace:
    """The part of `gymnasium.spaces.Box` this package uses, for when gymnasium is absent."""

    def __init__(self, low: ArrayLike, high: ArrayLike, shape: tuple[int, ...],
                 seed: int | None = None):
        self.shape = shape
        self.dtype = np.dtype(np.float64)
        self.low = np.broadcast_to(np.asarray(low, dtype=np.float64), shape).copy()
        self.high = np.broadcast_to(np.asarray(high, dtype=np.float64), shape).copy()
        self._rng = np.random.default_rng(seed)

    def seed(self, seed: int | None = None) -> list[int | None]:
        self._rng = np.random.default_rng(seed)
        return [seed]

    def sample(self) -> Array:
        """Uniform in the bounds (bounded dimensions only; unbounded ones draw N(0, 1))."""
        finite = np.isfinite(self.low) & np.isfinite(self.high)
        draw = self._rng.standard_normal(self.shape)
        lo, hi = np.where(finite, self.low, 0.0), np.where(finite, self.high, 1.0)
        uniform = self._rng.uniform(lo, hi)
        return np.where(finite, uniform, draw)

    def contains(self, x: Any) -> bool:
        arr = np.asarray(x, dtype=np.float64)
        inside = np.all(arr >= self.low) and np.all(arr <= self.high)
        return bool(arr.shape == self.shape and inside)

    def __contains__(self, x: Any) -> bool:
        return self.contains(x)


def _box(low: ArrayLike, high: ArrayLike, shape: tuple[int, ...]) -> Any:
    if gymnasium is not None:
        return gymnasium.spaces.Box(low=np.broadcast_to(np.asarray(low, float), shape).copy(),
                                    high=np.broadcast_to(np.asarray(high, float), shape).copy(),
                                    shape=shape, dtype=np.float64)
    return BoxSpace(low, high, shape)


def _info(result: StepResult) -> dict[str, Any]:
    """The step's record as plain arrays (Gymnasium compares infos with ==)."""
    ticks = {f.name: getattr(result, f.name) for f in fields(result)
             if isinstance(getattr(result, f.name), np.ndarray)}
    return {"t_s": float(result.t_s[-1]), "step": result.step, "ticks": ticks,
            "changes": tuple(c.kind for c in result.changes)}



class DqpidEnv(_EnvBase):  # type: ignore[misc,unused-ignore]
    """Learned PID gains on a MuJoCo plant, as an environment (see the module docstring).

    `scenario`: a `Scenario`, a TOML path, or None for `plant`'s default scenario. `plant`
    ("husky" or "quadrotor"): the plant this env is for; a scenario of another plant is a
    `ConfigError` (None: the scenario's, or "husky" without one). `noise`: True keeps the
    scenario's measurement noise, False removes it, (std_v_mps, std_w_radps) sets it.
    `setpoint`: (v_x, w_z), or a schedule of (t_s, v_x, w_z). `normalized_actions`: actions
    in [-1, 1] instead of gains. `max_steps`: env steps until truncation (default
    scenario.steps). `seed`: the first reset's noise seed when reset() is given none.
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": []}

    def __init__(self, scenario: Scenario | str | Path | None = None, seed: int | None = None,
                 render_mode: str | None = None, *, plant: PlantKind | None = None,
                 noise: Noise = True, setpoint: SetPointOption | None = None,
                 normalized_actions: bool = False, max_steps: int | None = None):
        if render_mode is not None:
            raise PlantError(f"render_mode must be None (this env does not render), "
                             f"got {render_mode!r}")
        self.scenario = env_scenario(plant, scenario, noise, setpoint)
        self.render_mode = render_mode
        self.max_steps = self.scenario.steps if max_steps is None else max_steps
        if isinstance(self.max_steps, bool) or not isinstance(self.max_steps, int) \
                or self.max_steps < 1:
            raise PlantError(f"max_steps must be an int >= 1, got {max_steps!r}")
        self.normalized_actions = bool(normalized_actions)
        self.loop = ControlLoop(self.scenario, self.scenario.seed if seed is None else seed)
        self.gain_max = float(self.scenario.agent.gain_max)
        n = self.loop.n_gains
        self.action_space = (_box(-1.0, 1.0, (n,)) if self.normalized_actions
                             else _box(0.0, self.gain_max, (n,)))
        linear, angular = MEASUREMENT_RANGE[self.scenario.plant.kind]
        per_dof = [linear if d.startswith("v") else angular for d in self.scenario.dofs]
        full_scale = np.array(per_dof * 2)  # (y, ref)
        self.observation_space = _box(-full_scale, full_scale, (2 * len(per_dof),))
        _check_setpoints(self.scenario, full_scale[:len(per_dof)])
        self.last_result: StepResult | None = None  # the full record of the last step

    @property
    def dt(self) -> float:
        """Simulated seconds per env step (control period × ticks per step)."""
        return float(self.scenario.step_s)

    @property
    def unwrapped(self) -> DqpidEnv:
        return self

    def gains_of(self, action: ArrayLike) -> Array:
        """The gain vector an action stands for (the action itself unless normalized)."""
        arr = np.asarray(action, dtype=np.float64)
        if not self.normalized_actions:
            return arr
        if not np.all(np.isfinite(arr)) or np.any(np.abs(arr) > 1.0):
            raise PlantError(f"normalized actions must be finite and in [-1, 1], "
                             f"got {arr.tolist()}")
        return (arr + 1.0) * (0.5 * self.gain_max)

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[Array, dict[str, Any]]:
        if gymnasium is not None:
            super().reset(seed=seed)  # seeds self.np_random, as Gymnasium expects
        obs = self.loop.reset(seed)
        self.last_result = None
        return self._observe(obs.y, obs.ref), {"t_s": self.loop.t_s, "ref": obs.ref}

    def step(self, action: ArrayLike) -> tuple[Array, float, bool, bool, dict[str, Any]]:
        result = self.loop.step(self.gains_of(action))  # PlantError before reset(), bad gains
        self.last_result = result
        obs = result.observation()
        reward = -float(np.mean(np.abs(obs.e_ticks)))
        truncated = self.loop.steps_done >= self.max_steps
        return self._observe(obs.y, obs.ref), reward, False, truncated, _info(result)

    def render(self) -> None:
        return None

    def close(self) -> None:
        """Nothing to release (no renderer, no files)."""

    def _observe(self, y: Array, ref: Array) -> Array:
        obs = np.concatenate([y, ref])
        return np.clip(obs, self.observation_space.low, self.observation_space.high)


def _check_setpoints(scenario: Scenario, full_scale: Array) -> None:
    """A set point beyond the measurement's full scale could not be observed: PlantError."""
    for seg in scenario.setpoint.segments():
        values = seg.values(scenario.dofs)
        if any(abs(v) > s for v, s in zip(values, full_scale, strict=True)):
            said = ", ".join(f"{d} {v:g}" for d, v in zip(scenario.dofs, values, strict=True))
            bounds = ", ".join(f"{d} ±{s:g}" for d, s in zip(scenario.dofs, full_scale,
                                                              strict=True))
            raise PlantError(f"set point ({said}) at t_s {seg.t_s:g} is beyond the "
                             f"{scenario.plant.kind} measurement range ({bounds})")
