"""The agent service as a real process on 127.0.0.1 against a plant loop run by the test.

The test's plant is the lockstep plant side of the protocol around a real `ControlLoop` (start →
StepResult 0; GainCommand(step=k) → StepResult(k+1); a command for any other step → the last
StepResult again). With the real replay service process in scope "own", the agent's gains
and final Q tables equal `dqpid.inprocess.run_inprocess` bit for bit; without a replay service it
learns with empty batches and counts them; a checkpoint + `--resume` continues the run with
identical tables, and an agent killed mid-run (or before its first checkpoint) resumes and
finishes it, saying how it started ("ready": fresh, resumed at a checkpoint's step) and what its
re-synchronisation came to (Lifecycle "running": where it is back, how much learning was lost).
Last, real plant, agent and replay processes reproduce `dqpid sim` bit for bit.
"""

from __future__ import annotations

import json
import queue
import re
import signal
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager, suppress
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import pytest

from dqpid import topics
from dqpid.bus import Publisher, Subscription
from dqpid.core.agent import Agent
from dqpid.core.checkpoint import load_checkpoint
from dqpid.inprocess import run_inprocess
from dqpid.plants.loop import ControlLoop
from dqpid.schemas.messages import (
    AgentStatus,
    GainCommand,
    Lifecycle,
    PlantState,
    ReplayStats,
    RunControl,
    StepResult,
)
from dqpid.schemas.scenario import Scenario, load_scenario
from dqpid.seeding import stream
from dqpid.services.runtime import MISMATCH_EXIT
from tests.services.conftest import Hub, Lifecycles, ServiceProcess, Spawn

pytestmark = [pytest.mark.integration, pytest.mark.timeout(90)]

AGENT, PLANT = "agent0", "plant0"
TOML = """
name = "agent-service-test"
preset = "{preset}"
seed = 11
steps = {steps}
[plant]
kind = "husky"
[setpoint]
v_x = 0.4
w_z = -0.2
[agent]
minibatch = 4  # replay starts after 4 stored transitions, well inside the run
cer = true
[services]
checkpoint_every = {every}
"""


def write_scenario(tmp_path: Path, preset: str = "original", steps: int = 40,
                   every: int = 50) -> Path:
    path = tmp_path / f"{preset}-{steps}-{every}.toml"
    path.write_text(TOML.format(preset=preset, steps=steps, every=every))
    return path


@dataclass
class FakePlant:
    """The lockstep plant protocol around a real ControlLoop, served from the test thread."""

    hub: Hub
    scenario: Scenario
    lifecycles: Lifecycles
    commands: Subscription[GainCommand]
    step_pub: Publisher
    applied: list[GainCommand] = field(default_factory=list)
    last: StepResult | None = None
    finished_events: list[Lifecycle] = field(default_factory=list)  # of the last finish_agent

    def __post_init__(self) -> None:
        self.loop = ControlLoop(self.scenario, seed=stream(self.scenario.seed, "plant", 0))

    def publish(self, res: StepResult) -> None:
        self.last = res
        self.step_pub.put(res)

    def start(self, lose_first: bool = False) -> None:
        """Reset and publish StepResult 0 (lose_first: as if it never reached the agent)."""
        assert self.step_pub.wait_matched(15.0)
        first = StepResult.from_observation(self.loop.reset(), plant_id=PLANT, step=0, t_ns=0)
        if lose_first:
            self.last = first
        else:
            self.publish(first)

    def handle(self, cmd: GainCommand) -> None:
        k = len(self.applied)
        if cmd.step != k and self.last is not None:
            self.step_pub.put(self.last)  # the agent missed it, or restarted: resend
        elif cmd.step == k:
            res = self.loop.step(cmd.gains)
            self.applied.append(cmd)
            self.publish(StepResult.from_observation(res.observation(), plant_id=PLANT,
                                                     step=k + 1, t_ns=(k + 1) * 10**9))

    def serve(self, until: Callable[[], bool], timeout_s: float = 60.0) -> None:
        """Answer commands until `until()` holds (lifecycle events are collected meanwhile)."""
        for _ in range(int(timeout_s / 0.05)):
            self.pump_lifecycles()
            if until():
                return
            with suppress(queue.Empty):
                self.handle(self.commands.inbox.get(timeout=0.05).message)
        pytest.fail(f"plant at step {len(self.applied)}; seen {self.lifecycles.seen}")

    def pump_lifecycles(self) -> None:
        while True:
            try:
                self.lifecycles.seen.append(self.lifecycles.sub.inbox.get_nowait().message)
            except queue.Empty:
                return

    def agent_event(self, state: str, detail: str | None = None) -> Lifecycle | None:
        for lc in self.lifecycles.seen:
            if lc.service == "agent" and lc.state == state and detail in (None, lc.detail):
                return lc
        return None

    def agent_done(self) -> bool:
        return self.agent_event("stopping", "done") is not None


