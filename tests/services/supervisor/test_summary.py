"""The run summary's own parts: rejects summed by reason, the lines `dqpid run` prints, each
service's starts (readable words, what a restarted agent's start came to)."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace
from typing import Any

from dqpid.schemas.messages import Lifecycle
from dqpid.services.supervisor.summary import (
    coverage_lines,
    exits_text,
    final_line,
    merged_rejects,
    outcome_line,
    report_lines,
    services_report,
)
from dqpid.services.supervisor.watch import Watch


def test_rejects_are_summed_by_reason_over_services() -> None:
    services = {"plant0": {"rejected": {"malformed": 2, "wrong_plant": 1}},
                "agent0": {"rejected": {"malformed": 3}}, "logger0": {}}
    assert merged_rejects(services) == {"malformed": 5, "wrong_plant": 1}


def test_failure_and_stop_end_with_one_line_naming_the_cause(tmp_path: Path) -> None:
    out = tmp_path / "x"
    stopped = {"failed": "stopped by SIGTERM at step 5/10"}
    assert final_line(stopped, out, 143) == (
        "dqpid run: STOPPED by SIGTERM at step 5/10 (no recording; exit code 143)")
    failed = {"failed": "plant/plant0 (pid 7) was killed by SIGKILL", "recording": {}}
    assert final_line(failed, out, 1) == (
        "dqpid run: FAILED: plant/plant0 (pid 7) was killed by SIGKILL (exit code 1; recording "
        "finished)")
    assert final_line({**failed, "steps_done": 231, "steps": 800}, out, 1) == (
        "dqpid run: FAILED: plant/plant0 (pid 7) was killed by SIGKILL (exit code 1; 231 of 800 "
        "steps done; recording finished)")
    (out / "logs").mkdir(parents=True)
    (out / "checkpoints" / "agent0").mkdir(parents=True)
    (out / "checkpoints" / "agent0" / "agent0-00000020.npz").write_bytes(b"")
    assert final_line(failed, out, 1) == (
        "dqpid run: FAILED: plant/plant0 (pid 7) was killed by SIGKILL (exit code 1; recording "
        f"finished, checkpoints finished; logs in {out / 'logs'})")
    (out / "run.mcap").write_bytes(b"")  # the run failed before its first step was recorded
    assert "(exit code 1; recording kept, without a complete learning step, checkpoints" in (
        final_line({"failed": "services not ready"}, out, 1))


def test_the_first_line_says_how_far_a_run_that_did_not_complete_got() -> None:
    assert outcome_line("stopped by SIGINT at step 231/800", 231, 800, 130) == (
        "dqpid run: STOPPED by SIGINT after 231 of 800 steps")
    assert outcome_line("plant/plant0 (pid 7) was killed by SIGKILL", 231, 800, 1) == (
        "dqpid run: FAILED after 231 of 800 steps: plant/plant0 (pid 7) was killed by SIGKILL")


def test_report_lines_list_services_fleet_pairs_and_parts(tmp_path: Path) -> None:
    (tmp_path / "summary.json").write_text("{}")
    hole = {"ticks_expected": 3000, "ticks_recorded": 1930, "missing_ticks": [[940, 2009]],
            "duplicate_ticks": 0}
    whole = {"ticks_expected": 3000, "ticks_recorded": 3000, "missing_ticks": [],
             "duplicate_ticks": 0}
    summary = {
        "services": {"plant0": {"exit_code": 0, "restarts": 0, "exit_codes": [0],
                                "rejected": {"duplicate_step": 1}},
                     "agent0": {"exit_code": 0, "restarts": 1, "exit_codes": [-9, 0],
                                "rejected": {"old_step": 2, "wrong_run": 1}},
                     "replay0": {"exit_code": -15, "restarts": 0, "exit_codes": [-15],
                                 "hung": 1}},
        "plants": {f"plant{i}": {"agent": f"agent{i}", "skipped_foreign": 3 * i,
                                 "metrics": {"iae": {"v_x": 1.0 + i, "w_z": 2.0}},
                                 "recording": (whole, hole)[i]}
                   for i in range(2)},
        "recording": {"parts": ["a", "b"], "messages_per_topic": {"t": 5, "u": 6},
                      "dropped": {"wrong_type": 1},
                      "recovered": [{"path": "a", "messages": 5, "lost_bytes": 17}]},
        "rejected": {"duplicate_step": 1, "old_step": 2, "wrong_run": 1},
    }
    assert report_lines(summary, tmp_path) == [
        "  services: plant0 exit 0 restarts 0; agent0 exits -9 (SIGKILL), 0 restarts 1; "
        "replay0 exit -15 (SIGTERM) restarts 0 (hung 1)",
        "  plant0/agent0: IAE v_x 1.0000 m w_z 2.0000 rad, 0 replayed transitions of other "
        "learners it could not map",
        "  plant1/agent1: IAE v_x 2.0000 m w_z 2.0000 rad, 3 replayed transitions of other "
        "learners it could not map",
        "  recorded 11 messages in 2 parts, dropped 1, rejected 4 (plant0 duplicate_step 1, "
        "agent0 old_step 2, agent0 wrong_run 1)",
        "  recording of plant1: 1070 of 3000 ticks missing (ticks 940–2009)",
        "  recovered a: its logger did not finish it; rewritten as a complete MCAP with 5 "
        "messages (17 bytes after its last intact record were lost)",
        f"wrote {tmp_path / 'summary.json'} and {tmp_path / 'run.mcap'}",
    ]


def test_starts_are_readable_and_say_what_a_restarted_agent_came_to() -> None:
    watch = Watch()
    for service, sid, state, detail in (
        ("plant", "plant0", "ready", ""),
        ("agent", "agent0", "ready", "fresh"),
        ("agent", "agent0", "ready", "fresh (no checkpoint yet)"),
        ("agent", "agent0", "running", "back at step 18 as a fresh learner (no checkpoint yet): "
                                       "18 steps of learning lost"),
        ("agent", "agent0", "ready", "resumed at step 50"),
        ("agent", "agent0", "running", "back at step 89 from its step-50 checkpoint: 39 steps of "
                                       "learning lost"),
        ("agent", "agent0", "ready", "resumed at step 100"),  # its re-sync never reported
    ):
        watch.on_lifecycle(Lifecycle(service=service, id=sid, state=state, detail=detail))

    def child(kind: str, sid: str) -> Any:
        return SimpleNamespace(spec=SimpleNamespace(name=kind, id=sid, key=f"{kind}/{sid}"),
                               last_exit=0, exit_codes=[0], restarts=0, pid=1, pids=[1])

    sup = SimpleNamespace(watch=watch, hung={}, remote_agents=set(), external_plants=set(),
                          remote_rejoins={},
                          children=[child("plant", "plant0"), child("agent", "agent0")],
                          final_reports=lambda: {})
    services = services_report(sup)  # type: ignore[arg-type]
    assert services["plant0"]["starts"] == ["fresh"]
    agent = services["agent0"]
    assert agent["starts"] == [
        "fresh",
        "back at step 18 as a fresh learner (no checkpoint yet): 18 steps of learning lost",
        "back at step 89 from its step-50 checkpoint: 39 steps of learning lost",
        "resumed at step 100"]
    assert (agent["resumed_at"], agent["learning_lost"]) == ([50, 100], [18, 39])


def test_a_gated_live_view_says_how_many_viewers_it_admitted_and_refused(tmp_path: Path) -> None:
    service = {"exit_code": 0, "exit_codes": [0], "restarts": 0}
    summary: dict[str, Any] = {"services": {
        "live0": {**service, "counters": {"served": 9, "viewers_admitted": 1,
                                          "viewers_refused:wrong_token": 1,
                                          "viewers_refused:no_token": 2}},
        "plant0": {**service, "counters": {}}}}
    assert report_lines(summary, tmp_path)[1:] == [
        "  live view live0: 1 viewers admitted, 3 refused (no_token 2, wrong_token 1)"]
    del summary["services"]["live0"]["counters"]["viewers_admitted"]  # loopback: no gate
    assert report_lines(summary, tmp_path)[1:] == []


def test_exits_say_each_process_and_never_none() -> None:
    assert exits_text([0], 0) == "exit 0"
    assert exits_text([-9, 0], 0) == "exits -9 (SIGKILL), 0"
    assert exits_text([], None) == "no exit code"  # never started here (or started elsewhere)


def test_a_step_the_stop_cut_off_is_said_as_such_not_as_missing_ticks() -> None:
    cut = {"ticks_expected": 508, "ticks_recorded": 508, "missing_ticks": [],
           "duplicate_ticks": 0, "cut_step_ticks": 8}
    whole = {**cut, "ticks_expected": 500, "ticks_recorded": 500, "cut_step_ticks": 0}
    assert coverage_lines({"plants": {"plant0": {"recording": whole}}}) == []
    assert coverage_lines({"plants": {"plant0": {"recording": cut}}}) == [
        "  recording: all 508 ticks recorded; the last 8 ran in a step cut off before its end "
        "(none lost: the rest never ran; not in the metrics)"]


def test_a_part_recovered_in_place_names_its_torn_original() -> None:
    summary = {"recording": {"recovered": [{"path": "d/run.mcap", "messages": 5,
                                            "lost_bytes": 17, "torn_copy": "d/run.mcap.torn"}]}}
    assert coverage_lines(summary) == [
        "  recovered d/run.mcap: its logger did not finish it; rewritten as a complete MCAP with "
        "5 messages (17 bytes after its last intact record were lost; the torn original is kept "
        "as d/run.mcap.torn)"]
