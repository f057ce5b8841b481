"""The checks of a decoded scenario that its types cannot express, every problem at once.

Each problem is one "$.key.path: what is wrong" line, as msgspec's own errors are put
(`validation_message`); `check` raises them together in one ConfigError.
"""

from __future__ import annotations

import math
import re
from typing import TYPE_CHECKING, Any

import msgspec

from dqpid.core.params import validate
from dqpid.errors import ConfigError
from dqpid.schemas.live import live_address
from dqpid.schemas.messages import ID_PATTERN, MAX_BATCH, MAX_TICKS_PER_STEP
from dqpid.schemas.plant import EXTERNAL, PLANT_DOFS

if TYPE_CHECKING:
    from dqpid.schemas.scenario import Scenario, ServicesConfig

MAX_STEPS = 10_000_000
ENDPOINT_PATTERN = (r"(?:(?:tcp|udp|tls|quic)/[^\s#?]+:\d+"
                    r"|(?!(?:tcp|udp|tls|quic)/)[a-z0-9-]+/[^\s#?]+)(?:[#?]\S*)?")


def check(scenario: Scenario, where: str) -> None:
    """ConfigError listing every problem the types do not catch (`where`: the file)."""
    dof_problems = _dof_problems(scenario)
    problems = dof_problems + [f"$.agent.{p}" for p in validate(scenario.agent, scenario.n_dof)]
    # Every float setting must be finite (`validate` checks the agent table's); the range
    # checks then see only finite values.
    non_finite = [p for f in scenario.__struct_fields__ if f != "agent"
                  for p in _non_finite(getattr(scenario, f), f"$.{f}")]
    # The range checks need finite values, and agent values (gain_max, minibatch) that passed.
    problems.extend(non_finite if non_finite or problems else _range_problems(scenario))
    if problems:
        # Every problem at once: fixing a file one error per run is slow.
        raise ConfigError(f"{where}: " + "; ".join(problems))


def _dof_problems(scenario: Scenario) -> list[str]:
    """$.plant.dofs: a non-empty subset of the plant's DOFs in its order; every per-DOF vector
    of the scenario has one value per tuned DOF, and no untuned DOF has a set point."""
    dofs, offered = scenario.dofs, PLANT_DOFS[scenario.plant.kind]
    if not dofs or len(set(dofs)) != len(dofs) or list(dofs) != [d for d in offered if d in dofs]:
        return [f"$.plant.dofs: {scenario.plant.kind} tunes a non-empty subset of "
                f"{list(offered)}, in that order, each once; got {list(dofs)}"]
    problems = []
    if len(scenario.timing.u_max) != len(dofs):
        problems.append(f"$.timing.u_max: needs one clamp per tuned DOF ({len(dofs)}: "
                        f"{', '.join(dofs)}), got {len(scenario.timing.u_max)} "
                        f"{list(scenario.timing.u_max)} (the default, unless [timing] sets it)")
    untuned = [d for d in PLANT_DOFS[EXTERNAL] if d not in dofs]
    for i, seg in enumerate(scenario.setpoint.segments()):
        where = f"$.setpoint.schedule[{i}]" if scenario.setpoint.schedule else "$.setpoint"
        problems += [f"{where}.{d}: {d} is not tuned ($.plant.dofs = {list(dofs)}), so its set "
                     f"point must be 0, got {getattr(seg, d)}" for d in untuned if getattr(seg, d)]
    return problems


def _non_finite(value: Any, path: str) -> list[str]:
    """'path: must be finite' for every NaN or +-inf float in a Struct tree of tuples."""
    if isinstance(value, float):
        return [] if math.isfinite(value) else [f"{path}: must be finite, got {value}"]
    if isinstance(value, tuple):
        return [p for i, v in enumerate(value) for p in _non_finite(v, f"{path}[{i}]")]
    if isinstance(value, msgspec.Struct):
        return [p for f in value.__struct_fields__
                for p in _non_finite(getattr(value, f), f"{path}.{f}")]
    return []


