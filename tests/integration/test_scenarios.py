"""Every shipped scenario, end to end through `dqpid run` with a small step budget.

Proves: each scenario's services start, run the steps in lockstep and stop with exit code 0;
the MCAP has a schema for every channel and holds every message (ticks_per_step x steps
PlantStates per plant, steps GainCommands per agent, steps + 1 StepResults and AgentStatuses,
a pose per state; nothing dropped, undecodable or lost); summary.json has the keys of
`dqpid sim`'s summary plus each service's exit code and restarts, the messages per topic and
the rejects by reason.
"""

from __future__ import annotations

import json
from collections import Counter
from pathlib import Path

import pytest
from mcap.reader import make_reader

from dqpid.analysis.recording import RunRecording
from dqpid.inprocess import run_inprocess
from dqpid.schemas.messages import AgentStatus, GainCommand, Lifecycle, PlantState, StepResult
from dqpid.schemas.scenario import Scenario
from tests.integration.conftest import Launch
from tests.integration.run_harness import SCENARIOS, relative_topic

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]

STEPS = 12
SHIPPED = ("husky", "husky-fast-turn", "husky-schedule", "quadrotor", "quadrotor-schedule",
           "husky-fleet", "husky-adapt", "quadrotor-adapt", "husky-demo",
           "quadrotor-3dof")
# Scenarios whose plant joins from elsewhere: tests/integration/test_external_plant.py.
EXTERNAL_PLANT = ("first-order",)


def test_every_shipped_scenario_is_covered() -> None:
    assert sorted(p.stem for p in SCENARIOS.glob("*.toml")) == sorted(SHIPPED + EXTERNAL_PLANT)


def assert_every_channel_has_a_schema(path: Path) -> int:
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None, f"{path} has no summary section"
    for ch in summary.channels.values():
        schema = summary.schemas.get(ch.schema_id)
        assert schema is not None, f"channel {ch.topic} has no schema"
        assert schema.encoding == "jsonschema" and ch.message_encoding == "json", ch.topic
        assert json.loads(schema.data)["type"] == "object", ch.topic
    return len(summary.channels)


def assert_complete_streams(rec: RunRecording, sc: Scenario) -> None:
    """Every tick, step, command and status of every plant/agent pair, each exactly once."""
    tps, steps = sc.timing.ticks_per_step, sc.steps
    by_type: dict[type, Counter[tuple[str, int]]] = {t: Counter() for t in
                                                     (PlantState, StepResult, GainCommand,
                                                      AgentStatus)}
    for r in rec.records:
        m = r.message
        if isinstance(m, PlantState):
            by_type[PlantState][m.plant_id, m.tick] += 1
        elif isinstance(m, StepResult):
            by_type[StepResult][m.plant_id, m.step] += 1
        elif isinstance(m, GainCommand):
            assert m.plant_id == m.agent_id.replace("agent", "plant"), m  # agent i -> plant i
            by_type[GainCommand][m.agent_id, m.step] += 1
        elif isinstance(m, AgentStatus):
            by_type[AgentStatus][m.agent_id, m.step] += 1
    for i in range(sc.services.plants):
        plant, agent = f"plant{i}", f"agent{i}"
        expect = {
            PlantState: {(plant, t): 1 for t in range(tps * steps)},
            StepResult: {(plant, k): 1 for k in range(steps + 1)},
            GainCommand: {(agent, k): 1 for k in range(steps)},
            AgentStatus: {(agent, k): 1 for k in range(steps + 1)},
        }
        for cls, want in expect.items():
            got = {k: n for k, n in by_type[cls].items() if k[0] in (plant, agent)}
            assert got == want, f"{cls.__name__} of {plant}/{agent}"
        poses = rec.counts.get(f"dqpid/{rec.metadata.run_id}/plant/{plant}/pose", 0)
        assert poses == tps * steps


@pytest.mark.parametrize("name", SHIPPED)
def test_scenario_runs_end_to_end(name: str, launch: Launch) -> None:
    run = launch(SCENARIOS / f"{name}.toml", "--steps", str(STEPS))
    code = run.wait(90)
    assert code == 0, run.stderr()
    sc, rec, summary = run.scenario(), run.recording(), run.summary()
    assert sc.steps == STEPS and sc.name == name

    channels = assert_every_channel_has_a_schema(run.out / "run.mcap")
    assert channels == len(rec.counts)
    assert rec.complete and rec.lost_bytes == 0
    assert rec.dropped == {} and rec.undecodable == {} and rec.unknown_topics == ()
    assert rec.recorder_counts == rec.counts  # what the logger wrote is what reads back
    assert_complete_streams(rec, sc)

    sim = run_inprocess(sc).summary
    assert set(sim) <= set(summary), set(sim) - set(summary)
    assert summary["recording"]["messages_per_topic"] == rec.counts
    assert summary["failed"] is None and summary["rejected"] == {}
    ids = [f"plant{i}" for i in range(sc.services.plants)]
    ids += [f"agent{i}" for i in range(sc.services.plants)]
    assert set(summary["services"]) == {"logger0", "replay0", *ids}
    for sid, svc in summary["services"].items():
        assert (svc["exit_code"], svc["restarts"], svc["rejected"]) == (0, 0, {}), sid
    logger = summary["services"]["logger0"]["counters"]
    assert logger["written"] == sum(rec.counts.values()) and logger["dropped"] == 0
    for topic, n in rec.counts.items():
        assert logger.get(f"written:{relative_topic(topic)}") == n, topic
    assert set(summary["plants"]) == {f"plant{i}" for i in range(sc.services.plants)}
    for p in summary["plants"].values():
        assert p["recording"]["missing_ticks"] == [] and p["recording"]["duplicate_ticks"] == 0
    # The whole run is recorded, its start-up too: the logger was subscribed before any other
    # service started, and every service linked to it as its session opened.
    states = {(m.service, m.id, m.state) for m in rec.of_type(Lifecycle)}
    for sid, svc in summary["services"].items():
        # (The logger's own "stopped" follows the end of its recording.)
        for state in ("starting", "ready") + (("stopped",) if sid != "logger0" else ()):
            assert (svc["kind"], sid, state) in states, (sid, state)
    assert run.stdout().strip().splitlines()[-1].startswith("wrote ")


def test_the_demo_prints_its_iae_against_its_initial_gains_held_fixed(launch: Launch) -> None:
    run = launch(SCENARIOS / "husky-demo.toml", "--steps", "40", "--against", "fixed-initial")
    assert run.wait(90) == 0, run.stderr()
    against = run.summary()["against"]
    fixed = run_inprocess(run.scenario(), baseline="fixed-initial").summary["metrics"]["iae"]
    assert against["baseline"] == "fixed-initial"
    assert against["baseline_iae"] == {d: fixed[d] for d in ("v_x", "w_z")}
    assert against["iae"] == {d: run.summary()["metrics"]["iae"][d] for d in ("v_x", "w_z")}
    out = run.stdout()
    assert "against fixed-initial" in out
    ratio = next(line for line in out.splitlines() if line.strip().startswith("ratio"))
    assert ratio.split()[1:] == [f"{against['ratio'][d]:.2f}x" for d in ("v_x", "w_z")]
