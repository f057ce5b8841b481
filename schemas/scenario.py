"""The scenario: one TOML file that says what to run, decoded into a strict Struct tree.

Unknown keys and bad values raise `ConfigError` naming the file and the key path
(`$.agent.gamma`). The `[agent]` table overrides single fields of the chosen preset, so every
learner constant is a scenario key with the preset's value as its default.
"""

from __future__ import annotations

import difflib
import hashlib
import math
import re
import tomllib
from pathlib import Path
from typing import Any, Literal

import msgspec
import msgspec.inspect

from dqpid.core.params import PRESETS, AgentParams, PresetName, validate
from dqpid.errors import ConfigError
from dqpid.schemas.live import live_address
from dqpid.schemas.messages import ID_PATTERN, MAX_BATCH, MAX_TICKS_PER_STEP
from dqpid.schemas.plant import (
    DEFAULT_DOFS,
    EXTERNAL,
    PLANT_DOFS,
    DofName,
    PlantConfig,
    Positive,
)

Mode = Literal["lockstep", "realtime"]


class SetPointSegment(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    t_s: float  # start of this segment, simulated seconds from the start of learning
    v_x: float  # forward velocity set point, m/s
    w_z: float  # yaw-rate set point, rad/s
    # The other DOFs' set points (m/s, rad/s), for plants that tune them ($.plant.dofs).
    v_y: float = 0.0
    v_z: float = 0.0  # climb rate
    w_x: float = 0.0
    w_y: float = 0.0

    def values(self, dofs: tuple[DofName, ...]) -> tuple[float, ...]:
        """The set point of each DOF, in the order given."""
        return tuple(getattr(self, d) for d in dofs)


class SetPoint(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """A constant set point (one value per tuned DOF), or a schedule of segments that replaces
    it."""

    v_x: float = 0.0
    w_z: float = 0.0
    v_y: float = 0.0
    v_z: float = 0.0
    w_x: float = 0.0
    w_y: float = 0.0
    schedule: tuple[SetPointSegment, ...] = ()

    def segments(self) -> tuple[SetPointSegment, ...]:
        return self.schedule or (SetPointSegment(
            t_s=0.0, v_x=self.v_x, w_z=self.w_z, v_y=self.v_y, v_z=self.v_z, w_x=self.w_x,
            w_y=self.w_y),)


# Keys added after recordings and results existed: left out of a scenario's TOML (and digest)
# while they hold their default, so an older scenario keeps its text and SHA-256.
_LATE_SETPOINT_KEYS = ("v_y", "v_z", "w_x", "w_y")

class Timing(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    control_dt_s: Positive = 0.1  # low-level PID period T
    # Control ticks per learning step (Teval = 1 s), 1 .. MAX_TICKS_PER_STEP (a StepResult
    # carries the step's per-tick errors).
    ticks_per_step: int = 10
    u_max: tuple[Positive, ...] = (0.8, 0.8)  # PID output clamp, one per tuned DOF
    filter_alpha: float = 0.1  # measurement filter y <- (1 - a) y + a meas
    time_scale: Positive = 1.0  # realtime mode: simulated seconds per wall second


# The shortest hang timeout a run accepts: above the longest wait inside one pass of a service
# loop (an agent's 2 s replay timeout) plus the 1 s between heartbeats, with room for a
# dropped one.
MIN_HANG_TIMEOUT_S = 5.0


def check_launchable(scenario: Scenario) -> None:
    """ConfigError for what a recording may hold but a new run must not start with."""
    hang = scenario.services.hang_timeout_s
    if 0 < hang < MIN_HANG_TIMEOUT_S:
        raise ConfigError(f"$.services.hang_timeout_s: must be 0 (not watched) or >= "
                          f"{MIN_HANG_TIMEOUT_S:g} s, got {hang:g}")
    pace = scenario.services.pace
    if pace and scenario.step_s / pace >= scenario.services.step_timeout_s:
        raise ConfigError(f"$.services.pace: a learning step would take {scenario.step_s / pace:g}"
                          f" s of wall time, not under $.services.step_timeout_s = "
                          f"{scenario.services.step_timeout_s:g} s")


class ServicesConfig(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    """Which processes a distributed run starts and how the supervisor treats them."""

    plants: int = 1  # plant + agent pairs; agent i controls plant i
    replay: bool = True  # start the shared replay-memory service
    replay_scope: Literal["own", "all"] = "own"  # all: learners also replay each other's steps
    logger: bool = True  # record the run to DIR/run.mcap
    restart: Literal["never", "on-failure"] = "on-failure"  # agent, replay, logger restarts
    max_restarts: int = 3  # per service, per run
    startup_timeout_s: Positive = 60.0  # until every service is alive and ready
    stop_timeout_s: Positive = 10.0  # SIGTERM grace before SIGKILL
    step_timeout_s: Positive = 60.0  # lockstep: longest wait for the next learning step
    # A running service whose loop has sent no heartbeat for this long is hung: it is killed
    # and, per `restart`, restarted (a plant fails the run). 0: not watched. A run needs at
    # least MIN_HANG_TIMEOUT_S (one pass of an agent's loop may wait 2 s for a minibatch); only
    # `dqpid run` checks that, so a recording's scenario always loads.
    hang_timeout_s: float = 10.0
    checkpoint_every: int = 50  # agent checkpoint period, learning steps
    host: str = "127.0.0.1"  # address the supervisor and its services listen on
    # Learners on other machines: the supervisor starts no agent processes and waits for
    # agent0.. to come alive over the network (they connect to `router`).
    remote_agents: bool = False
    # Zenoh endpoint of a router (e.g. `dqpid service router`) that the supervisor and every
    # service it starts also connect to; remote agents connect there. Empty: no router.
    router: str = ""
    # The run's key prefix dqpid/<run_id>/; empty: a fresh id per run. Remote agents are
    # started with `--run <run_id>`, so they need it known in advance.
    run_id: str = ""
    # Serve the run live to Foxglove on [HOST:]PORT (loopback unless a host is named); empty:
    # no live view. `dqpid run --live` sets it.
    live: str = ""
    # Lockstep: run at most this many times real time (a plant publishes each tick no earlier
    # than its simulated time / pace after the start), so a live view can be watched; 0: as
    # fast as it runs. Results are the same at any pace. `dqpid run --pace` sets it.
    pace: float = 0.0


DEFAULT_PRESET: PresetName = "recommended"  # a scenario without `preset`
# The most learning steps a run may plan: 10^7 steps of 1 s are 116 days of simulated time and
# about 15 hours of a lockstep Husky run here. A bound, so that a typo such as 2**64 is an
# error at once instead of a run that never ends.
MAX_STEPS = 10_000_000


class Scenario(msgspec.Struct, frozen=True, kw_only=True, forbid_unknown_fields=True):
    name: str
    description: str = ""
    preset: PresetName = DEFAULT_PRESET
    seed: int = 1234
    steps: int = 400  # learning steps, 1 to MAX_STEPS
    mode: Mode = "lockstep"
    plant: PlantConfig = PlantConfig()
    setpoint: SetPoint = SetPoint()
    timing: Timing = Timing()
    # Decoding always fills this from `preset` plus the [agent] table; the default holds only
    # for a Scenario built in Python, so it is the default preset's values, as `preset` says
    # (not `original`: that would name one preset and carry another's constants).
    agent: AgentParams = PRESETS[DEFAULT_PRESET]
    services: ServicesConfig = ServicesConfig()
    # Gains held fixed for a `fixed-tuned` baseline; empty means "search and cache them".
    # Like safe_gains, in the agent's gain form and parametrization (agent.gain_param).
    tuned_gains: tuple[float, ...] = ()
    # Gains the plant holds when no learner is reachable (empty: keep the last good gains),
    # each in [0, agent.gain_max] like every gain a learner sends.
    safe_gains: tuple[float, ...] = ()

    @property
    def step_s(self) -> float:
        return self.timing.control_dt_s * self.timing.ticks_per_step

    @property
    def dofs(self) -> tuple[DofName, ...]:
        """The tuned DOFs, in the order of every per-DOF vector (set point, u, gains)."""
        return self.plant.dofs

    @property
    def n_dof(self) -> int:
        return len(self.plant.dofs)


# <protocol>/<address>[#config], e.g. tcp/10.0.0.1:7447; IP protocols need the port.
ENDPOINT_PATTERN = (r"(?:(?:tcp|udp|tls|quic)/[^\s#?]+:\d+"
                    r"|(?!(?:tcp|udp|tls|quic)/)[a-z0-9-]+/[^\s#?]+)(?:[#?]\S*)?")


def _check(scenario: Scenario, where: str) -> None:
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
                        f"{', '.join(dofs)}), got {len(scenario.timing.u_max)}")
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


def validation_message(exc: msgspec.ValidationError) -> str:
    """msgspec's "<what> - at `$.a.b`" as "$.a.b: <what>" ("$" for the top-level table), the
    form every scenario error takes. An unknown key gets the closest known one suggested (a
    typo is the usual cause), or the table it belongs to; a value outside a choice gets the
    choices listed."""
    m = re.fullmatch(r"(.*) - at `(\$[^`]*)`", str(exc), re.DOTALL)
    what, path = (m[1], m[2]) if m else (str(exc), "$")
    root = Scenario
    unknown = re.fullmatch(r"Object contains unknown field `([^`]*)`", what)
    if unknown:
        key = unknown[1]
        home = [t for t, keys in _tables(msgspec.inspect.type_info(root), "$") if key in keys]
        close = difflib.get_close_matches(key, _keys(_type_at(root, path)), n=1, cutoff=0.6)
        if home:  # a key of another table (e.g. written below the wrong [table] header)
            where = ("at the top level, above every [table]" if home[0] == "$"
                     else f"in [{home[0][2:]}]")
            what += f" (`{key}` belongs {where})"
        elif close:
            what += f" (did you mean `{close[0]}`?)"
    elif what.startswith("Invalid enum value"):
        info = _type_at(root, path)
        members = info.types if isinstance(info, msgspec.inspect.UnionType) else (info,)
        choices = [repr(v) for t in members if isinstance(t, msgspec.inspect.LiteralType)
                   for v in t.values]
        if any(isinstance(t, (msgspec.inspect.VarTupleType, msgspec.inspect.TupleType))
               for t in members):  # e.g. initial_gains: a name or the gains themselves
            choices.append("a list of numbers")
        if choices:
            what += f" (expected one of {', '.join(choices)})"
    return f"{path}: {what}"


def _items(info: Any) -> Any:
    """The type of a tuple's items (the first, for a fixed tuple), or `info` itself."""
    while isinstance(info, (msgspec.inspect.VarTupleType, msgspec.inspect.TupleType)):
        info = info.item_type if hasattr(info, "item_type") else info.item_types[0]
    return info


def _type_at(root: type[msgspec.Struct], path: str) -> Any:
    """The msgspec type at `path` ($.a.b[0]...) in the Struct tree `root` (None if unknown)."""
    info: Any = msgspec.inspect.type_info(root)
    for part in re.findall(r"\.(\w+)", path):
        info = _items(info)
        if not isinstance(info, msgspec.inspect.StructType):
            return None
        field = next((f for f in info.fields if f.encode_name == part), None)
        if field is None:
            return None
        info = field.type
    return _items(info)


def _keys(info: Any) -> list[str]:
    return [f.encode_name for f in info.fields] if isinstance(info,
                                                              msgspec.inspect.StructType) else []


def _tables(info: Any, path: str) -> list[tuple[str, list[str]]]:
    """(path, keys) of every table in a Struct tree, the root first."""
    info = _items(info)
    if not isinstance(info, msgspec.inspect.StructType):
        return []
    out = [(path, _keys(info))]
    for f in info.fields:
        out += _tables(f.type, f"{path}.{f.encode_name}")
    return out


def scenario_from_dict(raw: dict[str, Any], where: str = "<scenario>") -> Scenario:
    """Decode a parsed TOML table; the `[agent]` table overrides the preset's fields."""
    data = dict(raw)
    name = data.get("preset", DEFAULT_PRESET)
    if name not in PRESETS:
        raise ConfigError(f"{where}: $.preset: expected one of {sorted(PRESETS)}, got {name!r}")
    overrides = data.get("agent", {})
    if not isinstance(overrides, dict):
        raise ConfigError(f"{where}: $.agent: expected a table")
    data["agent"] = {**msgspec.to_builtins(PRESETS[name]), **overrides}
    try:
        scenario = msgspec.convert(data, Scenario)
    except msgspec.ValidationError as exc:
        raise ConfigError(f"{where}: {validation_message(exc)}") from None
    _check(scenario, where)
    return scenario


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ConfigError(f"{p}: scenario file not found") from None
    except OSError as exc:
        raise ConfigError(f"{p}: cannot read: {exc.strerror}") from None
    except UnicodeDecodeError as exc:
        raise ConfigError(f"{p}: not UTF-8 text (byte {exc.object[exc.start]:#04x} at offset "
                          f"{exc.start}): a scenario is a TOML file") from None
    try:
        raw = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: not valid TOML: {exc}") from None
    return scenario_from_dict(raw, str(p))


def scenario_to_toml(scenario: Scenario) -> str:
    """The complete scenario as TOML (every key explicit); loads back to an equal Scenario."""
    import tomli_w

    return str(tomli_w.dumps(scenario_builtins(scenario)))


def scenario_builtins(scenario: Scenario) -> dict[str, Any]:
    """The complete scenario as plain values, without the later keys that hold their default
    (`_LATE_SETPOINT_KEYS`, `plant.dofs`): what its TOML, its digest and cache keys are made of."""
    raw: dict[str, Any] = msgspec.to_builtins(scenario)
    if scenario.plant.dofs == DEFAULT_DOFS:
        del raw["plant"]["dofs"]
    for table in (raw["setpoint"], *raw["setpoint"]["schedule"]):
        for key in _LATE_SETPOINT_KEYS:
            if table[key] == 0.0:
                del table[key]
    return raw


def scenario_digest(scenario: Scenario) -> str:
    """SHA-256 (hex) of the complete scenario: equal for equal scenarios, whatever file layout,
    comments or key order they were written with."""
    return hashlib.sha256(scenario_to_toml(scenario).encode()).hexdigest()


def with_overrides(scenario: Scenario, **fields: Any) -> Scenario:
    """A copy with top-level fields replaced (seed, steps, preset...), re-validated."""
    raw = msgspec.to_builtins(scenario)
    if fields.get("preset") is not None and fields["preset"] != scenario.preset:
        raw["agent"] = {}  # a new preset replaces the old preset's values (None: no new one)
    raw.update({k: v for k, v in fields.items() if v is not None})
    return scenario_from_dict(raw, f"<{scenario.name}>")