def _range_problems(scenario: Scenario) -> list[str]:
    """The limits the types do not hold (values are finite here)."""
    problems = []
    segs = scenario.setpoint.segments()
    if segs[0].t_s != 0.0:
        problems.append("$.setpoint.schedule[0].t_s: the first segment must start at 0")
    for i in range(1, len(segs)):
        if segs[i].t_s <= segs[i - 1].t_s:
            problems.append(f"$.setpoint.schedule[{i}].t_s: must increase")
    if not 1 <= scenario.steps <= MAX_STEPS:
        problems.append(f"$.steps: must be in [1, {MAX_STEPS}] (MAX_STEPS), got "
                        f"{scenario.steps}")
    if not re.fullmatch(ID_PATTERN, scenario.name):
        problems.append(f"$.name: must be 1-64 letters, digits, '.', '_' or '-', starting with "
                        f"a letter or digit (it names the output folder runs/<name>), got "
                        f"{scenario.name!r}")
    if scenario.seed < 0:  # numpy's SeedSequence takes only non-negative seeds
        problems.append(f"$.seed: must be >= 0, got {scenario.seed}")
    ticks = scenario.timing.ticks_per_step
    if not 1 <= ticks <= MAX_TICKS_PER_STEP:  # a longer StepResult would be refused
        problems.append(f"$.timing.ticks_per_step: must be in [1, {MAX_TICKS_PER_STEP}] "
                        f"(MAX_TICKS_PER_STEP of a StepResult), got {ticks}")
    if not 0 < scenario.timing.filter_alpha <= 1:
        problems.append("$.timing.filter_alpha: must be in (0, 1]")
    if scenario.agent.minibatch > MAX_BATCH:  # the replay service would refuse every request
        problems.append(f"$.agent.minibatch: must be <= {MAX_BATCH} (MAX_BATCH of a "
                        f"SampleRequest), got {scenario.agent.minibatch}")
    if not 1 <= scenario.services.plants <= 16:
        problems.append("$.services.plants: must be in [1, 16]")
    if scenario.services.max_restarts < 0:
        problems.append(f"$.services.max_restarts: must be >= 0, got "
                        f"{scenario.services.max_restarts}")
    if scenario.services.checkpoint_every < 1:
        problems.append(f"$.services.checkpoint_every: must be >= 1, got "
                        f"{scenario.services.checkpoint_every}")
    if not scenario.services.hang_timeout_s >= 0:
        problems.append(f"$.services.hang_timeout_s: must be >= 0 (0: not watched), got "
                        f"{scenario.services.hang_timeout_s}")
    if scenario.services.pace and scenario.mode != "lockstep":
        problems.append("$.services.pace: paces lockstep only; realtime runs on the clock at "
                        "$.timing.time_scale")
    problems.extend(_network_problems(scenario.services))
    problems.extend(_gain_problems(scenario))
    problems.extend(_external_plant_problems(scenario))
    return problems


def _external_plant_problems(scenario: Scenario) -> list[str]:
    """What only a simulated plant can do: plant changes, and the relay autotune prefix
    (neither is part of the plant protocol an external plant speaks)."""
    if scenario.plant.kind != EXTERNAL:
        return []
    problems = []
    if scenario.plant.changes:
        problems.append("$.plant.changes: an external plant's changes are its own (the "
                        "supervisor cannot apply them); remove them")
    if scenario.agent.initial_gains == "autotune":
        problems.append("$.agent.initial_gains: 'autotune' runs the relay experiment on a "
                        "simulated plant; an external plant starts from the learner's gains")
    return problems


def _gain_problems(scenario: Scenario) -> list[str]:
    """tuned_gains and safe_gains: one gain vector (every tuned DOF) of the agent's gain form
    and parametrization, every gain >= 0 (a Ti > 0); a safe gain also <= agent.gain_max, the
    ceiling of every gain a learner sends."""
    problems = []
    form, gain_max = scenario.agent.gain_form, scenario.agent.gain_max
    n = scenario.n_dof * (2 if form == "pi" else 3)
    for key in ("tuned_gains", "safe_gains"):
        vals = getattr(scenario, key)
        if vals and len(vals) != n:
            problems.append(f"$.{key}: needs {n} finite gains >= 0 ({form}, {scenario.n_dof} "
                            f"DOF), got {len(vals)}")
        for i, v in enumerate(vals):
            if key == "tuned_gains" and not v >= 0:
                problems.append(f"$.tuned_gains[{i}]: must be >= 0, got {v}")
            if key == "safe_gains" and not 0 <= v <= gain_max:
                problems.append(f"$.safe_gains[{i}]: must be in [0, agent.gain_max = "
                                f"{gain_max:g}], got {v}")
            if scenario.agent.gain_param == "ti" and i % 2 == 1 and not v > 0:
                problems.append(f"$.{key}[{i}]: a Ti (agent.gain_param 'ti') must be > 0, "
                                f"got {v}")
    return problems


def _network_problems(cfg: ServicesConfig) -> list[str]:
    """The remote-agent keys: a fixed run id must be a valid key chunk; remote agents need a
    router to reach."""
    problems = []
    if cfg.run_id and not re.fullmatch(ID_PATTERN, cfg.run_id):
        problems.append(f"$.services.run_id: must match {ID_PATTERN}, got {cfg.run_id!r}")
    if cfg.router and not re.fullmatch(ENDPOINT_PATTERN, cfg.router):
        problems.append(f"$.services.router: expected an endpoint like tcp/10.0.0.1:7447, "
                        f"got {cfg.router!r}")
    if cfg.remote_agents and not cfg.router:
        problems.append("$.services.remote_agents: needs $.services.router (where they connect)")
    if cfg.live:
        try:
            live_address(cfg.live)
        except ValueError as exc:
            problems.append(f"$.services.live: {exc}")
    if not cfg.pace >= 0:
        problems.append(f"$.services.pace: must be >= 0 (0: as fast as it runs), got {cfg.pace}")
    return problems