@pytest.fixture
def statuses(hub: Hub) -> Iterator[Subscription[AgentStatus]]:
    with Subscription(hub.session, topics.agent_status(hub.run, AGENT), AgentStatus) as sub:
        yield sub


@contextmanager
def fake_plant(hub: Hub, lifecycles: Lifecycles, scenario: Scenario) -> Iterator[FakePlant]:
    with Subscription(hub.session, topics.agent_gains(hub.run, AGENT), GainCommand) as cmds, \
            Publisher(hub.session, topics.plant_step(hub.run, PLANT)) as step_pub:
        yield FakePlant(hub, scenario, lifecycles, cmds, step_pub)


def start_agent(spawn: Spawn, plant: FakePlant, scenario_path: Path, *args: str) -> ServiceProcess:
    proc = spawn("agent", "--scenario", str(scenario_path), "--replay-timeout-s", "5", *args)
    plant.lifecycles.wait_for("agent", "ready", proc=proc)
    return proc


def finish_agent(plant: FakePlant, proc: ServiceProcess) -> dict[str, Any]:
    """Serve until the agent says done; its exit code 0 and final report."""
    plant.serve(plant.agent_done)
    assert proc.wait(20.0) == 0, proc.stderr()
    report: dict[str, Any] = json.loads(plant.lifecycles.wait_for("agent", "stopped").detail)
    plant.finished_events = list(plant.lifecycles.seen)
    plant.lifecycles.clear()
    return report


def rejoin(plant: FakePlant) -> str:
    """The detail of the agent's re-synchronisation report (Lifecycle "running")."""
    (detail,) = [lc.detail for lc in plant.finished_events
                 if lc.service == "agent" and lc.state == "running"]
    return detail


def done_counters(proc: ServiceProcess) -> dict[str, int]:
    """The counters of the agent's "done after step N" log line."""
    (found,) = re.findall(r"done after step \d+: counters (\{.*?\}), rejected", proc.stderr())
    counters: dict[str, int] = json.loads(found)
    return counters


def start_replay(spawn: Spawn, lifecycles: Lifecycles, scenario_path: Path) -> ServiceProcess:
    proc = spawn("replay", "--scenario", str(scenario_path), "--stats-interval-s", "0.2")
    lifecycles.wait_for("replay", "ready", proc=proc)
    return proc


def step_gains(plant: FakePlant) -> np.ndarray:
    return np.array([c.gains for c in plant.applied])


def same_tables(a: Agent, b: Agent) -> bool:
    """Every table of every sub-learner: centroids, actions and both Q tables, bit for bit."""
    for sa, sb in zip(a.subs, b.subs, strict=True):
        if len(sa.tree.tables) != len(sb.tree.tables):
            return False
        for ta, tb in zip(sa.tree.tables, sb.tree.tables, strict=True):
            pairs = ((ta.centroids, tb.centroids), (ta.actions, tb.actions), (ta.qa, tb.qa),
                     (ta.qb, tb.qb))
            if not all(np.array_equal(x, y) for x, y in pairs):
                return False
    return True


