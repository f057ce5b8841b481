"""The plant service as a real process on 127.0.0.1, driven from the test's own session.

Lockstep: every StepResult and PlantState equals an in-process `ControlLoop` with the same seed
stream, bit for bit; hostile GainCommands are counted by reason and never reach the actuators.
Realtime: the plant keeps ticking without an agent, marks the command gap and holds the safe
gains. A non-finite simulator state fails the run cleanly.
"""

from __future__ import annotations

import json
import math
import queue
import signal
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import pytest
import zenoh

from dqpid import topics
from dqpid.bus import Publisher, Subscription
from dqpid.plants.loop import ControlLoop
from dqpid.plants.loop import StepResult as LoopStep
from dqpid.schemas.messages import (
    GainCommand,
    Message,
    PlantState,
    RunControl,
    StepResult,
    encode_message,
)
from dqpid.schemas.scenario import Scenario, load_scenario
from dqpid.seeding import stream
from tests.services.conftest import Hub, Lifecycles, ServiceProcess, Spawn

pytestmark = [pytest.mark.integration, pytest.mark.timeout(60)]

PLANT, AGENT, INDEX = "plant1", "agent1", 1
BASE_TOML = """
name = "plant-service-test"
seed = 77
steps = 5
{extra}
[plant]
kind = "husky"
{plant_extra}
[setpoint]
v_x = 0.4
w_z = -0.2
{after}
"""


def write_scenario(tmp_path: Path, plant_extra: str = "", extra: str = "",
                   after: str = "") -> Path:
    path = tmp_path / "scenario.toml"
    path.write_text(BASE_TOML.format(plant_extra=plant_extra, extra=extra, after=after))
    return path


@dataclass
class Driver:
    """The test's side of the plant: start, GainCommands in, StepResults and PlantStates out."""

    hub: Hub
    states: Subscription[PlantState]
    results: Subscription[StepResult]
    gains_pub: Publisher
    control_pub: Publisher

    def put(self, payload: Message | bytes) -> None:
        """Raw put on the gains key (BLOCK), so hostile bytes take the same path as commands."""
        data = payload if isinstance(payload, bytes) else encode_message(payload)
        self.hub.session.put(topics.agent_gains(self.hub.run, AGENT), data,
                             congestion_control=zenoh.CongestionControl.BLOCK)

    def command(self, step: int, gains: Any, **fields: Any) -> None:
        msg = GainCommand(agent_id=AGENT, plant_id=PLANT, step=step,
                          gains=tuple(float(g) for g in gains), t_ns=0)
        self.put(msgspec.structs.replace(msg, **fields))

    def start(self) -> StepResult:
        assert self.control_pub.wait_matched(15.0) and self.gains_pub.wait_matched(15.0)
        self.control_pub.put(RunControl(action="start", run_id=self.hub.run))
        return self.result()

    def result(self, timeout_s: float = 20.0) -> StepResult:
        return self.results.inbox.get(timeout=timeout_s).message

    def tick_states(self, n: int, timeout_s: float = 20.0) -> list[PlantState]:
        return [self.states.inbox.get(timeout=timeout_s).message for _ in range(n)]


@pytest.fixture
def driver(hub: Hub) -> Iterator[Driver]:
    run = hub.run
    with Subscription(hub.session, topics.plant_state(run, PLANT), PlantState) as states, \
            Subscription(hub.session, topics.plant_step(run, PLANT), StepResult) as results, \
            Publisher(hub.session, topics.agent_gains(run, AGENT)) as gains_pub, \
            Publisher(hub.session, topics.control(run)) as control_pub:
        yield Driver(hub, states, results, gains_pub, control_pub)


def start_plant(spawn: Spawn, lifecycles: Lifecycles, scenario: Path, *args: str) -> ServiceProcess:
    proc = spawn("plant", "--scenario", str(scenario), "--index", str(INDEX), *args)
    lifecycles.wait_for("plant", "ready", proc=proc)
    return proc


def stop_plant(proc: ServiceProcess, lifecycles: Lifecycles) -> dict[str, Any]:
    """SIGTERM, exit 0, and the final report (rejected by reason, counters)."""
    proc.signal(signal.SIGTERM)
    assert proc.wait(20.0) == 0, proc.stderr()
    report: dict[str, Any] = json.loads(lifecycles.wait_for("plant", "stopped").detail)
    return report


def reference_loop(scenario: Scenario) -> tuple[ControlLoop, StepResult]:
    loop = ControlLoop(scenario, seed=stream(scenario.seed, "plant", INDEX))
    obs = loop.reset()
    return loop, StepResult.from_observation(obs, plant_id=PLANT, step=0, t_ns=0)


