"""Every kind of service process a run has, as one table: module, topics, restarts, instances.

A new kind is one row here plus its package `services/<name>/` (with `service.main`) and its
line in pyproject's package list; the supervisor's plan, the router's access rules, the
compose generator and `dqpid service` read this table instead of naming kinds themselves.

Each kind runs as `python -m dqpid.services.<kind>` (`dqpid service <kind>`).

| kind | publishes (under dqpid/<run>/) | answers | instances | restarted | consumer |
|---|---|---|---|---|---|
| logger | - | - | one if services.logger | yes | yes |
| live | - | - | one if services.live | yes | yes |
| replay | replay/stats | replay/sample | one if services.replay | yes | yes |
| plant | plant/<plant>/state and /step | - | per plant | no | no |
| agent | agent/<agent>/gains and /status | - | per plant | --resume | no |
| router | - | - | started apart | no | no |

With `plant.kind = "external"` no plant process is planned: a plant of one's own joins and
speaks the plant row's topics (docs/plant-protocol.md). An agent also queries
replay/sample/<agent> (its replay exchange). Every kind also publishes
its own lifecycle and heartbeat keys and declares its liveliness token (`topics.LIFECYCLE`,
`HEARTBEAT`, `ALIVE`, keyed by kind and id). Invariants (tests check
them): a kind's `publishes` are exactly the pub/sub rows of `topics.TOPICS` whose publisher is
that kind, and its `subscribes` name rows whose subscribers include it. "Consumer": the loops
the others wait on (every BLOCK put to the logger, every agent's replay query): a hang there
stalls the others, so the hang watch kills it first. A plant is never restarted: a physical
state cannot be resumed.
"""

from __future__ import annotations

from typing import Literal

import msgspec

from dqpid import topics
from dqpid.topics import TopicSpec

# How many processes of a kind the supervisor plans: one (if its `services.<kind>` setting is
# on or non-empty), one per plant (`services.plants`), or none (started apart, like the router).
Instances = Literal["optional", "per_plant", "apart"]


class ServiceKind(msgspec.Struct, frozen=True, kw_only=True):
    """One row of the table of service kinds."""

    name: str  # the <service> chunk of lifecycle/heartbeat/alive keys; services/<name>/
    publishes: tuple[TopicSpec, ...] = ()  # pub/sub rows it puts (besides lifecycle, heartbeat)
    subscribes: tuple[TopicSpec, ...] = ()  # rows it subscribes to or queries
    answers: tuple[TopicSpec, ...] = ()  # queryables it declares (and replies on)
    instances: Instances = "optional"
    restartable: bool = False  # the supervisor restarts it after a crash or hang
    restart_args: tuple[str, ...] = ()  # added to its command line when it is restarted
    consumer: bool = False  # others' BLOCK puts wait on its loop
    # SIGTERM to SIGKILL when the supervisor kills it as hung: above its worst measured time
    # from SIGTERM to exit (docs/reliability.md), so a stuck loop that wakes up stops cleanly.
    sigterm_grace_s: float = 2.0

    @property
    def module(self) -> str:
        """What `python -m` runs (its package's `service.main`)."""
        return f"dqpid.services.{self.name}"


# The logger's longest drain on stop (its --drain-max-s): a hung logger killed while the run
# goes on never sees its bus go quiet. Its finish and exit add at most LOGGER_EXIT_S (0.17-0.38 s
# measured here, docs/reliability.md; the rest is margin for a busy machine).
LOGGER_DRAIN_MAX_S = 2.0
LOGGER_EXIT_S = 2.0
LOGGER = ServiceKind(name="logger", subscribes=(topics.ALL,), restartable=True, consumer=True,
                     sigterm_grace_s=LOGGER_DRAIN_MAX_S + LOGGER_EXIT_S)
# The live view (Foxglove WebSocket): a read-only observer like the logger; a viewer must not
# fail the run, so it is restarted, and killed first if its loop hangs.
LIVE = ServiceKind(name="live", subscribes=(topics.ALL,), restartable=True, consumer=True)
REPLAY = ServiceKind(name="replay", publishes=(topics.REPLAY_STATS,),
                     answers=(topics.REPLAY_SAMPLE,),
                     restartable=True, consumer=True)
PLANT = ServiceKind(name="plant", publishes=(topics.PLANT_STATE, topics.PLANT_STEP),
                    subscribes=(topics.AGENT_GAINS, topics.CONTROL), instances="per_plant")
AGENT = ServiceKind(name="agent",
                    publishes=(topics.AGENT_GAINS, topics.AGENT_STATUS),
                    subscribes=(topics.PLANT_STEP, topics.CONTROL, topics.REPLAY_SAMPLE),
                    instances="per_plant", restartable=True, restart_args=("--resume",))
ROUTER = ServiceKind(name="router", subscribes=(topics.CONTROL,), instances="apart")

# In the supervisor's start order (it stops them in reverse).
KINDS: tuple[ServiceKind, ...] = (LOGGER, LIVE, REPLAY, PLANT, AGENT, ROUTER)
BY_NAME = {kind.name: kind for kind in KINDS}
# The <service> chunk of lifecycle/alive/heartbeat keys: every service process a run has.
SERVICE_KINDS = tuple(kind.name for kind in KINDS)
RESTARTABLE = frozenset(kind.name for kind in KINDS if kind.restartable)
CONSUMERS = frozenset(kind.name for kind in KINDS if kind.consumer)
# What the supervisor (`dqpid run`, not a `dqpid service`) publishes: the run's control, meta.
SUPERVISOR_PUBLISHES: tuple[TopicSpec, ...] = (topics.CONTROL, topics.META)


def kind(name: str) -> ServiceKind:
    """The row of `name`; KeyError naming the known kinds if there is none."""
    try:
        return BY_NAME[name]
    except KeyError:
        raise KeyError(f"no service kind {name!r}; known: {', '.join(SERVICE_KINDS)}") from None