def final_checkpoint(directory: Path, step: int) -> Agent:
    path = directory / f"{AGENT}-{step:08d}.npz"
    assert path.exists(), sorted(p.name for p in directory.iterdir())
    return load_checkpoint(path)


@pytest.mark.parametrize("preset", ["original", "recommended"])
def test_lockstep_with_replay_equals_the_inprocess_run(
    preset: str, tmp_path: Path, hub: Hub, spawn: Spawn, lifecycles: Lifecycles,
    statuses: Subscription[AgentStatus],
) -> None:
    path = write_scenario(tmp_path, preset)
    scenario = load_scenario(path)
    reference = run_inprocess(scenario)
    start_replay(spawn, lifecycles, path)
    with fake_plant(hub, lifecycles, scenario) as plant:
        proc = start_agent(spawn, plant, path, "--checkpoint-dir", str(tmp_path / "ckpt"))
        plant.start()
        report = finish_agent(plant, proc)
        ref_gains = reference.trace.arrays()["gains"][::scenario.timing.ticks_per_step]
        assert np.array_equal(step_gains(plant), ref_gains)
    assert reference.agent is not None
    assert same_tables(final_checkpoint(tmp_path / "ckpt", scenario.steps), reference.agent)
    assert report["counters"]["replay_skipped"] == 0
    counters = report["counters"]
    assert counters["replay_samples"] + counters.get("replay_not_needed", 0) == scenario.steps
    assert counters["replay_samples"] > 0
    seen = [statuses.inbox.get(timeout=5.0).message for _ in range(scenario.steps + 1)]
    assert [s.step for s in seen] == list(range(scenario.steps + 1))
    assert seen[-1].tables == tuple(len(s.tree.tables) for s in reference.agent.subs)
    assert seen[-1].gains == tuple(ref_gains[-1])


def test_without_replay_it_learns_from_empty_batches_and_keeps_controlling(
    tmp_path: Path, hub: Hub, spawn: Spawn, lifecycles: Lifecycles
) -> None:
    path = write_scenario(tmp_path, steps=20)
    scenario = load_scenario(path)
    # The expectation: the same learner fed the same plant, every minibatch empty.
    agent = Agent(scenario.agent, 2, seed=stream(scenario.seed, "agent", 0), local_replay=False)
    loop = ControlLoop(scenario, seed=stream(scenario.seed, "plant", 0))
    obs, expected = loop.reset(), []
    for _ in range(scenario.steps):
        expected.append(agent.act(obs))
        obs = loop.step(expected[-1]).observation()
        tr = agent.observe(obs)
        agent.next_sample_seed()
        agent.learn(tr, batch=[])
    with fake_plant(hub, lifecycles, scenario) as plant:
        proc = start_agent(spawn, plant, path, "--replay-wait-s", "0.5")  # no replay here
        plant.start()
        report = finish_agent(plant, proc)
        assert np.array_equal(step_gains(plant), np.array(expected))
    counters = report["counters"]
    assert counters["replay_skipped"] + counters["replay_not_needed"] == scenario.steps
    assert counters["replay_skipped"] > 0
    assert report["counters"]["replay_samples"] == 0
    assert (f"0 minibatches drawn, {counters['replay_skipped']} steps learned without one "
            "(the replay did not answer, or answered another learner)") in proc.stderr()


