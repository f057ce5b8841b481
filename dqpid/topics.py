"""Every Zenoh key expression of a DQPID run; the only place where keys are built.

All keys live under `dqpid/<run>/`. Ids (`<run>`, `<plant>`, `<agent>`, `<service>`, `<id>`) are
1-64 characters of `[A-Za-z0-9_.-]` starting with a letter or digit, so a key never contains
'/', '*', '$', '?' or '#' from an id.

| key under dqpid/<run>/ | payload | rate | publisher → subscribers | QoS |
|---|---|---|---|---|
| plant/<plant>/state | PlantState | each tick | plant → logger | BLOCK reliable |
| plant/<plant>/step | StepResult | each step | plant → agent, logger | BLOCK reliable |
| plant/<plant>/pose | foxglove.PoseInFrame | each tick | logger, live → MCAP, Foxglove | derived |
| plant/<plant>/tracking | dqpid.live.PlantTracking | each tick | live → Foxglove | live only |
| agent/<agent>/gains | GainCommand | each step | agent → plant, logger | BLOCK reliable |
| agent/<agent>/status | AgentStatus | each step | agent → logger, supervisor | BLOCK reliable |
| agent/<agent>/learning | dqpid.live.AgentLearning | each step | live → Foxglove | live only |
| replay/sample/<agent> | SampleRequest/SampleReply | each step | agent → replay | query BLOCK |
| replay/stats | ReplayStats | 1 Hz wall | replay → logger, supervisor | BLOCK reliable |
| lifecycle/<service>/<id> | Lifecycle | on change | any → supervisor, logger | BLOCK reliable |
| heartbeat/<service>/<id> | Heartbeat | 1 Hz wall | any → supervisor | DROP best_effort |
| control | RunControl | on demand | supervisor → all | BLOCK reliable |
| meta | RunMetadata | once | supervisor → logger | BLOCK reliable |
| alive/<service>/<id> | - | while alive | any → supervisor | liveliness |
| ** | - | - | - → logger, live | wildcard |

Notes on the table:
- "each tick" is the control period (0.1 s simulated by default), "each step" a learning step
  (10 ticks). In lockstep mode these rates are as fast as the loop runs, so everything that must
  arrive uses CongestionControl.BLOCK: Zenoh's default DROP lost 35-46 % of a fast stream here.
  Only heartbeats use DROP; liveliness tokens, not heartbeats, decide whether a service is alive.
- `agent/<agent>/gains` is addressed to the plant named in the GainCommand; in lockstep mode it
  also tells that plant to run the next learning step.
- `replay/sample/<agent>` is a queryable: once per learning step that stores or draws, the
  agent's `get` carries a SampleRequest with the transitions to store, and the replay service
  stores them and replies with one SampleReply (one round trip). The key names the agent, so
  access control binds a learner's user to storing in its own name. Queries are not seen by
  subscribers, so the logger does not record transitions or samples (replay stats it does).
- `plant/<plant>/pose` is never published on the bus: the recorder and the live view derive it
  from PlantState so that Foxglove's 3D panel can draw the trajectory.
- `tracking` and `learning` are never on the bus nor recorded: the live view
  (`dqpid run --live`) derives them from PlantState and AgentStatus, named per DOF, so that a
  Foxglove Plot panel draws set point against measurement, gains, reward and depth by name.
- The logger and the live view subscribe to `**` (every key of the run); liveliness tokens are
  not samples and do not reach them.
- The live view resends the newest message of a row that is not per tick or per step (`meta`,
  `control`, lifecycle, heartbeats, replay stats: `TopicSpec.latched`) to a viewer that
  subscribes to it late.

`TOPICS` holds this table as data; a test checks that the two agree. Which service kinds there
are, and which rows each publishes, is `dqpid.service_kinds`.
"""

from __future__ import annotations

import re
from typing import Literal

import msgspec

from dqpid.errors import BusError
from dqpid.schemas.messages import ID_PATTERN

# recording: derived by the recorder and the live view; live: derived by the live view only.
Kind = Literal["pubsub", "query", "recording", "live", "liveliness", "wildcard"]
PREFIX = "dqpid/<run>/"
SUPERVISOR_KIND = "supervisor"  # the <service> chunk of a supervisor's liveliness token
_ID = re.compile(ID_PATTERN)
_PLACEHOLDER = re.compile(r"<(\w+)>")


