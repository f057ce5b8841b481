"""Which processes a scenario needs, in start order, with their command lines and endpoints.

Pure: no processes are started here. Which kinds, how many of each and in which order come
from `dqpid.service_kinds`; every service is `python -m dqpid.services.<name>` with the common
service arguments (the same commands docker compose runs). The supervisor's own
session listens on `hub`; each service listens on its own port and connects to the hub (and,
after the logger, to the logger), and Zenoh's gossip lets the peers connect to each other
directly. With `services.router` every
service also connects to that router; with `services.remote_agents` no agent is started here
(they run on other machines and reach the run through the router), and with `plant.kind =
"external"` no plant (a plant of its own joins the run, docs/plant-protocol.md).
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

from dqpid.schemas.plant import EXTERNAL
from dqpid.schemas.scenario import Scenario
from dqpid.service_kinds import AGENT, KINDS, LIVE, LOGGER, PLANT, ServiceKind


@dataclass(frozen=True)
class ServiceSpec:
    """One process of a run."""

    name: str  # service kind: logger | replay | plant | agent
    id: str  # instance id, unique per kind
    argv: tuple[str, ...]  # full command line
    listen: str  # this service's Zenoh endpoint
    restart_argv: tuple[str, ...] = field(default=())  # command line for a restart

    @property
    def key(self) -> str:
        return f"{self.name}/{self.id}"


@dataclass(frozen=True)
class RunPlan:
    run_id: str
    hub: str  # the supervisor's endpoint
    services: tuple[ServiceSpec, ...]

    def of_kind(self, name: str) -> tuple[ServiceSpec, ...]:
        return tuple(s for s in self.services if s.name == name)


def endpoint(host: str, port: int) -> str:
    return f"tcp/{host}:{port}"


def instance_count(kind: ServiceKind, scenario: Scenario) -> int:
    """How many processes of `kind` the supervisor starts for `scenario`."""
    cfg = scenario.services
    if kind.instances == "per_plant":
        elsewhere = ((kind is AGENT and cfg.remote_agents)
                     or (kind is PLANT and scenario.plant.kind == EXTERNAL))
        return 0 if elsewhere else cfg.plants
    if kind.instances == "optional":
        # services.logger, services.replay (switches), services.live (an address or "")
        return int(bool(getattr(cfg, kind.name)))
    return 0  # started apart (the router)


# Each planned kind's own arguments, for instance `i` of a run writing to `out_dir` (a test
# checks these are exactly the table's planned kinds).
KindArgs = Callable[[int, Path], list[str]]
KIND_ARGS: dict[str, KindArgs] = {
    "logger": lambda i, out: ["--out", str(out)],
    "live": lambda i, out: [],  # it serves on the scenario's services.live
    "replay": lambda i, out: ["--data-dir", str(out / "replay")],
    "plant": lambda i, out: ["--index", str(i), "--agent-id", f"agent{i}"],
    "agent": lambda i, out: ["--index", str(i), "--plant-id", f"plant{i}",
                             "--checkpoint-dir", str(out / "checkpoints" / f"agent{i}")],
}


def build_plan(
    scenario: Scenario,
    scenario_path: Path,
    out_dir: Path,
    run_id: str,
    ports: list[int],
    python: str = sys.executable,
    via_hub: bool = False,
    hub: str | None = None,
    live_args: Sequence[str] = (),
) -> RunPlan:
    """Services in the start order of `dqpid.service_kinds.KINDS`: logger, live view, replay,
    plants, agents (stopped in reverse).

    `via_hub` (a secured run): every service is a client of the hub, where the supervisor's
    session routes the run and checks each role; the hub is `services.router` if set (remote
    sessions reach the run there), else `services.host` on the first port (`hub_endpoint`);
    `hub` replaces it (the same address over TLS). `live_args` go to the live view (how it
    admits viewers: `RunSecurity.live_args`).
    """
    cfg = scenario.services
    host = cfg.host
    hub = hub or hub_endpoint(scenario, ports, via_hub)
    upstream = hub if via_hub else cfg.router
    free = iter(ports[1:])
    specs: list[ServiceSpec] = []
    recorder: list[str] = []  # the logger's endpoint, once planned
    for kind in KINDS:
        for i in range(instance_count(kind, scenario)):
            sid, listen = f"{kind.name}{i}", endpoint(host, next(free))
            # Every later service links to the logger as it opens its session (Zenoh returns
            # from open with the declarations of the peers it connected to), so its first
            # message ("starting") already reaches the logger's subscription; a link found
            # by gossip came too late for it in one run of three.
            direct = [a for e in recorder for a in ("--connect", e)]
            base = [
                python, "-m", kind.module, "--run", run_id, "--id", sid,
                "--scenario", str(scenario_path),
                # With a router every session is its client: all traffic passes the router,
                # whose authentication and access rules then hold for every flow (a direct
                # peer link would bypass them, and peers that route partly through a router
                # and partly directly can miss each other's subscriptions).
                *(["--mode", "client", "--connect", upstream] if upstream
                  else ["--listen", listen, "--connect", hub, *direct]),
                *KIND_ARGS[kind.name](i, out_dir),
                *(live_args if kind is LIVE else ()),
            ]
            if kind is LOGGER:
                recorder.append(listen)
            specs.append(ServiceSpec(kind.name, sid, tuple(base), listen,
                                     tuple(base) + kind.restart_args))
    return RunPlan(run_id, hub, tuple(specs))


def hub_endpoint(scenario: Scenario, ports: list[int], via_hub: bool) -> str:
    """Where the supervisor's session listens: `services.router` in a secured run that names
    one (it is the run's router then), else `services.host` on the first port."""
    cfg = scenario.services
    return cfg.router if via_hub and cfg.router else endpoint(cfg.host, ports[0])


def ports_needed(scenario: Scenario) -> int:
    return 1 + sum(instance_count(kind, scenario) for kind in KINDS)


def remote_agent_keys(scenario: Scenario) -> tuple[str, ...]:
    """The "agent/<id>" keys of agents that run elsewhere (none unless services.remote_agents)."""
    cfg = scenario.services
    return tuple(f"agent/agent{i}" for i in range(cfg.plants)) if cfg.remote_agents else ()


def external_plant_keys(scenario: Scenario) -> tuple[str, ...]:
    """The "plant/<id>" keys of plants that join the run from elsewhere (plant.kind =
    "external"); none otherwise."""
    if scenario.plant.kind != EXTERNAL:
        return ()
    return tuple(f"plant/plant{i}" for i in range(scenario.services.plants))