def test_checkpoint_and_resume_continue_with_identical_tables(
    tmp_path: Path, hub: Hub, spawn: Spawn, lifecycles: Lifecycles
) -> None:
    path = write_scenario(tmp_path, steps=40, every=5)
    scenario = load_scenario(path)
    reference = run_inprocess(scenario)
    ckpt = tmp_path / "ckpt"
    start_replay(spawn, lifecycles, path)
    with fake_plant(hub, lifecycles, scenario) as plant:
        # The first agent's copy of the scenario ends at step 20; the resumed one's at 40.
        first = start_agent(spawn, plant, write_scenario(tmp_path, steps=20, every=5),
                            "--checkpoint-dir", str(ckpt))
        assert plant.agent_event("ready", "fresh") is not None
        plant.start()
        first_report = finish_agent(plant, first)
        assert sorted(p.name for p in ckpt.iterdir()) == [
            f"{AGENT}-{k:08d}.npz" for k in (10, 15, 20)]  # the newest three are kept
        # The "done" line is logged after the last checkpoint: it has the final counters.
        assert done_counters(first) == first_report["counters"]
        assert first_report["counters"]["checkpoints"] == 4  # steps 5, 10, 15 and at the end
        second = start_agent(spawn, plant, path, "--resume", "--checkpoint-dir", str(ckpt))
        assert plant.agent_event("ready", "resumed at step 20") is not None
        report = finish_agent(plant, second)
        # It ended after learning from step 20, where the plant still is: nothing was lost.
        assert rejoin(plant) == "back at step 20 from its step-20 checkpoint: no learning lost"
        assert "pending decision:" not in second.stderr()
        ref_gains = reference.trace.arrays()["gains"][::scenario.timing.ticks_per_step]
        assert np.array_equal(step_gains(plant), ref_gains)
    assert report["counters"]["resynced"] == 1
    assert reference.agent is not None
    assert same_tables(final_checkpoint(ckpt, 40), reference.agent)


def test_checkpoints_that_cannot_be_written_are_counted_and_learning_goes_on(
    tmp_path: Path, hub: Hub, spawn: Spawn, lifecycles: Lifecycles
) -> None:
    path = write_scenario(tmp_path, steps=20, every=5)
    scenario = load_scenario(path)
    reference = run_inprocess(scenario)
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")  # so no checkpoint folder can be made under it
    start_replay(spawn, lifecycles, path)
    with fake_plant(hub, lifecycles, scenario) as plant:
        agent = start_agent(spawn, plant, path, "--checkpoint-dir", str(blocker / "ckpt"))
        assert plant.agent_event("ready", "fresh") is not None
        plant.start()
        report = finish_agent(plant, agent)
        ref_gains = reference.trace.arrays()["gains"][::scenario.timing.ticks_per_step]
        assert np.array_equal(step_gains(plant), ref_gains)  # the run is what it would have been
    counters = report["counters"]
    assert counters["checkpoints"] == 0 and counters["checkpoints_failed"] == 4  # 5, 10, 15, end
    warnings = [ln for ln in agent.stderr().splitlines() if "cannot write the checkpoint" in ln]
    assert len(warnings) == 4 and "Traceback" not in agent.stderr()


def test_a_killed_agent_resumes_from_its_checkpoint_and_finishes_the_run(
    tmp_path: Path, hub: Hub, spawn: Spawn, lifecycles: Lifecycles
) -> None:
    path = write_scenario(tmp_path, steps=30, every=5)
    scenario = load_scenario(path)
    ckpt = tmp_path / "ckpt"
    with Subscription(hub.session, topics.replay_stats(hub.run), ReplayStats) as stats:
        start_replay(spawn, lifecycles, path)
        with fake_plant(hub, lifecycles, scenario) as plant:
            first = start_agent(spawn, plant, path, "--checkpoint-dir", str(ckpt))
            plant.start()
            plant.serve(lambda: len(plant.applied) >= 13)
            first.signal(signal.SIGKILL)  # no exit path runs: the newest checkpoint is step 10
            first.wait(10.0)
            killed_ns = time.time_ns()  # every command of the first agent is older than this
            plant.lifecycles.clear()
            second = start_agent(spawn, plant, path, "--resume", "--checkpoint-dir", str(ckpt))
            report = finish_agent(plant, second)
            assert [c.step for c in plant.applied] == list(range(scenario.steps))
        # Where it is back: the steps the first agent's commands ran (a late one included).
        at = sum(1 for c in plant.applied if c.wall_t_ns < killed_ns)
        (ready,) = [lc.detail for lc in plant.finished_events if lc.state == "ready"]
        resumed = int(ready.removeprefix("resumed at step "))
        assert resumed % 5 == 0 and resumed <= 13
        lost = at - resumed
        assert rejoin(plant) == (f"back at step {at} from its step-{resumed} checkpoint: "
                                 f"{lost} steps of learning lost")
        assert (f"WARNING re-synchronised with {PLANT} at step {at} from its step-{resumed} "
                f"checkpoint: {lost} steps of learning lost") in second.stderr()
        last = None
        while last is None or last.inserted < scenario.steps - 1:  # one step may be lost
            last = stats.inbox.get(timeout=10.0).message
    assert report["counters"]["resynced"] == 1
    # A command of the killed agent may still be answered after the restart: one result late,
    # refused as old, or skipped for the newer one that came with it (counted, superseded).
    assert set(report["rejected"]) <= {"old_step", "superseded"}
    assert last.rejected_by_reason == {}  # seqs kept increasing: no duplicate after the resume