def observation_of(res: StepResult) -> tuple[Any, ...]:
    return (res.plant_id, res.step, res.t_ns, res.y, res.ref, res.ref_step, res.e_start,
            res.e_ticks)


def expected_result(res: LoopStep, step: int) -> StepResult:
    return StepResult.from_observation(res.observation(), plant_id=PLANT, step=step,
                                       t_ns=step * 1_000_000_000)  # 10 ticks of 0.1 s per step


def check_states(states: list[PlantState], res: LoopStep, first_tick: int) -> None:
    """The ticks of one step, in order, equal the in-process loop's rows bit for bit."""
    assert [s.tick for s in states] == list(range(first_tick, first_tick + len(res.t_s)))
    for j, s in enumerate(states):
        assert s.plant_id == PLANT
        assert s.y_filt == tuple(res.y_filt[j]) and s.y_raw == tuple(res.y_raw[j])
        assert s.u == tuple(res.u[j]) and s.ref == tuple(res.ref[j])
        assert (s.x_m, s.y_m, s.z_m, s.yaw_rad, s.roll_rad, s.pitch_rad) == tuple(res.pose[j])
        assert s.gains == tuple(res.gains[j])


@pytest.mark.parametrize("pace", [0.0, 40.0], ids=["unpaced", "paced"])
def test_lockstep_matches_an_inprocess_loop_bit_for_bit(
    tmp_path: Path, spawn: Spawn, lifecycles: Lifecycles, driver: Driver, pace: float
) -> None:
    # Measurement noise on: the seed stream matters. Paced, the same ticks come out, each
    # stamped when it went out (a tick apart), where unpaced a step's ticks share one stamp.
    path = write_scenario(tmp_path, after=f"[services]\npace = {pace}")
    scenario = load_scenario(path)
    proc = start_plant(spawn, lifecycles, path)
    loop, first = reference_loop(scenario)
    assert observation_of(driver.start()) == observation_of(first)
    rng = np.random.default_rng(5)
    for k in range(scenario.steps):
        gains = rng.uniform(0.0, 3.0, size=4)
        driver.command(k, gains)
        res = loop.step(gains)
        assert observation_of(driver.result()) == observation_of(expected_result(res, k + 1))
        states = driver.tick_states(10)
        check_states(states, res, first_tick=10 * k)
        stamps = np.diff([s.wall_t_ns for s in states])
        assert (stamps > 0).all() if pace else (stamps == 0).all()
        assert np.array_equal(res.gains[0], gains)
    driver.command(scenario.steps, gains)  # one more than the scenario's steps: refused
    assert driver.result().step == scenario.steps  # answered with the last result, not run
    report = stop_plant(proc, lifecycles)
    assert report["rejected"] == {"beyond_steps": 1}
    assert report["counters"]["steps"] == scenario.steps
    assert report["counters"]["ticks"] == 10 * scenario.steps
    assert driver.states.inbox.empty() and driver.results.inbox.empty()  # exactly 10 + 1 a step


def test_hostile_commands_are_counted_and_never_applied(
    tmp_path: Path, spawn: Spawn, lifecycles: Lifecycles, driver: Driver
) -> None:
    path = write_scenario(tmp_path)
    scenario = load_scenario(path)
    proc = start_plant(spawn, lifecycles, path)
    loop, first = reference_loop(scenario)
    assert observation_of(driver.start()) == observation_of(first)
    good = [0.8, 0.4, 1.2, 0.6]
    driver.command(0, good)
    res = loop.step(good)
    assert observation_of(driver.result()) == observation_of(expected_result(res, 1))
    driver.tick_states(10)
    driver.put(b"\x93\xa3not a message")  # random bytes on the gains key
    driver.command(1, [math.nan, 0.4, 1.2, 0.6])  # NaN: rejected when decoded
    hostile = [[-0.1, 0.4, 1.2, 0.6], [0.8, scenario.agent.gain_max + 1.0, 1.2, 0.6],
               [0.8, 0.4, 1.2]]  # negative, above gain_max, wrong length
    for k, gains in enumerate(hostile, start=1):
        driver.command(k, gains)  # the step runs, with the good gains still in force
        res = loop.step(None)
        assert observation_of(driver.result()) == observation_of(expected_result(res, k + 1))
        states = driver.tick_states(10)
        check_states(states, res, first_tick=10 * k)
        assert all(s.gains == tuple(good) for s in states)
    driver.command(4, [2.0] * 4, plant_id="plant9")
    driver.command(4, [2.0] * 4, agent_id="intruder")
    for step in (7, 0):  # a future step, a step already run: not applied, the last result again
        driver.command(step, [2.0] * 4)
        assert observation_of(driver.result()) == observation_of(expected_result(res, 4))
    newer = [1.5, 0.2, 0.9, 0.3]
    driver.command(4, newer)
    res = loop.step(newer)
    assert observation_of(driver.result()) == observation_of(expected_result(res, 5))
    assert all(s.gains == tuple(newer) for s in driver.tick_states(10))
    report = stop_plant(proc, lifecycles)
    assert report["rejected"] == {
        "malformed": 1, "non_finite": 1, "gains_negative": 1, "gains_above_max": 1,
        "gains_wrong_length": 1, "wrong_plant": 1, "wrong_agent": 1, "future_step": 1,
        "duplicate_step": 1,
    }
    assert report["counters"]["republished"] == 2 and report["counters"]["steps"] == 5
    assert driver.states.inbox.empty() and driver.results.inbox.empty()


