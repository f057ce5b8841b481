"""A fleet run: two Husky plants, each with its own learner, one shared replay service.

Proves: with `[services] plants = 2` the supervisor starts plant0/plant1 and agent0/agent1
(agent i commanding only plant i), both pairs run every step, the replay service stores both
learners' transitions, and the summary has per-plant metrics and skipped_foreign counts. With
replay_scope "all" the learners draw from the merged memory; with "own" the pairs stay
independent, so pair 0 of a fleet equals `dqpid sim` of the same scenario to 1e-9.
"""

from __future__ import annotations

from pathlib import Path

import pytest

from dqpid.analysis.report import build_report
from dqpid.inprocess import run_inprocess
from dqpid.schemas.messages import AgentStatus, ReplayStats
from tests.integration.conftest import Launch
from tests.integration.run_harness import SCENARIOS, scenario_variant
from tests.integration.test_determinism import assert_close
from tests.integration.test_scenarios import assert_complete_streams

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]

STEPS = 40


def test_fleet_shares_one_replay_and_scope_own_keeps_pairs_independent(
    launch: Launch, tmp_path: Path
) -> None:
    shared = launch(SCENARIOS / "husky-fleet.toml", "--steps", str(STEPS), "--quiet",
                    name="all")
    own = launch(scenario_variant("husky-fleet", tmp_path / "own.toml", replay_scope="own"),
                 "--steps", str(STEPS), "--quiet", name="own")
    for run in (shared, own):
        assert run.wait(90) == 0, run.stderr()

    for run, scope in ((shared, "all"), (own, "own")):
        sc, rec, summary = run.scenario(), run.recording(), run.summary()
        assert (sc.services.plants, sc.services.replay_scope) == (2, scope)
        assert_complete_streams(rec, sc)
        stats = rec.of_type(ReplayStats)[-1]
        assert set(stats.per_source) == {"agent0", "agent1"}
        assert sum(stats.per_source.values()) == stats.stored > 0
        first = {m.agent_id: m.gains for m in rec.of_type(AgentStatus) if m.step == 0}
        assert first["agent0"] != first["agent1"]  # two learners, two seed streams
        for pid in ("plant0", "plant1"):
            p = summary["plants"][pid]
            cov = p["recording"]
            assert cov["ticks_recorded"] == cov["ticks_expected"] == 10 * STEPS
            assert cov["missing_ticks"] == [] and cov["duplicate_ticks"] == 0
            assert p["command_steps_recorded"] == STEPS
            assert p["skipped_foreign"] == 0  # same plant kind: every transition maps
            assert p["metrics"]["iae"]["v_x"] > 0
        for aid in ("agent0", "agent1"):
            counters = summary["services"][aid]["counters"]
            # scope "own" skips the queries that cannot return a minibatch yet
            assert counters["replay_samples"] + counters["replay_not_needed"] == STEPS
        assert_close(summary["metrics"]["iae"], summary["plants"]["plant0"]["metrics"]["iae"])

    sim = run_inprocess(own.scenario()).summary
    assert_close(own.summary()["metrics"], sim["metrics"], "own.metrics")

    # `dqpid report --plant plant1` draws the second pair and lists both, from the file alone.
    report = build_report(shared.out, plant_id="plant1")
    assert report.out == shared.out / "report-plant1"
    m, summary = report.metrics, shared.summary()
    assert (m["plant_id"], m["agent_id"]) == ("plant1", "agent1")
    assert_close(m["metrics"]["iae"], summary["plants"]["plant1"]["metrics"]["iae"])
    assert m["agent"]["final_gains"] == summary["plants"]["plant1"]["final_gains"]
    assert set(m["plants"]) == {"plant0", "plant1"}
    for pid in ("plant0", "plant1"):
        assert_close(m["plants"][pid]["metrics"], summary["plants"][pid]["metrics"], pid)
    assert report.figures and all(f.stat().st_size > 0 for f in report.figures)
    page = report.html.read_text()
    assert "Tracking metrics (plant1)" in page and "Fleet (2 pairs)" in page

    # Without --plant it draws every pair, each file named with its plant id, and metrics.json
    # holds each pair's full metrics under its id (plant1's as its own report has them).
    fleet = build_report(shared.out)
    assert fleet.out == shared.out / "report"
    names = [f.name for f in fleet.figures]
    assert names == [f"{fig}-{pid}.png" for pid in ("plant0", "plant1")
                     for fig in ("tracking", "gains", "pose", "learning", "tables")]
    assert all(f.stat().st_size > 0 for f in fleet.figures)
    for pid in ("plant0", "plant1"):
        entry = fleet.metrics["plants"][pid]
        assert entry["figures"] == [n for n in names if n.endswith(f"-{pid}.png")]
        for key, value in summary["plants"][pid]["metrics"].items():
            assert_close(entry["metrics"][key], value, f"{pid}.{key}")
    assert_close(fleet.metrics["plants"]["plant1"]["metrics"], m["metrics"], "plant1")
    assert_close(fleet.metrics["plants"]["plant1"]["metrics_raw"], m["metrics_raw"], "raw")
    page = fleet.html.read_text()
    assert "tracking-plant1.png" in page and "metric (filtered)" in page
    assert_close(own.summary()["plants"]["plant0"]["metrics"]["iae"], sim["metrics"]["iae"])
