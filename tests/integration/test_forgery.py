"""Forged messages from a second Zenoh session, at step 50 of a default lockstep run.

The forgeries are the ones that ended, drove or poisoned a run on an open bus: a StepResult
with step 10**9, a Lifecycle "agent0 stopping done", a replay query storing a transition with
seq 10**12, zero-gain GainCommands for the next steps, and a control "stop".

- Default `dqpid run` (secured): a session without credentials cannot even open; one with the
  run's observer credentials (OUT/credentials.json) sends every forgery, and the hub's access
  rules drop them all: the run's metrics are exactly `dqpid sim`'s for the same seed (which an
  unattacked lockstep run equals, tests/integration/test_determinism.py), and no service saw
  anything to reject.
- `dqpid run --insecure`: the same forgeries from an unauthenticated peer reach the services,
  and none ends the run early, lets it exit 0 with steps undone or changes what it learns: the
  StepResult, the "done", the replay query, the gains and the stop carry no seal of the run
  and are refused as "unsealed"; each is counted where it was refused, and the metrics are
  still `dqpid sim`'s. (What the content checks behind the seals refuse, such as the seq
  beyond the run's steps, is tested against the services' logic directly.)

Each test prints a FIGURES line (docs/reliability.md quotes them).
"""

from __future__ import annotations

from pathlib import Path

import pytest
import zenoh

from dqpid import topics
from dqpid.bus import open_session, zenoh_config
from dqpid.errors import BusError
from dqpid.inprocess import run_inprocess
from dqpid.schemas.examples import example_transition
from dqpid.schemas.messages import (
    GainCommand,
    Lifecycle,
    PlantState,
    RunControl,
    SampleRequest,
    StepResult,
    encode_message,
)
from tests.integration.conftest import Launch
from tests.integration.run_harness import DqpidRun, bus_probe, scenario_variant
from tests.integration.test_determinism import assert_close

pytestmark = [pytest.mark.integration, pytest.mark.timeout(150)]

AT_STEP = 50
ZERO_GAIN_STEPS = 20  # GainCommands with zero gains for the steps after AT_STEP


def forge(session: zenoh.Session, run_id: str, at: int) -> None:
    """Every forgery once (the gains for the next ZERO_GAIN_STEPS steps)."""
    session.put(topics.plant_step(run_id, "plant0"), encode_message(StepResult(
        plant_id="plant0", step=10**9, t_ns=0, y=(0.0, 0.0), ref=(0.0, 0.0),
        ref_step=(0.0, 0.0), e_start=(0.0, 0.0), e_ticks=((0.0, 0.0),))))
    session.put(topics.lifecycle(run_id, "agent", "agent0"), encode_message(Lifecycle(
        service="agent", id="agent0", state="stopping", detail="done")))
    poison = SampleRequest(learner_id="agent0", n=0, seed=0,
                           store=(example_transition(seq=10**12, source="agent0"),))
    list(session.get(topics.replay_sample(run_id, "agent0"), payload=encode_message(poison),
                     timeout=2.0))
    for k in range(at, at + ZERO_GAIN_STEPS):
        session.put(topics.agent_gains(run_id, "agent0"), encode_message(GainCommand(
            agent_id="agent0", plant_id="plant0", step=k, gains=(0.0,) * 4, t_ns=0)))
    session.put(topics.control(run_id), encode_message(RunControl(action="stop",
                                                                  run_id=run_id)))


def attack(run: DqpidRun) -> int:
    """Wait on the bus for step AT_STEP, forge from the probe's session; the step it was at."""
    with bus_probe(run) as probe:
        probe.wait_step("agent0", AT_STEP, run)
        forge(probe.session, probe.run_id, probe.steps["agent0"] + 1)
        probe.poll()
        return probe.steps["agent0"]


def test_forgeries_leave_a_secured_run_exactly_as_unattacked(launch: Launch,
                                                              tmp_path: Path) -> None:
    run = launch(scenario_variant("husky", tmp_path / "husky.toml"), "--quiet")
    info = run.wait_state("starting")
    no_credentials = zenoh_config("client", [], [info["hub"]])
    with pytest.raises(BusError), open_session(no_credentials):  # no session at all
        pass
    at = attack(run)
    steps = run.scenario().steps
    assert at < steps, "the run ended before the forgeries"
    assert run.wait(120) == 0, run.stderr()
    summary = run.summary()
    assert summary["secured"] is True and summary["steps_done"] == steps
    sim = run_inprocess(run.scenario()).summary
    for key in ("metrics", "metrics_raw", "sim_time_s"):
        assert_close(summary[key], sim[key], key)
    for key in ("final_gains", "initial_gains", "max_depth", "tables", "centroids",
                "reward_first_quarter", "reward_last_quarter"):
        assert_close(summary["agent"][key], sim["agent"][key], f"agent.{key}")
    assert summary["rejected"] == {}  # the hub dropped every forgery before any service
    ticks = [m.tick for m in run.recording().of_type(PlantState)]
    assert ticks == list(range(steps * 10))
    print(f"FIGURES forgery secured: forged at step {at} of {steps}, exit 0, metrics equal "
          f"dqpid sim's, rejected {summary['rejected']}")


def test_forgeries_on_an_open_bus_neither_end_the_run_nor_pass_unnoticed(
    launch: Launch, tmp_path: Path,
) -> None:
    run = launch(scenario_variant("husky", tmp_path / "husky.toml"), "--quiet", "--insecure")
    assert not (run.out / "credentials.json").exists()
    at = attack(run)
    steps = run.scenario().steps
    assert at < steps, "the run ended before the forgeries"
    assert run.wait(120) == 0, run.stderr()
    assert "--insecure" in run.stderr()  # the one warning line
    summary = run.summary()
    assert summary["secured"] is False
    assert summary["steps_done"] == steps and summary["failed"] is None
    ticks = [m.tick for m in run.recording().of_type(PlantState)]
    assert ticks == list(range(steps * 10))  # every step ran, once
    services = summary["services"]
    # Refused at the edges, each where it arrived: without the run's seal (dqpid.bus.seal).
    assert services["agent0"]["rejected"] == {"unsealed": 2}  # the StepResult, the stop
    assert services["plant0"]["rejected"] == {"unsealed": ZERO_GAIN_STEPS + 1}  # gains, stop
    assert services["replay0"]["rejected"] == {"unsealed": 1}  # the seq 10**12
    assert summary["supervisor"]["rejected"] == {"unsealed": 1}  # the "done"
    sim = run_inprocess(run.scenario()).summary
    for key in ("metrics", "metrics_raw", "sim_time_s"):
        assert_close(summary[key], sim[key], key)
    print(f"FIGURES forgery insecure: forged at step {at} of {steps}, exit 0, "
          f"{summary['steps_done']}/{steps} steps, metrics equal dqpid sim's; rejected "
          f"{summary['rejected']}")
