"""The scenario: one TOML file that says what to run, decoded into a strict Struct tree.

Unknown keys and bad values raise `ConfigError` naming the file and the key path
(`$.agent.gamma`). The `[agent]` table overrides single fields of the chosen preset, so every
learner constant is a scenario key with the preset's value as its default.
"""

from __future__ import annotations

import hashlib
import tomllib
from pathlib import Path
from typing import Any, Literal

import msgspec

from dqpid.core.params import PRESETS, AgentParams, PresetName
from dqpid.errors import ConfigError
from dqpid.schemas.plant import (
    DEFAULT_DOFS,
    DofName,
    PlantConfig,
    Positive,
)
from dqpid.schemas.scenario_checks import check
from dqpid.schemas.validation_message import validation_message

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
        raise ConfigError(f"{where}: {validation_message(exc, Scenario)}") from None
    check(scenario, where)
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