def test_a_non_finite_plant_state_fails_the_service_cleanly(
    tmp_path: Path, spawn: Spawn, lifecycles: Lifecycles, driver: Driver
) -> None:
    # Noise this large overflows the measurement to inf, so the PID output becomes NaN.
    path = write_scenario(tmp_path, plant_extra="noise_v_mps = 1.7e308")
    proc = start_plant(spawn, lifecycles, path)
    driver.start()
    driver.command(0, [1.0, 1.0, 1.0, 1.0])
    failed = lifecycles.wait_for("plant", "failed", proc=None)
    assert "not finite" in failed.detail
    assert proc.wait(20.0) == 1


def test_realtime_plant_runs_without_an_agent_and_holds_safe_gains(
    tmp_path: Path, spawn: Spawn, lifecycles: Lifecycles, driver: Driver
) -> None:
    safe = (0.5, 0.5, 0.5, 0.5)
    path = write_scenario(tmp_path, extra=f'safe_gains = {list(safe)}\nmode = "realtime"',
                          after="[timing]\ntime_scale = 20.0")
    scenario = load_scenario(path)
    proc = start_plant(spawn, lifecycles, path, "--command-timeout-steps", "2")
    driver.start()
    states: list[PlantState] = []
    results: list[StepResult] = []

    def until_step(k: int) -> None:
        while not results or results[-1].step < k:
            results.append(driver.result())
        while len(states) < 10 * results[-1].step:
            states.extend(driver.tick_states(1))

    until_step(4)  # no agent at all: the plant keeps stepping
    assert [r.step for r in results] == list(range(1, 5))
    commanded = (1.1, 0.3, 0.7, 0.2)
    driver.command(results[-1].step, commanded)
    until_step(10)  # the command is applied, then a second gap starts (no more commands)
    report = stop_plant(proc, lifecycles)
    while True:  # everything published before the stop
        try:
            states.append(driver.states.inbox.get(timeout=0.5).message)
        except queue.Empty:
            break
    gains = [s.gains for s in states]
    assert gains[0] == (0.0,) * 4  # reset gains until the first gap
    first_safe = gains.index(safe)
    assert first_safe == 20  # the first gap: after 2 steps without a command
    first_cmd = gains.index(commanded)
    assert first_cmd > first_safe and safe in gains[first_cmd:]  # the second gap holds safe
    assert report["counters"]["gaps"] == 2 and report["rejected"] == {}
    details = [lc.detail for lc in lifecycles.seen if lc.service == "plant"]
    assert sum("command gap:" in d for d in details) == 2
    assert sum("command gap ended" in d for d in details) == 1
    check_realtime_against_ticks(scenario, states, results)
    # Each tick went out when it happened (a step's ticks no longer share one stamp).
    assert (np.diff([s.wall_t_ns for s in states]) > 0).all()


def check_realtime_against_ticks(
    scenario: Scenario, states: list[PlantState], results: list[StepResult]
) -> None:
    """A one-tick-a-call loop fed each tick's gains reproduces every tick and StepResult."""
    timing = msgspec.structs.replace(scenario.timing, ticks_per_step=1)
    loop = ControlLoop(msgspec.structs.replace(scenario, timing=timing),
                       seed=stream(scenario.seed, "plant", INDEX))
    loop.reset()
    assert [s.tick for s in states] == list(range(len(states)))
    ticks = []
    for s in states:
        res = loop.step(s.gains)
        check_states([s], res, first_tick=s.tick)
        ticks.append(res)
    for r in results:
        step_ticks = ticks[10 * (r.step - 1):10 * r.step]
        assert r.y == tuple(step_ticks[-1].y_filt[-1])
        assert r.ref_step == tuple(step_ticks[0].ref[0])
        assert r.e_start == tuple(step_ticks[0].e_start)
        assert r.e_ticks == tuple(tuple(t.ref[0] - t.y_filt[0]) for t in step_ticks)
