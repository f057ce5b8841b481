"""Which processes a scenario needs, in start order, with their command lines and endpoints.

Pure: no processes are started here. Every service is `python -m dqpid.services.<name>` with
the common service arguments (the same commands docker compose runs). The supervisor's own
session listens on `hub`; each service listens on its own port and connects to the hub, and
Zenoh's gossip lets the peers connect to each other directly. With `services.router` every
service also connects to that router; with `services.remote_agents` no agent is started here
(they run on other machines and reach the run through the router).
"""

from __future__ import annotations

import sys
from dataclasses import dataclass, field
from pathlib import Path

from dqpid.schemas.scenario import Scenario

# Services the supervisor may restart; a plant cannot resume a physical state, so it fails the run.
RESTARTABLE = frozenset({"agent", "replay", "logger"})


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


def build_plan(
    scenario: Scenario,
    scenario_path: Path,
    out_dir: Path,
    run_id: str,
    ports: list[int],
    python: str = sys.executable,
) -> RunPlan:
    """Services in start order: logger, replay, plants, agents (stopped in reverse)."""
    cfg = scenario.services
    host = cfg.host
    hub = endpoint(host, ports[0])
    free = iter(ports[1:])
    specs: list[ServiceSpec] = []

    def add(name: str, sid: str, extra: list[str], restart_extra: list[str] | None = None) -> None:
        listen = endpoint(host, next(free))
        base = [
            python,
            "-m",
            f"dqpid.services.{name}",
            "--run",
            run_id,
            "--id",
            sid,
            "--scenario",
            str(scenario_path),
            # With a router every session is its client: all traffic passes the router, whose
            # authentication and access rules then hold for every flow (a direct peer link
            # would bypass them, and peers that route partly through a router and partly
            # directly can miss each other's subscriptions).
            *(["--mode", "client", "--connect", cfg.router] if cfg.router
              else ["--listen", listen, "--connect", hub]),
        ]
        restart = tuple(base + (restart_extra if restart_extra is not None else extra))
        specs.append(ServiceSpec(name, sid, tuple(base + extra), listen, restart))

    if cfg.logger:
        add("logger", "logger0", ["--out", str(out_dir)])
    if cfg.replay:
        add("replay", "replay0", ["--data-dir", str(out_dir / "replay")])
    for i in range(cfg.plants):
        add("plant", f"plant{i}", ["--index", str(i), "--agent-id", f"agent{i}"])
    for i in range(0 if cfg.remote_agents else cfg.plants):
        extra = [
            "--index",
            str(i),
            "--plant-id",
            f"plant{i}",
            "--replay-scope",
            cfg.replay_scope,
            "--checkpoint-dir",
            str(out_dir / "checkpoints" / f"agent{i}"),
            "--checkpoint-every",
            str(cfg.checkpoint_every),
        ]
        add("agent", f"agent{i}", extra, [*extra, "--resume"])
    return RunPlan(run_id, hub, tuple(specs))


def ports_needed(scenario: Scenario) -> int:
    cfg = scenario.services
    agents = 0 if cfg.remote_agents else cfg.plants
    return 1 + int(cfg.logger) + int(cfg.replay) + cfg.plants + agents


def remote_agent_keys(scenario: Scenario) -> tuple[str, ...]:
    """The "agent/<id>" keys of agents that run elsewhere (none unless services.remote_agents)."""
    cfg = scenario.services
    return tuple(f"agent/agent{i}" for i in range(cfg.plants)) if cfg.remote_agents else ()
