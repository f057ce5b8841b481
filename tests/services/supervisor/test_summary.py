"""The run summary's own parts: rejects summed by reason, the lines `dqpid run` prints."""

from __future__ import annotations

from pathlib import Path

from dqpid.services.supervisor.summary import final_line, merged_rejects, report_lines


def test_rejects_are_summed_by_reason_over_services() -> None:
    services = {"plant0": {"rejected": {"malformed": 2, "wrong_plant": 1}},
                "agent0": {"rejected": {"malformed": 3}}, "logger0": {}}
    assert merged_rejects(services) == {"malformed": 5, "wrong_plant": 1}


def test_failure_and_stop_end_with_one_line_naming_the_cause(tmp_path: Path) -> None:
    out = tmp_path / "x"
    stopped = {"failed": "stopped by SIGTERM at step 5/10"}
    assert final_line(stopped, out, 143) == (
        "dqpid run: STOPPED: stopped by SIGTERM at step 5/10 (no recording; exit code 143)")
    failed = {"failed": "plant/plant0 (pid 7) was killed by SIGKILL", "recording": {}}
    assert final_line(failed, out, 1) == (
        "dqpid run: FAILED: plant/plant0 (pid 7) was killed by SIGKILL (exit code 1; recording "
        "finished)")
    (out / "logs").mkdir(parents=True)
    (out / "checkpoints" / "agent0").mkdir(parents=True)
    (out / "checkpoints" / "agent0" / "agent0-00000020.npz").write_bytes(b"")
    assert final_line(failed, out, 1) == (
        "dqpid run: FAILED: plant/plant0 (pid 7) was killed by SIGKILL (exit code 1; recording "
        f"finished, checkpoints finished; logs in {out / 'logs'})")
    (out / "run.mcap").write_bytes(b"")  # the run failed before its first step was recorded
    assert "(exit code 1; recording kept, without a complete learning step, checkpoints" in (
        final_line({"failed": "services not ready"}, out, 1))


def test_report_lines_list_services_fleet_pairs_and_parts() -> None:
    summary = {
        "services": {"plant0": {"exit_code": 0, "restarts": 0},
                     "agent0": {"exit_code": 0, "restarts": 1}},
        "plants": {f"plant{i}": {"agent": f"agent{i}", "skipped_foreign": 3 * i,
                                 "metrics": {"iae": {"v_x": 1.0 + i, "w_z": 2.0}}}
                   for i in range(2)},
        "recording": {"parts": ["a", "b"], "messages_per_topic": {"t": 5, "u": 6},
                      "dropped": {"wrong_type": 1}},
        "rejected": {"malformed": 4},
    }
    assert report_lines(summary, Path("o")) == [
        "  services: plant0 exit 0 restarts 0, agent0 exit 0 restarts 1",
        "  plant0/agent0: IAE v_x 1.0000 w_z 2.0000, skipped foreign 0",
        "  plant1/agent1: IAE v_x 2.0000 w_z 2.0000, skipped foreign 3",
        "  recorded 11 messages in 2 parts, dropped 1, rejected 4",
        "wrote o/summary.json and o/run.mcap",
    ]