def test_an_agent_killed_before_any_checkpoint_rejoins_the_run_fresh(
    tmp_path: Path, hub: Hub, spawn: Spawn, lifecycles: Lifecycles
) -> None:
    path = write_scenario(tmp_path, steps=12)
    scenario = load_scenario(path)
    ckpt = tmp_path / "ckpt"
    with fake_plant(hub, lifecycles, scenario) as plant:
        args = ("--replay-wait-s", "0.5", "--checkpoint-dir", str(ckpt))
        first = start_agent(spawn, plant, path, *args)
        plant.start()
        plant.serve(lambda: len(plant.applied) >= 4)
        first.signal(signal.SIGKILL)
        first.wait(10.0)
        killed_ns = time.time_ns()  # every command the first agent sent is older than this
        assert not ckpt.exists() or not any(ckpt.iterdir())
        plant.lifecycles.clear()
        second = start_agent(spawn, plant, path, "--resume", *args)
        assert plant.agent_event("ready", "fresh (no checkpoint yet)") is not None
        report = finish_agent(plant, second)
        assert [c.step for c in plant.applied] == list(range(scenario.steps))
    # A command the first agent sent just before its kill may reach the plant late: where the
    # second one joins is the number of steps the first agent's commands ran.
    at = sum(1 for c in plant.applied if c.wall_t_ns < killed_ns)
    assert at >= 4
    assert rejoin(plant) == (f"back at step {at} as a fresh learner (no checkpoint yet): "
                             f"{at} steps of learning lost")
    assert report["counters"]["resynced"] == 1
    assert (ckpt / f"{AGENT}-{scenario.steps:08d}.npz").exists()


def test_a_lost_first_step_result_is_asked_for_after_the_start(
    tmp_path: Path, hub: Hub, spawn: Spawn, lifecycles: Lifecycles
) -> None:
    path = write_scenario(tmp_path, steps=5)
    scenario = load_scenario(path)
    with fake_plant(hub, lifecycles, scenario) as plant, \
            Publisher(hub.session, topics.control(hub.run)) as control:
        proc = start_agent(spawn, plant, path, "--replay-wait-s", "0.5", "--resend-s", "0.3")
        plant.start(lose_first=True)
        assert control.wait_matched(15.0)
        control.put(RunControl(action="start", run_id=hub.run))
        report = finish_agent(plant, proc)
        assert [c.step for c in plant.applied] == list(range(scenario.steps))
    assert report["counters"]["resent"] >= 1


def widened(res: StepResult, n: int) -> StepResult:
    """`res` with per-DOF vectors of n values: a plant written for another DOF set."""
    return msgspec.structs.replace(
        res, y=(0.0,) * n, ref=(0.0,) * n, ref_step=(0.0,) * n, e_start=(0.0,) * n,
        e_ticks=tuple((0.0,) * n for _ in res.e_ticks))


