"""The supervisor's bookkeeping without processes: what it says about restarts and stops.

- A restarted agent's re-synchronisation report replaces its start's "ready" detail and is said
  on the console ("agent0 is back at step 89 from its step-50 checkpoint: ...").
- A stop names the step the agents really stopped at (known only after the stop), and the
  run's final state (pids.json) tells completed, failed and stopped runs apart.
- A service that exits with code 0 while the run goes on is said to have exited too early.
"""

from __future__ import annotations

import logging
import signal
from pathlib import Path

import msgspec
import pytest

from dqpid.schemas.messages import AgentStatus, Lifecycle
from dqpid.schemas.scenario import Scenario, load_scenario, with_overrides
from dqpid.services.supervisor.failures import RunFailed, RunInterrupted
from dqpid.services.supervisor.run import Supervisor
from dqpid.services.supervisor.watch import Watch

REPO = Path(__file__).resolve().parents[3]


def _husky(**services: object) -> Scenario:
    sc = with_overrides(load_scenario(REPO / "scenarios" / "husky.toml"), steps=800)
    return msgspec.structs.replace(sc, services=msgspec.structs.replace(sc.services, **services))


def _status(step: int) -> AgentStatus:
    return AgentStatus(agent_id="agent0", step=step, reward=(), epsilon=(0.1, 0.1),
                       depth=(1, 1), max_depth=(1, 1), tables=(1, 1), centroids=(1, 1),
                       actions=(0, 0), gains=(1.0, 1.0, 1.0, 1.0), t_ns=0)


def _life(state: str, detail: str, service: str = "agent", sid: str = "agent0") -> Lifecycle:
    return Lifecycle(service=service, id=sid, state=state, detail=detail)  # type: ignore[arg-type]


def test_a_rejoin_report_replaces_the_start_it_completes_and_is_said(
    caplog: pytest.LogCaptureFixture,
) -> None:
    watch = Watch()
    watch.on_lifecycle(_life("ready", "fresh"))
    watch.on_lifecycle(_life("ready", "resumed at step 50"))
    with caplog.at_level(logging.WARNING, logger="dqpid.supervisor"):
        watch.on_lifecycle(_life(
            "running", "back at step 89 from its step-50 checkpoint: 39 steps of learning lost"))
        # a link report is no rejoin: it changes nothing and is not repeated here
        watch.on_lifecycle(_life("running", "plant0 back after 1.0 s at step 90 (missed 0)"))
    assert watch.ready_details["agent/agent0"] == [
        "fresh", "back at step 89 from its step-50 checkpoint: 39 steps of learning lost"]
    assert [r.getMessage() for r in caplog.records] == [
        "agent0 is back at step 89 from its step-50 checkpoint: 39 steps of learning lost"]


def test_a_stop_names_the_step_the_agents_stopped_at(tmp_path: Path) -> None:
    sup = Supervisor(_husky(), tmp_path / "out", progress=False)
    sup.watch.last_status["agent0"] = _status(181)  # what it had seen when the signal came
    sup.request_stop(signal.SIGINT)
    exc = sup._interrupted()
    assert str(exc) == "stopped by SIGINT at step 181/800"
    sup.watch.last_status["agent0"] = _status(186)  # the statuses sent until the stop arrived
    assert sup.finish_failure(exc) == "stopped"
    assert str(exc) == sup.error == "stopped by SIGINT at step 186/800"
    assert sup.steps_done() == 186
    early = sup._interrupted("during start-up")  # no step to name: left as it is
    assert sup.finish_failure(early) == "stopped"
    assert sup.error == "stopped by SIGINT during start-up"


def test_the_final_state_tells_finished_failed_and_stopped(tmp_path: Path) -> None:
    sup = Supervisor(_husky(), tmp_path / "out", progress=False)
    assert sup.finish_failure(None) == "finished" and sup.error is None
    assert sup.finish_failure(RunFailed("plant/plant0 hung")) == "failed"
    assert sup.error == "plant/plant0 hung"
    assert sup.finish_failure(RunInterrupted("stopped by SIGTERM", 15)) == "stopped"
    assert sup.finish_failure(OSError("no session")) == "failed"


def test_an_exit_with_code_0_during_the_run_is_called_too_early(tmp_path: Path) -> None:
    sup = Supervisor(_husky(max_restarts=0), tmp_path / "out", progress=False)
    (replay,) = [c for c in sup.children if c.spec.key == "replay/replay0"]
    with pytest.raises(RunFailed) as failed:
        sup._on_exit(replay, 0)
    assert str(failed.value) == (
        "replay/replay0 (pid None) exited with code 0 before the run ended; not restarted "
        "again after 0 restarts (services.max_restarts = 0)")
    with pytest.raises(RunFailed) as killed:
        sup._on_exit(replay, -9)
    assert str(killed.value).startswith("replay/replay0 (pid None) was killed by SIGKILL; not")


