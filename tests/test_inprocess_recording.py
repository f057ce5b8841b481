"""`dqpid sim --record`: what the services would publish, in the documented alignment."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from dqpid.analysis.from_recording import scenario_of
from dqpid.analysis.recording import RunRecording, read_run
from dqpid.analysis.report import build_report
from dqpid.inprocess import InprocessResult
from dqpid.inprocess_recording import record_inprocess
from dqpid.schemas.messages import AgentStatus, GainCommand, PlantState, RunMetadata, StepResult
from tests.analysis.recordings import refining_scenario, scenario

STEPS = 40


@pytest.fixture(scope="module")
def recorded(tmp_path_factory: pytest.TempPathFactory) -> tuple[RunRecording, InprocessResult]:
    path = tmp_path_factory.mktemp("sim") / "run.mcap"
    result = record_inprocess(refining_scenario(STEPS), path)  # refinement events are exercised
    return read_run(path), result


def test_message_types_and_counts(recorded: tuple[RunRecording, InprocessResult]) -> None:
    rec, _ = recorded
    assert rec.complete and rec.dropped == {}
    assert rec.counts == {
        "dqpid/sim/meta": 1, "dqpid/sim/plant/plant0/state": STEPS * 10,
        "dqpid/sim/plant/plant0/pose": STEPS * 10, "dqpid/sim/plant/plant0/step": STEPS + 1,
        "dqpid/sim/agent/agent0/gains": STEPS, "dqpid/sim/agent/agent0/status": STEPS + 1,
    }
    assert [m.tick for m in rec.of_type(PlantState)] == list(range(STEPS * 10))
    assert [m.step for m in rec.of_type(StepResult)] == list(range(STEPS + 1))
    assert [m.step for m in rec.of_type(AgentStatus)] == list(range(STEPS + 1))
    meta = rec.of_type(RunMetadata)[0]
    assert meta == rec.metadata and meta.run_id == "sim" and meta.seed == 1234


def test_recorded_scenario_is_the_effective_one(
    recorded: tuple[RunRecording, InprocessResult],
) -> None:
    rec, _ = recorded
    sc = scenario_of(rec)
    assert sc == refining_scenario(STEPS)  # with its --steps, --preset and agent overrides


def test_status_alignment_matches_the_in_process_trace(
    recorded: tuple[RunRecording, InprocessResult],
) -> None:
    rec, result = recorded
    arrays = result.trace.arrays()
    status = rec.of_type(AgentStatus)
    commands = rec.of_type(GainCommand)
    states = rec.of_type(PlantState)
    for k in range(STEPS):
        ticks = slice(k * 10, (k + 1) * 10)
        # Status k: chosen with step k's gains, from the tables of step k's depth.
        assert status[k].gains == commands[k].gains == states[k * 10].gains
        assert max(status[k].depth) == arrays["depth"][ticks][0]
        # Status k + 1 carries the reward of step k (learned before choosing step k + 1).
        assert list(status[k + 1].reward) == pytest.approx(arrays["reward"][k].tolist())
        assert sum(status[k + 1].tables) == arrays["tables"][k]
    assert status[0].reward == ()


def test_refinement_events_name_every_new_table_once(
    recorded: tuple[RunRecording, InprocessResult],
) -> None:
    rec, result = recorded
    assert result.agent is not None
    events = [(r.learner, r.child) for s in rec.of_type(AgentStatus) for r in s.refinements]
    assert events, "the scenario was chosen to refine"
    expected = [(i, t.id) for i, sub in enumerate(result.agent.subs) for t in sub.tree.tables[1:]]
    assert sorted(events) == sorted(expected)
    for s in rec.of_type(AgentStatus):
        for r in s.refinements:
            table = result.agent.subs[r.learner].tree.tables[r.child]
            assert (r.depth, r.parent) == (table.depth, table.parent)
            assert np.allclose(r.centre, table.centre)


def test_report_lists_the_refinements_as_zooms(
    recorded: tuple[RunRecording, InprocessResult],
) -> None:
    rec, result = recorded
    assert result.agent is not None
    report = build_report(rec.parts[0])
    events = report.metrics["refinements"]
    tables = result.agent.subs[0].tree.tables
    # Every table of this run is one level deeper than its parent: all zooms.
    assert [(e["child"], e["depth"], e["kind"]) for e in events] == [
        (t.id, t.depth, "zoom") for t in tables[1:]]
    assert [e["depth"] for e in events] == sorted(e["depth"] for e in events)
    depth_reached = report.metrics["agent"]["depth_reached_s"]
    for e in events:  # the new table is current from the next step: its first tick ends 0.1 s on
        assert depth_reached[str(e["depth"])] == pytest.approx(e["t_s"] + 0.1)


def test_fixed_gain_baseline_records_the_plant_only_and_reports(tmp_path: Path) -> None:
    sc = scenario("husky", 5)
    record_inprocess(sc, tmp_path / "run.mcap", baseline="fixed-initial")
    rec = read_run(tmp_path / "run.mcap")
    assert "dqpid/sim/agent/agent0/status" not in rec.counts
    assert rec.counts["dqpid/sim/plant/plant0/state"] == 50
    report = build_report(tmp_path)
    assert all(p.stat().st_size > 10_000 for p in report.figures)
    assert report.metrics["refinements"] == []
