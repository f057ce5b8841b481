"""The supervisor's plan for N plants: ids, pairing, ports, restart command lines (pure)."""

from __future__ import annotations

from pathlib import Path

import msgspec
import pytest

from dqpid.schemas.scenario import Scenario, ServicesConfig
from dqpid.services.supervisor.plan import build_plan, ports_needed


def fleet(plants: int, **services: object) -> Scenario:
    return Scenario(name="fleet", services=msgspec.convert({"plants": plants, **services},
                                                           ServicesConfig))


def arg(argv: tuple[str, ...], flag: str) -> str:
    return argv[argv.index(flag) + 1]


@pytest.mark.parametrize("plants", [1, 2, 5])
def test_plan_pairs_agent_i_with_plant_i_on_distinct_ports(plants: int) -> None:
    sc = fleet(plants, replay_scope="all")
    n = ports_needed(sc)
    assert n == 3 + 2 * plants  # hub, logger, replay, a plant and an agent per pair
    ports = list(range(7000, 7000 + n))
    plan = build_plan(sc, Path("/r/scenario.toml"), Path("/r"), "run-1", ports)
    assert [s.key for s in plan.services] == (
        ["logger/logger0", "replay/replay0"] + [f"plant/plant{i}" for i in range(plants)]
        + [f"agent/agent{i}" for i in range(plants)])
    assert plan.hub == "tcp/127.0.0.1:7000"
    listens = [s.listen for s in plan.services]
    assert len(set(listens)) == len(listens) and plan.hub not in listens
    for i in range(plants):
        (plant,) = [s for s in plan.of_kind("plant") if s.id == f"plant{i}"]
        (agent,) = [s for s in plan.of_kind("agent") if s.id == f"agent{i}"]
        assert arg(plant.argv, "--agent-id") == f"agent{i}" and arg(plant.argv, "--index") == str(i)
        assert arg(agent.argv, "--plant-id") == f"plant{i}" and arg(agent.argv, "--index") == str(i)
        assert "--replay-scope" not in agent.argv  # the agent reads it from the scenario
        assert arg(agent.argv, "--checkpoint-dir") == f"/r/checkpoints/agent{i}"
        assert "--resume" not in agent.argv and agent.restart_argv[-1] == "--resume"
        assert plant.restart_argv == plant.argv  # (never used: plants are not restarted)
    logger = plan.of_kind("logger")[0]
    for s in plan.services:
        assert arg(s.argv, "--run") == "run-1" and arg(s.argv, "--connect") == plan.hub
        assert arg(s.argv, "--id") == s.id and arg(s.argv, "--listen") == s.listen
        # Every other service links to the logger at once: its start-up is recorded.
        connects = [b for a, b in zip(s.argv, s.argv[1:], strict=False) if a == "--connect"]
        assert connects == ([plan.hub] if s is logger else [plan.hub, logger.listen])


def test_plan_without_logger_and_replay_starts_only_the_pairs() -> None:
    sc = fleet(2, logger=False, replay=False)
    plan = build_plan(sc, Path("s.toml"), Path("o"), "r", list(range(ports_needed(sc))))
    assert ports_needed(sc) == 5
    assert [s.name for s in plan.services] == ["plant", "plant", "agent", "agent"]


def test_an_external_plant_is_not_started_but_waited_for() -> None:
    from dqpid.schemas.plant import PlantConfig
    from dqpid.services.supervisor.plan import external_plant_keys

    sc = Scenario(name="x", plant=PlantConfig(kind="external"),
                  services=ServicesConfig(plants=2))
    plan = build_plan(sc, Path("s.toml"), Path("out"), "r", list(range(7000, 7000 +
                                                                        ports_needed(sc))))
    assert [s.key for s in plan.services] == ["logger/logger0", "replay/replay0",
                                              "agent/agent0", "agent/agent1"]
    assert external_plant_keys(sc) == ("plant/plant0", "plant/plant1")
    assert external_plant_keys(Scenario(name="y")) == ()