def test_a_service_with_another_scenario_is_named_with_its_version_when_that_differs(
    tmp_path: Path,
) -> None:
    from dqpid import __version__

    sup = Supervisor(_husky(), tmp_path / "out", progress=False)
    same = Lifecycle(service="agent", id="agent0", state="ready",
                     scenario_sha256=sup.scenario_sha256, version="0.0.1")
    sup.watch.on_lifecycle(same)
    sup._check_scenarios()  # the same scenario: another version is no reason to fail
    for version, named in ((__version__, False), ("", False), ("0.0.1", True)):
        sup.watch.on_lifecycle(msgspec.structs.replace(same, scenario_sha256="0" * 64,
                                                       version=version))
        with pytest.raises(RunFailed, match="agent/agent0 runs another scenario") as exc:
            sup._check_scenarios()
        assert (f"it runs DQPID 0.0.1, this run {__version__}" in str(exc.value)) == named
        sup.watch.versions.clear()


def test_a_plant_of_ones_own_with_another_scenario_is_told_the_digests_not_versions(
    tmp_path: Path,
) -> None:
    sc = load_scenario(REPO / "scenarios" / "first-order.toml")
    sup = Supervisor(sc, tmp_path / "out", progress=False)
    assert sup.external_plants == {"plant/plant0"}
    other = "ab" * 32
    # The example plant reports its own program's version: no DQPID version to compare.
    sup.watch.on_lifecycle(Lifecycle(service="plant", id="plant0", state="ready",
                                     scenario_sha256=other, version="first_order_plant 1"))
    with pytest.raises(RunFailed) as exc:
        sup._check_scenarios()
    line = str(exc.value)
    assert line.startswith("plant/plant0 runs another scenario than this run's (")
    assert f"its scenario's SHA-256 is {other[:12]}…, this run's {sup.scenario_sha256[:12]}…" \
        in line
    assert "give it a copy of this run folder's scenario.toml" in line
    assert "version" not in line and "\n" not in line


def test_an_agent_that_finds_the_parts_do_not_fit_fails_the_run_unrestarted(
    tmp_path: Path,
) -> None:
    from dqpid.services.runtime import MISMATCH_EXIT

    sup = Supervisor(_husky(), tmp_path / "out", progress=False)  # restart = "on-failure"
    (agent,) = [c for c in sup.children if c.spec.key == "agent/agent0"]
    why = "plant0 sends per-DOF vectors of 2 values (StepResult y); this scenario tunes 1 DOF"
    sup.watch.on_lifecycle(_life("failed", why))
    with pytest.raises(RunFailed) as failed:
        sup._on_exit(agent, MISMATCH_EXIT)
    assert str(failed.value) == f"agent/agent0 stopped the run: {why}"
    assert agent.restarts == 0
    # Its "failed" event not heard yet: the same line from its log.
    sup.watch.failed.clear()
    agent.log_path.parent.mkdir(parents=True, exist_ok=True)
    agent.log_path.write_text(f"2026-12-20 05:00:00,000 agent[agent0 pid 7] ERROR {why}\n")
    with pytest.raises(RunFailed) as from_log:
        sup._on_exit(agent, MISMATCH_EXIT)
    assert str(from_log.value) == f"agent/agent0 stopped the run: {why}"


def test_of_the_silent_services_a_consumer_is_killed_before_its_producers(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
) -> None:
    import time

    sup = Supervisor(_husky(hang_timeout_s=5.0), tmp_path / "out", progress=False)
    now = time.monotonic()
    # A stuck replay holds up the agent's inserts; the agent's last beat happened to come first.
    last_beat = {"agent/agent0": now - 9.0, "replay/replay0": now - 6.0}
    monkeypatch.setattr(sup, "_silent_since", lambda c: last_beat.get(c.spec.key))
    found = sup._longest_silent()
    assert found is not None and found[0].spec.key == "replay/replay0"
    assert found[1].startswith("hung: no heartbeat for 6.0 s")
    last_beat = {"agent/agent0": now - 9.0, "plant/plant0": now - 7.0}  # no consumer: longest
    found = sup._longest_silent()
    assert found is not None and found[0].spec.key == "agent/agent0"
    last_beat = {"logger/logger0": now - 4.0}  # not past the timeout yet
    assert sup._longest_silent() is None


def test_the_progress_line_of_an_autotune_start_counts_the_prefix_in_the_sim_time(
    tmp_path: Path, capsys: pytest.CaptureFixture[str],
) -> None:
    sc = _husky()
    tuned = msgspec.structs.replace(sc, agent=msgspec.structs.replace(
        sc.agent, initial_gains="autotune"))
    for scenario, expected in ((sc, "  step 5/800 (sim time 5 s)  "),
                               (tuned, "  step 5/800 (sim time 85 s; learning time starts at "
                                       "80 s)  ")):
        sup = Supervisor(scenario, tmp_path / scenario.agent.initial_gains, progress=True)
        sup.progress.update({"agent0": _status(5)}, {}, force=True)
        assert capsys.readouterr().out.startswith(expected)
