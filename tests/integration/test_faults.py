"""Faults during a supervised run: kill -9 of each service, SIGTERM to `dqpid run`.

Each test starts a real `dqpid run` (lockstep Husky), waits on the bus until the learner has
reached a given step, then signals one process by its pid from DIR/pids.json:

- agent (SIGKILL): restarted with --resume, continues from its newest checkpoint, re-synchronises
  with the plant; the run completes with every tick recorded once; restarts == 1. The console
  and summary say where it is back and how many steps of learning were lost, both exits, and
  which service rejected what (the plant's duplicate step after the resume).
- replay (SIGKILL): the agent keeps controlling (every tick still runs; samples that found no
  replay are counted as replay_skipped), the restarted replay recovers at least what it had
  reported persisted and says so (summary services.replay0.recovered, ReplayStats.recovered).
- logger (SIGKILL): run.mcap stays readable up to its last flush; the restarted logger continues
  the same run in run.part1.mcap; read_run and the summary read both parts in order.
- plant (SIGKILL): the run fails at once with one line naming the plant, exit code 1; every
  other process stops; the recording is finished and readable.
- `dqpid run` (SIGTERM): every child stops cleanly (exit 0), the recording is finished, the
  agent's checkpoint written; exit code 143 within the timeout; the stop line names the step
  the agent really stopped at, said first too; pids.json ends "stopped".
- `dqpid run` (SIGKILL): it cannot stop its children, so each notices on its own that its
  supervisor is gone and stops as on SIGTERM: no process left, the recording finished.
- replay (SIGSTOP, a hung loop): its heartbeats stop; after services.hang_timeout_s the
  supervisor kills and restarts it (summary hung == 1) and the run completes.
- plant (SIGSTOP): the same detection fails the run at once with one line saying it hung,
  long before the learning-step timeout.

Each test prints a FIGURES line (run pytest -s to see them; docs/reliability.md quotes them).
"""

from __future__ import annotations

import json
import os
import re
import signal
import time
from collections.abc import Callable
from pathlib import Path
from typing import TypeVar

import pytest
from mcap.reader import make_reader

from dqpid import topics
from dqpid.analysis.coverage import missing_ranges
from dqpid.analysis.recording import read_run
from dqpid.bus import Subscription
from dqpid.cli import main
from dqpid.errors import RecordingError
from dqpid.recovery import is_complete
from dqpid.schemas.messages import (
    AgentStatus,
    GainCommand,
    Heartbeat,
    PlantState,
    ReplayStats,
)
from dqpid.schemas.scenario import load_scenario, scenario_to_toml, with_overrides
from dqpid.service_kinds import LOGGER, LOGGER_DRAIN_MAX_S
from tests.integration.conftest import Launch
from tests.integration.run_harness import (
    SCENARIOS,
    BusProbe,
    DqpidRun,
    alive,
    bus_probe,
    scenario_variant,
)

pytestmark = [pytest.mark.integration, pytest.mark.timeout(150)]
TPS = 10  # ticks per learning step in husky.toml
T = TypeVar("T")


def husky(tmp_path: Path, steps: int, **services: object) -> Path:
    return scenario_variant("husky", tmp_path / "husky.toml", steps=steps, **services)


def ticks_of(run: DqpidRun) -> list[int]:
    return [m.tick for m in run.recording().of_type(PlantState)]


def assert_nothing_left(run: DqpidRun) -> None:
    assert run.live_pids() == [], f"still alive after dqpid run exited: {run.live_pids()}"


