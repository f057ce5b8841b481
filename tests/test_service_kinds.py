"""The table of service kinds is the one source: modules, topics, the plan, access and compose."""

from __future__ import annotations

import importlib
import importlib.util
import tomllib
from pathlib import Path

import msgspec
import pytest

from dqpid import service_kinds, topics
from dqpid.bus.access import access_control_rules
from dqpid.schemas.scenario import ServicesConfig, load_scenario
from dqpid.service_kinds import AGENT, KINDS, SUPERVISOR_PUBLISHES
from dqpid.services.supervisor.compose import profile_services
from dqpid.services.supervisor.plan import KIND_ARGS, build_plan, instance_count, ports_needed

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("kind", KINDS, ids=lambda k: k.name)
def test_every_kind_has_a_service_module_with_main(kind: service_kinds.ServiceKind) -> None:
    module = importlib.import_module(kind.module + ".service")
    assert callable(module.main)
    assert importlib.util.find_spec(kind.module + ".__main__") is not None  # python -m
    packages = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert kind.module in packages["packages"]


def test_each_kind_publishes_exactly_its_rows_of_the_topic_table() -> None:
    pubsub = [s for s in topics.TOPICS if s.kind == "pubsub"]
    for kind in KINDS:
        assert [s for s in pubsub if s.publisher == kind.name] == list(kind.publishes), kind.name
        for spec in kind.subscribes:
            queried = spec.kind == "query" and spec.publisher == kind.name
            subscribers = [p.strip() for p in spec.subscribers.split(",")]
            assert queried or kind.name in subscribers or subscribers == ["all"], spec.key
        for spec in kind.answers:
            assert spec.kind == "query" and kind.name in spec.subscribers, spec.key
    assert [s for s in pubsub if s.publisher == "supervisor"] == list(SUPERVISOR_PUBLISHES)
    assert {s.publisher for s in pubsub} <= {*service_kinds.SERVICE_KINDS, "supervisor", "any"}


def test_the_plan_starts_the_tables_kinds_in_its_order_with_its_restart_arguments() -> None:
    scenario = load_scenario(ROOT / "scenarios" / "husky.toml")
    scenario = msgspec.structs.replace(scenario, services=ServicesConfig(plants=2))
    ports = list(range(7000, 7000 + ports_needed(scenario)))
    plan = build_plan(scenario, Path("/r/scenario.toml"), Path("/r"), "run-1", ports)
    planned = [k for k in KINDS if k.instances != "apart"]
    assert set(KIND_ARGS) == {k.name for k in planned}
    assert [s.name for s in plan.services] == [
        k.name for k in planned for _ in range(instance_count(k, scenario))]
    assert [k.name for k in KINDS if instance_count(k, scenario) == 0] == ["live", "router"]
    live = msgspec.structs.replace(scenario, services=ServicesConfig(plants=2, live="8765"))
    assert [s.name for s in build_plan(live, Path("/r/scenario.toml"), Path("/r"), "run-1",
                                       list(range(7000, 7000 + ports_needed(live)))).services
            ][:2] == ["logger", "live"]
    for spec in plan.services:
        kind = service_kinds.kind(spec.name)
        assert spec.argv[1:3] == ("-m", kind.module)
        assert spec.restart_argv == spec.argv + kind.restart_args
    assert {"logger", "live", "replay", "agent"} == service_kinds.RESTARTABLE  # never the plant
    assert {"logger", "live", "replay"} == service_kinds.CONSUMERS


def test_access_rules_let_each_kind_publish_what_the_table_says() -> None:
    acl = access_control_rules({"learner": "agent0"}, ["svc"], supervisors=["boss"], run="r1")
    rules = {r["id"]: r["key_exprs"] for r in acl["rules"]}
    others = [k for k in KINDS if k is not AGENT]
    published = {topics.wildcard(s, run="r1") for k in others for s in k.publishes}
    per_kind = {topics.wildcard(s, run="r1", service=k.name)
                for s in (topics.LIFECYCLE, topics.HEARTBEAT) for k in others}
    assert set(rules["dqpid-publish"]) == published | per_kind
    assert set(rules["dqpid-answer"]) == {topics.wildcard(s, run="r1")
                                          for k in others for s in k.answers}
    assert set(rules["dqpid-alive"]) == {topics.wildcard(topics.ALIVE, run="r1", service=k.name)
                                         for k in others}
    agent_keys = {topics.wildcard(s, run="r1", agent="agent0") for s in AGENT.publishes}
    assert agent_keys <= set(rules["dqpid-agent-0"])
    assert set(rules["dqpid-supervise"]) == {topics.wildcard(s, run="r1")
                                             for s in SUPERVISOR_PUBLISHES}


def test_compose_runs_a_known_kind_in_every_service_container() -> None:
    scenario = load_scenario(ROOT / "scenarios" / "husky.toml")
    services = profile_services("p", scenario)
    kinds = [body["command"][1] for body in services.values()
             if body["command"][0] == "service"]
    assert kinds == ["router", *(k.name for k in KINDS if instance_count(k, scenario))]
    assert set(kinds) <= set(service_kinds.SERVICE_KINDS)
