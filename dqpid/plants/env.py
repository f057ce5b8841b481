"""A Gymnasium-compatible environment over `ControlLoop`: one env step = one learning step.

Action: the flat gain vector (kp, ki[, kd] per DOF), in [0, agent.gain_max]. Negative,
non-finite or wrongly sized gains raise `PlantError` (they are not clipped silently).
Observation: (y_v, y_w, ref_v, ref_w): the filtered measurement at the step's end and the set
point for the next step. Reward: −mean over the step's ticks and both DOFs of
|ref − filtered| (units mixed on purpose: m/s and rad/s weigh alike, as in the metrics).
The run never terminates (one continuous online episode); it is truncated after
`scenario.steps` steps. `info["ticks"]` holds the step's per-tick arrays (as in `StepResult`,
plain arrays so that Gymnasium can compare infos); `last_result` keeps the `StepResult` itself.

gymnasium is an optional extra: when it is installed the class subclasses `gymnasium.Env` and
its spaces are `gymnasium.spaces.Box`; otherwise a minimal `BoxSpace` stands in and the class
works the same. Rendering ("rgb_array") needs an OpenGL backend (MUJOCO_GL=egl or osmesa).
"""

from __future__ import annotations

import importlib.util
from dataclasses import fields
from typing import Any, ClassVar

import mujoco
import numpy as np
from numpy.typing import ArrayLike, NDArray

from dqpid.errors import PlantError
from dqpid.plants.loop import N_DOF, ControlLoop, StepResult
from dqpid.schemas.scenario import Scenario

Array = NDArray[np.float64]

if importlib.util.find_spec("gymnasium") is not None:
    import gymnasium

    _EnvBase: type = gymnasium.Env
else:
    gymnasium = None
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
    """Learned PID gains on a MuJoCo plant, as an environment."""

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, scenario: Scenario, seed: int | None = None, render_mode: str | None = None):
        if render_mode not in (None, "rgb_array"):
            raise PlantError(f"render_mode must be None or 'rgb_array', got {render_mode!r}")
        self.scenario = scenario
        self.render_mode = render_mode
        self.loop = ControlLoop(scenario, scenario.seed if seed is None else seed)
        self.action_space = _box(0.0, scenario.agent.gain_max, (self.loop.n_gains,))
        self.observation_space = _box(-np.inf, np.inf, (2 * N_DOF,))
        self._renderer: mujoco.Renderer | None = None
        self.last_result: StepResult | None = None  # the full record of the last step

    @property
    def dt(self) -> float:
        """Simulated seconds per env step (control period × ticks per step)."""
        return float(self.scenario.step_s)

    @property
    def unwrapped(self) -> DqpidEnv:
        return self

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[Array, dict[str, Any]]:
        if gymnasium is not None:
            super().reset(seed=seed)  # seeds self.np_random, as Gymnasium expects
        obs = self.loop.reset(seed)
        self.last_result = None
        return np.concatenate([obs.y, obs.ref]), {"t_s": self.loop.t_s, "ref": obs.ref}

    def step(self, action: ArrayLike) -> tuple[Array, float, bool, bool, dict[str, Any]]:
        result = self.loop.step(action)  # PlantError before reset() or on bad gains
        self.last_result = result
        obs = result.observation()
        reward = -float(np.mean(np.abs(obs.e_ticks)))
        truncated = self.loop.steps_done >= self.scenario.steps
        return np.concatenate([obs.y, obs.ref]), reward, False, truncated, _info(result)

    def render(self) -> NDArray[np.uint8] | None:
        if self.render_mode != "rgb_array":
            return None
        sim = self.loop.plant.sim
        if self._renderer is None:
            try:
                self._renderer = mujoco.Renderer(sim.model, 480, 640)
            except Exception as exc:  # no OpenGL context on this machine
                raise PlantError(f"cannot render: no OpenGL backend ({exc}); "
                                 "set MUJOCO_GL=egl or osmesa") from None
        self._renderer.update_scene(sim.data, camera="track")
        return np.asarray(self._renderer.render(), dtype=np.uint8)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