def wait_for(what: str, check: Callable[[], T | None], timeout_s: float, run: DqpidRun,
             probe: BusProbe | None = None) -> T:
    """Poll `check` until it returns something truthy (failing if the run ends first)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if probe is not None:
            probe.poll()
        value = check()
        if value is not None:
            return value
        if run.popen.poll() is not None:
            pytest.fail(f"the run ended before {what}:\n{run.stderr()}")
        time.sleep(0.02)
    pytest.fail(f"no {what} within {timeout_s} s:\n{run.stderr()}")


def test_killed_agent_resumes_from_its_checkpoint_and_the_run_completes(
    launch: Launch, tmp_path: Path
) -> None:
    steps = 300
    # An earlier run in the same folder: its newest checkpoint must not be the one resumed.
    earlier = tmp_path / "run"
    (earlier / "checkpoints" / "agent0").mkdir(parents=True)
    (earlier / "checkpoints" / "agent0" / "agent0-00000400.npz").write_bytes(b"earlier run")
    (earlier / "logs").mkdir()
    (earlier / "logs" / "agent-agent0.log").write_text("EARLIER RUN\n")
    run = launch(husky(tmp_path, steps, checkpoint_every=20), "--quiet")
    with bus_probe(run) as probe:
        seen = probe.wait_step("agent0", 70, run)
        victim = run.service_pid("agent0")
        os.kill(victim, signal.SIGKILL)
    assert run.wait(120) == 0, run.stderr()
    assert_nothing_left(run)
    svc = run.summary()["services"]["agent0"]
    assert (svc["restarts"], svc["exit_codes"], svc["pids"][0]) == (1, [-9, 0], victim)
    (resumed,) = svc["resumed_at"]
    assert 60 <= resumed < steps and resumed % 20 == 0  # a checkpoint taken before the kill
    assert svc["counters"]["resynced"] == 1
    fresh, back = svc["starts"]
    m = re.fullmatch(rf"back at step (\d+) from its step-{resumed} checkpoint: (\d+) steps? of "
                     r"learning lost", back)
    assert fresh == "fresh" and m is not None, svc["starts"]
    at, lost = int(m.group(1)), int(m.group(2))
    assert at - resumed == lost and svc["learning_lost"] == [lost]
    assert f"agent0 is {back}" in run.stderr()
    assert run.pids_json()["state"] == "finished"  # type: ignore[index]
    out = run.stdout()
    assert "agent0 exits -9 (SIGKILL), 0 restarts 1" in out
    assert re.search(r"rejected \d+ \(.*plant0 duplicate_step \d+", out), out
    (aside,) = earlier.glob("previous-*")
    assert (aside / "checkpoints" / "agent0" / "agent0-00000400.npz").read_bytes() == b"earlier run"
    assert "EARLIER RUN" not in (earlier / "logs" / "agent-agent0.log").read_text()
    assert ticks_of(run) == list(range(steps * TPS))  # every step ran exactly once
    rec = run.recording()
    assert {m.step for m in rec.of_type(GainCommand)} == set(range(steps))
    assert max(m.step for m in rec.of_type(AgentStatus)) == steps
    print(f"FIGURES agent: killed at step >= {seen}, resumed from checkpoint step {resumed}, "
          f"restarts {svc['restarts']}, ticks {steps * TPS}/{steps * TPS}")


def test_killed_replay_is_restarted_and_recovers_what_it_persisted(
    launch: Launch, tmp_path: Path
) -> None:
    steps = 600
    # `original` stores every step, so the agent samples replay from step 33 on and the
    # samples it cannot get while replay is down are counted.
    base = with_overrides(load_scenario(SCENARIOS / "husky.toml"), preset="original")
    (tmp_path / "original.toml").write_text(scenario_to_toml(base))
    run = launch(scenario_variant(tmp_path / "original.toml", tmp_path / "husky.toml",
                                  steps=steps), "--quiet")
    with bus_probe(run) as probe:
        probe.wait_step("agent0", 50, run)
        stats = wait_for("persisted transitions",
                         lambda: probe.last_stats if probe.last_stats is not None
                         and probe.last_stats.persisted >= 5 else None, 30, run, probe)
        os.kill(run.service_pid("replay0"), signal.SIGKILL)
        killed_at = probe.steps["agent0"]
    assert run.wait(120) == 0, run.stderr()
    assert_nothing_left(run)
    summary = run.summary()
    replay, agent = summary["services"]["replay0"], summary["services"]["agent0"]
    assert (replay["restarts"], replay["exit_codes"]) == (1, [-9, 0])
    first, recovered = replay["recovered"]
    inserted = agent["counters"]["replay_stored"]  # sent to be stored, in the whole run
    assert first == 0 and stats.persisted <= recovered <= inserted
    assert replay["counters"]["recovered"] == recovered
    assert recovered in {s.recovered for s in run.recording().of_type(ReplayStats)}
    assert agent["exit_code"] == 0 and agent["counters"]["replay_skipped"] > 0
    assert ticks_of(run) == list(range(steps * TPS))  # the robot never waited for replay
    print(f"FIGURES replay: killed near step {killed_at} with {stats.persisted} persisted; "
          f"recovered {recovered} of {inserted} inserted in the whole run; agent skipped "
          f"{agent['counters']['replay_skipped']} samples, late/samples "
          f"{agent['counters']['replay_samples']}; ticks {steps * TPS}/{steps * TPS}")


def test_killed_logger_leaves_a_readable_part_and_continues_in_a_new_one(
    launch: Launch, tmp_path: Path
) -> None:
    steps = 500
    run = launch(husky(tmp_path, steps), "--quiet")
    mcap = run.out / "run.mcap"

    def flushed_states() -> int | None:
        try:
            return read_run(mcap).counts.get(f"dqpid/{run.run_id}/plant/plant0/state") or None
        except RecordingError:
            return None

    with bus_probe(run) as probe:
        probe.wait_step("agent0", 30, run)
        wait_for("a flushed PlantState", flushed_states, 30, run, probe)
        os.kill(run.service_pid("logger0"), signal.SIGKILL)
        before = read_run(mcap)  # right after the kill: readable up to the last flush
    assert before.parts == (mcap,) and not before.complete
    kept = [m.tick for m in before.of_type(PlantState)]
    assert kept == list(range(len(kept))) and kept
    assert run.wait(120) == 0, run.stderr()
    assert_nothing_left(run)

    rec = run.recording()
    assert rec.parts == (mcap, run.out / "run.part1.mcap")
    # Part 0 was never finished: the end of the run rewrote it complete (indexed readers open
    # it), keeping what its logger had flushed.
    assert rec.complete and [r["path"] for r in rec.recovered] == [str(mcap)]
    with open(mcap, "rb") as f:
        assert make_reader(f).get_summary() is not None
    torn = run.out / "run.mcap.torn"  # the torn original, kept as the logger left it
    assert rec.recovered[0]["torn_copy"] == str(torn) and not is_complete(torn)
    assert f"the torn original is kept as {torn})" in run.stdout()
    ticks = [m.tick for m in rec.of_type(PlantState)]
    assert ticks[: len(kept)] == kept and ticks == sorted(set(ticks))
    assert ticks[-1] == steps * TPS - 1  # the restarted logger recorded to the end
    summary = run.summary()
    assert summary["services"]["logger0"]["restarts"] == 1
    assert summary["recording"]["parts"] == [str(p) for p in rec.parts]
    cov = summary["plants"]["plant0"]["recording"]
    assert cov["ticks_recorded"] == len(ticks) and cov["ticks_expected"] == steps * TPS
    assert cov["missing_ticks"] == [list(r) for r in missing_ranges(set(ticks), steps * TPS)]
    lost = steps * TPS - len(ticks)
    if lost:  # what was published while no logger ran: said, and the metrics say so
        assert f"recording: {lost} of {steps * TPS} ticks missing (ticks" in run.stdout()
        assert f"of {steps * TPS} the plant ran" in summary["metrics_note"]
    assert summary["failed"] is None and "metrics" in summary
    print(f"FIGURES logger: {sum(before.counts.values())} messages ({len(kept)} PlantStates) "
          f"readable in the killed part, {before.lost_bytes} bytes after its last flush lost; "
          f"{sum(rec.counts.values()) - sum(before.counts.values())} messages in part 1; "
          f"{len(ticks)}/{steps * TPS} ticks recorded in all, missing {cov['missing_ticks']}; "
          f"part 0 recovered: {rec.recovered[0]}")


def test_killed_plant_fails_the_run_with_one_clear_line(launch: Launch, tmp_path: Path) -> None:
    steps = 400
    run = launch(husky(tmp_path, steps), "--quiet")
    with bus_probe(run) as probe:
        probe.wait_step("agent0", 50, run)
        victim = run.service_pid("plant0")
        os.kill(victim, signal.SIGKILL)
    assert run.wait(60) == 1
    assert_nothing_left(run)
    last = run.stderr().strip().splitlines()[-1]
    assert last.startswith("dqpid run: FAILED: plant/plant0 (pid ")
    assert f"(pid {victim}) was killed by SIGKILL" in last and "never restarted" in last
    summary = run.summary()
    assert summary["failed"] in last and summary["services"]["plant0"]["exit_code"] == -9
    for sid in ("logger0", "replay0", "agent0"):
        assert summary["services"][sid]["exit_code"] == 0, sid  # stopped cleanly
    rec = run.recording()
    assert rec.complete and rec.dropped == {}
    ticks = [m.tick for m in rec.of_type(PlantState)]
    assert ticks == list(range(len(ticks))) and TPS <= len(ticks) < steps * TPS
    print(f"FIGURES plant: {len(ticks)}/{steps * TPS} ticks recorded and readable; "
          f"final line: {last}")


def test_sigterm_stops_every_child_and_finishes_the_files(launch: Launch, tmp_path: Path) -> None:
    steps = 400
    run = launch(husky(tmp_path, steps), "--quiet")
    with bus_probe(run) as probe:
        probe.wait_step("agent0", 50, run)
        children = [run.service_pid(sid) for sid in ("logger0", "replay0", "plant0", "agent0")]
        os.kill(run.pid, signal.SIGTERM)
    assert run.wait(30) == 128 + signal.SIGTERM
    assert not [p for p in children if alive(p)]
    assert_nothing_left(run)
    summary = run.summary()
    assert {sid: s["exit_code"] for sid, s in summary["services"].items()} == dict.fromkeys(
        ("logger0", "replay0", "plant0", "agent0"), 0)
    rec = run.recording()
    assert rec.complete and rec.dropped == {}
    ticks = [m.tick for m in rec.of_type(PlantState)]
    assert ticks == list(range(len(ticks))) and len(ticks) < steps * TPS
    checkpoints = sorted((run.out / "checkpoints" / "agent0").glob("agent0-*.npz"))
    last_step = max(m.step for m in rec.of_type(AgentStatus))
    assert checkpoints and checkpoints[-1].name == f"agent0-{last_step:08d}.npz"
    # The step the agent stopped at (its log says it too), not the one seen at the signal.
    assert summary["failed"] == f"stopped by SIGTERM at step {last_step}/{steps}"
    assert summary["steps_done"] == last_step
    agent_log = (run.out / "logs" / "agent-agent0.log").read_text()
    assert f"stopped at step {last_step} of {steps}" in agent_log
    assert "the run is stopping (supervisor's stop: stopped by SIGTERM at step " in agent_log
    err = run.stderr().strip().splitlines()
    assert f"dqpid run: STOPPED by SIGTERM after {last_step} of {steps} steps" in err
    assert err[-1].startswith("dqpid run: STOPPED by ")
    assert run.pids_json()["state"] == "stopped"  # type: ignore[index]
    print(f"FIGURES sigterm: stopped at step {last_step}/{steps}, {len(ticks)} ticks recorded, "
          f"recording complete, checkpoint {checkpoints[-1].name}")


def test_a_killed_supervisor_leaves_no_orphans_and_a_finished_recording(
    launch: Launch, tmp_path: Path
) -> None:
    steps = 400
    run = launch(husky(tmp_path, steps), "--quiet")
    sids = ("logger0", "replay0", "plant0", "agent0")
    with bus_probe(run) as probe:
        probe.wait_step("agent0", 50, run)
        children = {sid: run.service_pid(sid) for sid in sids}
        killed_at = time.monotonic()
        os.kill(run.pid, signal.SIGKILL)
    assert run.wait(10) == -signal.SIGKILL
    deadline = time.monotonic() + 20
    while [p for p in children.values() if alive(p)] and time.monotonic() < deadline:
        time.sleep(0.05)
    stopped_s = time.monotonic() - killed_at
    assert not [sid for sid, p in children.items() if alive(p)], f"orphans after {stopped_s} s"
    for sid, pid in children.items():
        text = (run.out / "logs" / f"{sid.rstrip('0123456789')}-{sid}.log").read_text()
        assert f"the supervisor (pid {run.pid}) is gone: stopping" in text, (sid, pid, text[-800:])
    rec = run.recording()
    assert rec.complete and rec.dropped == {}
    ticks = [m.tick for m in rec.of_type(PlantState)]
    assert ticks == list(range(len(ticks))) and 50 * TPS <= len(ticks) < steps * TPS
    checkpoints = sorted((run.out / "checkpoints" / "agent0").glob("agent0-*.npz"))
    # written on stop: near the last recorded step, not only the periodic one (every 50)
    assert checkpoints and int(checkpoints[-1].stem.split("-")[1]) >= len(ticks) // TPS - 2
    print(f"FIGURES supervisor-kill: {len(ticks)} ticks recorded, recording complete, every "
          f"child gone {stopped_s:.1f} s after the kill")


def test_a_crash_beyond_max_restarts_fails_the_run_naming_the_service(
    launch: Launch, tmp_path: Path
) -> None:
    steps = 300
    run = launch(husky(tmp_path, steps, max_restarts=0), "--quiet")
    with bus_probe(run) as probe:
        probe.wait_step("agent0", 30, run)
        victim = run.service_pid("agent0")
        os.kill(victim, signal.SIGKILL)
    assert run.wait(60) == 1
    assert_nothing_left(run)
    err = run.stderr().strip().splitlines()
    assert err[-1].startswith(f"dqpid run: FAILED: agent/agent0 (pid {victim}) was killed by "
                              "SIGKILL; not restarted again after 0 restarts "
                              "(services.max_restarts = 0)")
    done = run.summary()["steps_done"]
    assert 30 <= done < steps and f"; {done} of {steps} steps done;" in err[-1]
    assert any(line.startswith(f"dqpid run: FAILED after {done} of {steps} steps: agent/agent0")
               for line in err), err
    assert run.pids_json()["state"] == "failed"  # type: ignore[index]
    svc = run.summary()["services"]["agent0"]
    assert (svc["restarts"], svc["exit_codes"], svc["pids"]) == (0, [-9], [victim])
    assert run.recording().complete


def test_a_hung_replay_is_killed_and_restarted(launch: Launch, tmp_path: Path) -> None:
    steps = 600
    base = with_overrides(load_scenario(SCENARIOS / "husky.toml"), preset="original")
    (tmp_path / "original.toml").write_text(scenario_to_toml(base))
    run = launch(scenario_variant(tmp_path / "original.toml", tmp_path / "husky.toml",
                                  steps=steps, hang_timeout_s=5.0), "--quiet")
    with bus_probe(run) as probe:
        probe.wait_step("agent0", 40, run)
        with Subscription(probe.session, topics.heartbeat(run.run_id, "replay", "replay0"),
                          Heartbeat) as beats:  # one the recording holds too: the run is on
            wait_for("a replay heartbeat", lambda: next(iter(beats.inbox.drain()), None), 10,
                     run, probe)
        victim = run.service_pid("replay0")
        stopped_at = time.monotonic()
        os.kill(victim, signal.SIGSTOP)  # every thread stops: no heartbeat, no reply
        wait_for("a new replay process", lambda: run.service_pid("replay0") != victim or None,
                 30, run, probe)
        detected_s = time.monotonic() - stopped_at
    assert run.wait(120) == 0, run.stderr()
    assert_nothing_left(run)
    services = run.summary()["services"]
    replay, agent = services["replay0"], services["agent0"]
    # SIGTERM and SIGCONT: the stopped replay wakes and stops cleanly, unless it needs longer
    # than its 2 s grace (a busy machine) and is SIGKILLed.
    assert (replay["hung"], replay["restarts"]) == (1, 1)
    assert replay["exit_codes"][0] in (0, -9) and replay["exit_codes"][1] == 0
    # The agent waited up to 2 s per step for the stopped replay: slow passes, never silent.
    assert (agent["hung"], agent["restarts"]) == (0, 0)
    assert agent["counters"]["replay_skipped"] > 0
    assert 5.0 <= detected_s < 20.0
    assert ticks_of(run) == list(range(steps * TPS))
    assert main(["report", str(run.out)]) == 0  # the recording alone shows the stall
    beats = json.loads((run.out / "report" / "metrics.json").read_text())["services"]
    assert beats["replay/replay0"]["longest_silence_s"] >= 5.0
    assert beats["agent/agent0"]["longest_silence_s"] < 5.0
    print(f"FIGURES hung replay: killed and restarted {detected_s:.1f} s after SIGSTOP "
          f"(hang_timeout_s 5); agent skipped {agent['counters']['replay_skipped']} samples; "
          f"ticks {steps * TPS}/{steps * TPS}")


def test_a_hung_logger_is_continued_stops_within_its_grace_and_finishes_its_file(
    launch: Launch, tmp_path: Path
) -> None:
    steps = 1500
    run = launch(husky(tmp_path, steps, hang_timeout_s=5.0), "--quiet")
    with bus_probe(run) as probe:
        probe.wait_step("agent0", 100, run)
        victim = run.service_pid("logger0")
        os.kill(victim, signal.SIGSTOP)  # its loop and Zenoh's threads stop; BLOCK puts wait
        wait_for("a new logger process", lambda: run.service_pid("logger0") != victim or None,
                 30, run, probe)
    assert run.wait(120) == 0, run.stderr()
    assert_nothing_left(run)
    summary = run.summary()
    logger = summary["services"]["logger0"]
    # SIGTERM, then SIGCONT: it drained (at most LOGGER_DRAIN_MAX_S, the run went on), finished
    # its part and exited by itself within its grace, instead of being SIGKILLed.
    assert (logger["hung"], logger["restarts"], logger["exit_codes"]) == (1, 1, [0, 0])
    assert LOGGER.sigterm_grace_s > LOGGER_DRAIN_MAX_S
    rec = run.recording()
    assert rec.parts == (run.out / "run.mcap", run.out / "run.part1.mcap")
    assert rec.complete and rec.recovered == ()  # both parts finished by their own logger
    ticks = sorted({m.tick for m in rec.of_type(PlantState)})
    cov = summary["plants"]["plant0"]["recording"]
    assert cov["ticks_expected"] == steps * TPS and cov["ticks_recorded"] == len(ticks)
    assert cov["missing_ticks"] == [list(r) for r in missing_ranges(ticks, steps * TPS)]
    lost = steps * TPS - len(ticks)
    if lost:  # published between its drain's end and its successor's start
        assert f"recording: {lost} of {steps * TPS} ticks missing" in run.stdout()
    log = (run.out / "logs" / "logger-logger0.log").read_text()
    drained = re.search(rf"pid {victim}\].*drained (\d+) messages in (\d+) ms", log)
    assert drained is not None, log[-2000:]
    print(f"FIGURES hung logger: exits {logger['exit_codes']}; continued, it drained "
          f"{drained[1]} messages in {drained[2]} ms (bound {LOGGER_DRAIN_MAX_S} s, grace "
          f"{LOGGER.sigterm_grace_s} s); {len(ticks)}/{steps * TPS} ticks recorded, missing "
          f"{cov['missing_ticks']}")


def test_a_hung_plant_fails_the_run_saying_so(launch: Launch, tmp_path: Path) -> None:
    run = launch(husky(tmp_path, 400, hang_timeout_s=5.0), "--quiet")
    with bus_probe(run) as probe:
        probe.wait_step("agent0", 30, run)
        victim = run.service_pid("plant0")
        stopped_at = time.monotonic()
        os.kill(victim, signal.SIGSTOP)
    assert run.wait(60) == 1
    failed_s = time.monotonic() - stopped_at
    assert_nothing_left(run)
    last = run.stderr().strip().splitlines()[-1]
    # Continued after its SIGTERM, it stops by itself, or is SIGKILLed 2 s later.
    assert re.match(rf"dqpid run: FAILED: plant/plant0 \(pid {victim}\) was (stopped by "
                    rf"SIGTERM|killed by SIGKILL): ", last), last
    assert "hung: no heartbeat for" in last and "never restarted" in last
    assert failed_s < 30.0  # the learning-step timeout (60 s) would come much later
    summary = run.summary()
    assert summary["services"]["plant0"]["hung"] == 1
    assert run.recording().complete
    print(f"FIGURES hung plant: run failed {failed_s:.1f} s after SIGSTOP; final line: {last}")
