"""The supervisor's plan with `[services] remote_agents` and `router` (pure, no processes)."""

from __future__ import annotations

from pathlib import Path

from dqpid.schemas.scenario import scenario_from_dict
from dqpid.services.supervisor.plan import build_plan, ports_needed, remote_agent_keys

ROUTER = "tcp/198.18.1.1:7447"


def test_remote_agents_are_not_started_and_everyone_connects_to_the_router() -> None:
    sc = scenario_from_dict({"name": "x", "services": {
        "plants": 2, "remote_agents": True, "router": ROUTER}})
    assert ports_needed(sc) == 1 + 1 + 1 + 2  # hub, logger, replay, two plants
    plan = build_plan(sc, Path("s.toml"), Path("out"), "r1", list(range(9000, 9005)))
    assert [s.key for s in plan.services] == ["logger/logger0", "replay/replay0",
                                              "plant/plant0", "plant/plant1"]
    for spec in plan.services:
        connects = [spec.argv[i + 1] for i, a in enumerate(spec.argv) if a == "--connect"]
        assert connects == [ROUTER]  # a client of the router only: every flow passes its rules
        assert spec.argv[spec.argv.index("--mode") + 1] == "client"
        assert "--listen" not in spec.argv
    assert remote_agent_keys(sc) == ("agent/agent0", "agent/agent1")


def test_without_the_keys_the_plan_is_unchanged() -> None:
    sc = scenario_from_dict({"name": "x"})
    plan = build_plan(sc, Path("s.toml"), Path("out"), "r1", list(range(9000, 9005)))
    assert [s.key for s in plan.services][-1] == "agent/agent0"
    # each connects to the hub, and every service after the logger to the logger as well
    connects = {spec.key: spec.argv.count("--connect") for spec in plan.services}
    assert connects == {spec.key: 1 if spec.name == "logger" else 2 for spec in plan.services}
    assert remote_agent_keys(sc) == ()