class TopicSpec(msgspec.Struct, frozen=True, kw_only=True):
    """One row of the topic table."""

    key: str  # pattern, placeholders in <angle brackets>
    payload: str  # message tag(s) in dqpid.schemas.messages ('/' between request and reply)
    rate: str
    publisher: str
    subscribers: str
    kind: Kind = "pubsub"
    congestion: Literal["block", "drop"] = "block"
    reliability: Literal["reliable", "best_effort"] = "reliable"

    @property
    def latched(self) -> bool:
        """Whether a viewer that subscribes late should get the newest message at once (the
        live view resends it): rows that publish once, on change or about once a second, not
        the per-tick and per-step streams, whose next message is a moment away."""
        return self.kind == "pubsub" and self.rate not in ("each tick", "each step")

    def qos(self) -> str:
        if self.kind == "pubsub":
            return f"{self.congestion.upper()} {self.reliability}"
        if self.kind == "query":
            return f"query {self.congestion.upper()}"
        return {"recording": "derived", "live": "live only",
                "liveliness": "liveliness"}.get(self.kind, self.kind)

    def row(self) -> str:
        rel = self.key.removeprefix(PREFIX)
        return (f"| {rel} | {self.payload} | {self.rate} | {self.publisher} → {self.subscribers}"
                f" | {self.qos()} |")


def _t(
    key: str, payload: str, rate: str, pub: str, subs: str, *, kind: Kind = "pubsub",
    congestion: Literal["block", "drop"] = "block",
    reliability: Literal["reliable", "best_effort"] = "reliable",
) -> TopicSpec:
    return TopicSpec(key=PREFIX + key, payload=payload, rate=rate, publisher=pub,
                     subscribers=subs, kind=kind, congestion=congestion, reliability=reliability)


PLANT_STATE = _t("plant/<plant>/state", "PlantState", "each tick", "plant", "logger")
PLANT_STEP = _t("plant/<plant>/step", "StepResult", "each step", "plant", "agent, logger")
PLANT_POSE = _t("plant/<plant>/pose", "foxglove.PoseInFrame", "each tick", "logger, live",
                "MCAP, Foxglove", kind="recording")
PLANT_TRACKING = _t("plant/<plant>/tracking", "dqpid.live.PlantTracking", "each tick", "live",
                    "Foxglove", kind="live")
AGENT_GAINS = _t("agent/<agent>/gains", "GainCommand", "each step", "agent", "plant, logger")
AGENT_STATUS = _t("agent/<agent>/status", "AgentStatus", "each step", "agent",
                  "logger, supervisor")
AGENT_LEARNING = _t("agent/<agent>/learning", "dqpid.live.AgentLearning", "each step", "live",
                    "Foxglove", kind="live")
REPLAY_SAMPLE = _t("replay/sample/<agent>", "SampleRequest/SampleReply", "each step", "agent",
                   "replay", kind="query")
REPLAY_STATS = _t("replay/stats", "ReplayStats", "1 Hz wall", "replay", "logger, supervisor")
LIFECYCLE = _t("lifecycle/<service>/<id>", "Lifecycle", "on change", "any",
               "supervisor, logger")
HEARTBEAT = _t("heartbeat/<service>/<id>", "Heartbeat", "1 Hz wall", "any", "supervisor",
               congestion="drop", reliability="best_effort")
CONTROL = _t("control", "RunControl", "on demand", "supervisor", "all")
META = _t("meta", "RunMetadata", "once", "supervisor", "logger")
ALIVE = _t("alive/<service>/<id>", "-", "while alive", "any", "supervisor", kind="liveliness")
ALL = _t("**", "-", "-", "-", "logger, live", kind="wildcard")

TOPICS: tuple[TopicSpec, ...] = (
    PLANT_STATE, PLANT_STEP, PLANT_POSE, PLANT_TRACKING, AGENT_GAINS, AGENT_STATUS,
    AGENT_LEARNING, REPLAY_SAMPLE, REPLAY_STATS,
    LIFECYCLE, HEARTBEAT, CONTROL, META, ALIVE, ALL,
)


def check_id(value: str, what: str = "id") -> str:
    """`value` if it is a safe key chunk, else BusError naming the rule."""
    if not isinstance(value, str) or not _ID.fullmatch(value):
        raise BusError(f"{what} must match {ID_PATTERN} (no '/', '*', '$', '?', '#'), "
                       f"got {value!r}")
    return value


def wildcard(spec: TopicSpec, **parts: str) -> str:
    """The key expression matching every key of a table row: placeholders given in `parts`
    are filled (and checked), the others become `*` (e.g. for access-control rules)."""
    unknown = set(parts) - set(_PLACEHOLDER.findall(spec.key))
    if unknown:
        raise BusError(f"{spec.key!r} has no placeholder(s) {sorted(unknown)}")

    def fill(m: re.Match[str]) -> str:
        name = m.group(1)
        return check_id(parts[name], name) if name in parts else "*"

    return _PLACEHOLDER.sub(fill, spec.key)