def test_a_plant_of_another_layout_ends_the_agent_with_the_reason(
    tmp_path: Path, hub: Hub, spawn: Spawn, lifecycles: Lifecycles
) -> None:
    path = write_scenario(tmp_path, steps=5)  # two DOFs
    scenario = load_scenario(path)
    with fake_plant(hub, lifecycles, scenario) as plant:
        # --resend-s far beyond the test: what asks the plant again is the wrong shape itself.
        proc = start_agent(spawn, plant, path, "--replay-wait-s", "0.5", "--resend-s", "300")
        assert plant.step_pub.wait_matched(15.0)
        first = StepResult.from_observation(plant.loop.reset(), plant_id=PLANT, step=0, t_ns=0)
        plant.publish(widened(first, 3))  # answered again on every command (FakePlant.handle)
        plant.serve(lambda: plant.agent_event("failed") is not None)
        failed = plant.agent_event("failed")
        assert proc.wait(20.0) == MISMATCH_EXIT, proc.stderr()
    assert failed is not None and failed.detail == (
        "plant0 sends per-DOF vectors of 3 values (StepResult y, ref, ref_step, e_start); this "
        'scenario tunes 2 DOFs (plant.dofs = ["v_x", "w_z"]): 3 of its StepResults, none of the '
        "right shape, were rejected as wrong_shape")
    assert plant.applied == []  # the plant never ran a step of the agent's
    assert 'rejected {"wrong_shape": 3}' in proc.stderr()


def test_wrong_shaped_results_after_a_valid_one_are_counted_and_the_run_completes(
    tmp_path: Path, hub: Hub, spawn: Spawn, lifecycles: Lifecycles
) -> None:
    path = write_scenario(tmp_path, steps=5)
    scenario = load_scenario(path)
    with fake_plant(hub, lifecycles, scenario) as plant:
        proc = start_agent(spawn, plant, path, "--replay-wait-s", "0.5")
        plant.start()
        assert plant.last is not None
        for _ in range(5):  # corrupted or forged: more than LayoutWatch's evidence, too late
            plant.step_pub.put(widened(plant.last, 1))
        report = finish_agent(plant, proc)
        assert [c.step for c in plant.applied] == list(range(scenario.steps))
    assert report["rejected"] == {"wrong_shape": 5}


def test_real_plant_agent_and_replay_processes_reproduce_dqpid_sim(
    tmp_path: Path, hub: Hub, spawn: Spawn, lifecycles: Lifecycles
) -> None:
    path = write_scenario(tmp_path, steps=30)
    scenario = load_scenario(path)
    reference = run_inprocess(scenario)
    run = hub.run
    with Subscription(hub.session, topics.agent_gains(run, AGENT), GainCommand) as gains, \
            Subscription(hub.session, topics.plant_state(run, PLANT), PlantState) as states, \
            Publisher(hub.session, topics.control(run)) as control:
        procs = [spawn(name, "--scenario", str(path)) for name in ("replay", "plant", "agent")]
        for proc in procs:
            lifecycles.wait_for(proc.name, "ready", proc=proc)
        assert control.wait_matched(15.0)
        control.put(RunControl(action="start", run_id=run))
        lifecycles.wait_for("agent", "stopping", timeout_s=60.0, proc=procs[-1])
        sent = [gains.inbox.get(timeout=5.0).message.gains for _ in range(scenario.steps)]
        ticks = [states.inbox.get(timeout=5.0).message for _ in range(10 * scenario.steps)]
    arrays = reference.trace.arrays()
    assert np.array_equal(np.array(sent), arrays["gains"][::scenario.timing.ticks_per_step])
    assert np.array_equal(np.array([s.y_filt for s in ticks]), arrays["y_filt"])
    assert np.array_equal(np.array([s.u for s in ticks]), arrays["u"])
