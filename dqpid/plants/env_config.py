"""The scenario a Gymnasium env runs: a default per plant, and the env's keyword options on it.

`default_scenario("husky")` and `default_scenario("quadrotor")` are the settings of
scenarios/husky.toml and scenarios/quadrotor.toml, written here in code: an installed wheel has
no scenarios/ folder, and the registered ids (dqpid.envs) must build with no file at all. A
test compares them with the files, so the two cannot drift apart.

`env_scenario(...)` applies the options `DqpidEnv` takes as keywords (scenario file, noise,
set point) to that default, through `scenario_from_dict`, so an option is validated exactly
like the same key in a TOML file and a bad one raises `ConfigError` naming the key.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import msgspec

from dqpid.errors import ConfigError
from dqpid.schemas.plant import PlantKind
from dqpid.schemas.scenario import Scenario, load_scenario, scenario_from_dict

# scenarios/husky.toml and scenarios/quadrotor.toml as tables (the test holds them equal).
_DEFAULTS: dict[str, dict[str, Any]] = {
    "husky": {
        "name": "husky",
        "description": "Clearpath Husky, fixed set point (0.33 m/s, -0.19 rad/s), "
                       "400 learning steps",
        "preset": "recommended", "seed": 1234, "steps": 400,
        "plant": {"kind": "husky"},
        "setpoint": {"v_x": 0.33, "w_z": -0.19},
    },
    "quadrotor": {
        "name": "quadrotor",
        "description": "Hector-like quadrotor: hover, then (0.07 m/s, 0.22 rad/s), "
                       "400 learning steps",
        "preset": "recommended", "seed": 1234, "steps": 400,
        "plant": {"kind": "quadrotor", "hover_s": 3.0, "hover_z_m": 1.0},
        "timing": {"u_max": [0.8, 0.15]},
        "setpoint": {"v_x": 0.07, "w_z": 0.22},
    },
}

# Noise option: True keeps the scenario's measurement noise, False removes it, a pair
# (std v_x m/s, std w_z rad/s) replaces it.
Noise = bool | tuple[float, float] | Sequence[float]
# Set-point option: a constant (v_x m/s, w_z rad/s), or a schedule of segments, each
# (t_s, v_x, w_z) or {"t_s": .., "v_x": .., "w_z": ..}, t_s from the start of learning.
SetPointOption = Sequence[float] | Sequence[Sequence[float] | Mapping[str, float]]


def default_scenario(plant: PlantKind) -> Scenario:
    """The scenario the registered id of this plant runs when given no options."""
    if plant not in _DEFAULTS:
        raise ConfigError(f"plant: expected one of {sorted(_DEFAULTS)}, got {plant!r}")
    return scenario_from_dict(_DEFAULTS[plant], f"<default {plant}>")


def env_scenario(plant: PlantKind | None, scenario: Scenario | str | Path | None = None,
                 noise: Noise = True, setpoint: SetPointOption | None = None) -> Scenario:
    """The default of `plant` (or the scenario given, a Scenario or a TOML path) with the
    noise and set-point options applied. A scenario of another plant than `plant` is a
    ConfigError; `plant` None takes the scenario's (without one, the Husky's default)."""
    if scenario is None:
        base = default_scenario(plant or "husky")
    elif isinstance(scenario, Scenario):
        base = scenario
    else:
        base = load_scenario(scenario)
    if plant is not None and base.plant.kind != plant:
        raise ConfigError(f"{_where(scenario)}: $.plant.kind: this env is for plant {plant!r}, "
                          f"the scenario has {base.plant.kind!r}")
    raw = msgspec.to_builtins(base)
    if noise is not True:
        raw["plant"].update(_noise_keys(noise))
    if setpoint is not None:
        raw["setpoint"] = _setpoint_table(setpoint)
    return scenario_from_dict(raw, _where(scenario))


def _where(scenario: Scenario | str | Path | None) -> str:
    if scenario is None:
        return "<default scenario>"
    return f"<{scenario.name}>" if isinstance(scenario, Scenario) else str(scenario)


def _noise_keys(noise: Noise) -> dict[str, float]:
    if noise is False:
        return {"noise_v_mps": 0.0, "noise_w_radps": 0.0}
    stds = list(noise) if not isinstance(noise, bool) else []
    if len(stds) != 2:
        raise ConfigError(f"noise: expected True, False or (std_v_mps, std_w_radps), "
                          f"got {noise!r}")
    return {"noise_v_mps": stds[0], "noise_w_radps": stds[1]}


def _setpoint_table(setpoint: SetPointOption) -> dict[str, Any]:
    """The [setpoint] table of a constant pair or of a schedule."""
    items = list(setpoint)
    if len(items) == 2 and all(isinstance(v, (int, float)) for v in items):
        return {"v_x": items[0], "w_z": items[1]}
    schedule = []
    for i, seg in enumerate(items):
        if isinstance(seg, Mapping):
            schedule.append(dict(seg))
        elif isinstance(seg, Sequence) and len(seg) == 3:
            schedule.append({"t_s": seg[0], "v_x": seg[1], "w_z": seg[2]})
        else:
            raise ConfigError(f"setpoint[{i}]: expected (t_s, v_x, w_z) or a table with "
                              f"t_s, v_x, w_z; got {seg!r} (a constant set point is "
                              "(v_x, w_z))")
    if not schedule:
        raise ConfigError("setpoint: expected (v_x, w_z) or a non-empty schedule")
    return {"schedule": schedule}