def _build(spec: TopicSpec, **parts: str) -> str:
    def fill(m: re.Match[str]) -> str:
        return check_id(parts[m.group(1)], m.group(1))

    return _PLACEHOLDER.sub(fill, spec.key)


def plant_state(run: str, plant_id: str) -> str:
    return _build(PLANT_STATE, run=run, plant=plant_id)


def plant_step(run: str, plant_id: str) -> str:
    return _build(PLANT_STEP, run=run, plant=plant_id)


def plant_pose(run: str, plant_id: str) -> str:
    return _build(PLANT_POSE, run=run, plant=plant_id)


def plant_tracking(run: str, plant_id: str) -> str:
    return _build(PLANT_TRACKING, run=run, plant=plant_id)


def agent_learning(run: str, agent_id: str) -> str:
    return _build(AGENT_LEARNING, run=run, agent=agent_id)


def agent_gains(run: str, agent_id: str) -> str:
    return _build(AGENT_GAINS, run=run, agent=agent_id)


def agent_status(run: str, agent_id: str) -> str:
    return _build(AGENT_STATUS, run=run, agent=agent_id)


def replay_sample(run: str, agent_id: str) -> str:
    """Where `agent_id` asks the replay to store and draw (the key names the agent, so access
    control can bind a learner's user to storing in its own name)."""
    return _build(REPLAY_SAMPLE, run=run, agent=agent_id)


def replay_sample_all(run: str) -> str:
    """Every agent's sample key of the run (the replay service's queryable)."""
    return wildcard(REPLAY_SAMPLE, run=run)


def replay_stats(run: str) -> str:
    return _build(REPLAY_STATS, run=run)


def lifecycle(run: str, service: str, service_id: str) -> str:
    return _build(LIFECYCLE, run=run, service=service, id=service_id)


def heartbeat(run: str, service: str, service_id: str) -> str:
    return _build(HEARTBEAT, run=run, service=service, id=service_id)


def control(run: str) -> str:
    return _build(CONTROL, run=run)


def meta(run: str) -> str:
    return _build(META, run=run)


def alive(run: str, service: str, service_id: str) -> str:
    return _build(ALIVE, run=run, service=service, id=service_id)


def alive_all(run: str) -> str:
    """Every liveliness token of the run (for the supervisor's liveliness subscriber)."""
    return wildcard(ALIVE, run=run)


def lifecycle_all(run: str) -> str:
    """Every lifecycle key of the run (for the supervisor)."""
    return wildcard(LIFECYCLE, run=run)


def heartbeat_all(run: str) -> str:
    """Every heartbeat key of the run (for the supervisor's hang watch)."""
    return wildcard(HEARTBEAT, run=run)


def agent_status_all(run: str) -> str:
    """Every agent's status key of the run (for the supervisor's progress display)."""
    return wildcard(AGENT_STATUS, run=run)


def everything(run: str | None = None) -> str:
    """Every key of the run (the logger's subscription), or of every run (run None)."""
    return wildcard(ALL) if run is None else _build(ALL, run=run)


def _run_prefix(run: str) -> str:
    return _build(ALL, run=run).removesuffix("**")  # dqpid/<run>/


def in_run(key: str, run: str) -> bool:
    """Whether a concrete key belongs to run `run`."""
    return key.startswith(_run_prefix(run))


def relative(key: str, run: str) -> str:
    """`key` without its run's prefix (plant/plant0/state), for logs and counters."""
    return key.removeprefix(_run_prefix(run))


def _regex(spec: TopicSpec) -> re.Pattern[str]:
    # Patterns hold only [a-z/_] besides placeholders, so no escaping is needed.
    return re.compile(_PLACEHOLDER.sub(lambda m: f"(?P<{m.group(1)}>[^/]+)", spec.key))


_MATCHERS = tuple((spec, _regex(spec)) for spec in TOPICS if spec.kind != "wildcard")


def match(key: str) -> tuple[TopicSpec, dict[str, str]]:
    """The table row a concrete key belongs to and its filled placeholders; BusError if none."""
    for spec, rx in _MATCHERS:
        m = rx.fullmatch(key)
        if m and all(_ID.fullmatch(v) for v in m.groupdict().values()):
            return spec, m.groupdict()
    raise BusError(f"key {key!r} is not a DQPID topic (see dqpid.topics.TOPICS)")


def spec_of(key_expr: str) -> TopicSpec:
    """The table row of a key or of a row's wildcard (`*` in place of ids); BusError if none."""
    for spec, rx in _MATCHERS:
        m = rx.fullmatch(key_expr)
        if m and all(v == "*" or _ID.fullmatch(v) for v in m.groupdict().values()):
            return spec
    raise BusError(f"key {key_expr!r} is not a DQPID topic (see dqpid.topics.TOPICS)")
