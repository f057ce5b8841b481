"""Helpers for the plant tests: scenarios built in code, runs at fixed gains, IAE."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dqpid.plants.loop import ControlLoop, StepResult
from dqpid.schemas.scenario import Scenario, scenario_from_dict

MakeScenario = Callable[..., Scenario]


def build_scenario(kind: str = "husky", v_x: float = 0.5, w_z: float = 0.5, *,
                   noise: bool = False, changes: Sequence[dict[str, Any]] = (),
                   raw: dict[str, Any] | None = None) -> Scenario:
    plant: dict[str, Any] = {"kind": kind, "changes": list(changes)}
    if not noise:
        plant |= {"noise_v_mps": 0.0, "noise_w_radps": 0.0}
    data: dict[str, Any] = {"name": "test", "plant": plant, "setpoint": {"v_x": v_x, "w_z": w_z}}
    return scenario_from_dict(data | (raw or {}))


def run_fixed(scenario: Scenario, gains: Sequence[float], steps: int, seed: int = 0) -> StepResult:
    """Run `steps` learning steps at fixed gains; their ticks merged into one result."""
    loop = ControlLoop(scenario, seed)
    loop.reset()
    results = [loop.step(gains if i == 0 else None) for i in range(steps)]
    columns = ("t_s", "ref", "y_raw", "y_true", "y_filt", "u", "u_applied", "pose", "gains")
    merged = {f: np.concatenate([getattr(r, f) for r in results]) for f in columns}
    return StepResult(step=0, e_start=results[0].e_start, ref_next=results[-1].ref_next,
                      changes=tuple(c for r in results for c in r.changes), **merged)


def iae(result: StepResult, dt_s: float = 0.1) -> NDArray[np.float64]:
    """Per-DOF IAE of the filtered signal."""
    return np.asarray(np.abs(result.ref - result.y_filt).sum(axis=0) * dt_s, dtype=np.float64)
