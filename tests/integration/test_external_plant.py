"""Bring your own plant: `dqpid run` of a `[plant] kind = "external"` scenario plus
examples/first_order_plant.py, as two real processes on loopback.

Proves: the run starts no plant and waits; the example (which imports no dqpid) joins from the
run folder, runs every step in lockstep and in realtime, and both exit 0 with a summary whose
recording holds every tick and step of the plant; a scenario tuning one DOF runs with the
example as it is (it reads plant.dofs); a plant that sends two values per DOF to that run (the
example as it was, two DOFs whatever the scenario) fails it at once, in one line naming the
lengths, and the plant says why and exits 1; a plant stopped by SIGTERM exits 143 and says so;
without a plant the run fails after services.startup_timeout_s with one line that says how to
start one.
"""

from __future__ import annotations

import signal
import subprocess
import sys
from pathlib import Path

import msgspec
import pytest

from dqpid.schemas.messages import PlantState, StepResult
from dqpid.schemas.scenario import load_scenario, scenario_to_toml
from tests.integration.conftest import Launch
from tests.integration.run_harness import REPO, DqpidRun, scenario_variant

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]

EXAMPLE = REPO / "examples" / "first_order_plant.py"
STEPS = 12


# The example as it was before it read plant.dofs: two DOFs whatever the scenario tunes (it
# reads the run's scenario, and so reports its digest, then tunes v_x and w_z anyway).
TWO_DOF_PLANT = """
import importlib.util, sys
spec = importlib.util.spec_from_file_location("first_order_plant", sys.argv[1])
mod = importlib.util.module_from_spec(spec)
sys.modules[spec.name] = mod
spec.loader.exec_module(mod)
read = mod.read_run_dir
def two_dofs(*args, **kwargs):
    bus = read(*args, **kwargs)
    bus["scenario"]["plant"]["dofs"] = ["v_x", "w_z"]
    bus["scenario"]["timing"]["u_max"] = [0.8, 0.8]
    return bus
mod.read_run_dir = two_dofs
sys.exit(mod.main(sys.argv[2:]))
"""


def start_example(run_dir: Path, log: Path, program: Path = EXAMPLE) -> subprocess.Popen[bytes]:
    """The example plant, as a user starts it (it waits for the run to appear in run_dir)."""
    launcher = [] if program == EXAMPLE else [str(EXAMPLE)]
    with open(log, "wb") as out:
        return subprocess.Popen([sys.executable, str(program), *launcher, "--run-dir",
                                 str(run_dir)],
                                stdout=out, stderr=subprocess.STDOUT, cwd=run_dir.parent)


def run_with_example(run: DqpidRun, log: Path) -> tuple[int, int, str]:
    """Start the example plant for `run`; (the run's exit code, the plant's, the plant's log)."""
    plant = start_example(run.out, log)
    try:
        code = run.wait(90)
        plant_code = plant.wait(30)
    finally:
        plant.kill()
    return code, plant_code, log.read_text()


def one_dof_scenario(dest: Path, steps: int) -> Path:
    """first-order.toml tuning v_x alone (one value each for the per-DOF keys)."""
    sc = load_scenario(REPO / "scenarios" / "first-order.toml")
    schedule = tuple(msgspec.structs.replace(seg, w_z=0.0) for seg in sc.setpoint.schedule)
    sc = msgspec.structs.replace(
        sc, steps=steps, plant=msgspec.structs.replace(sc.plant, dofs=("v_x",)),
        timing=msgspec.structs.replace(sc.timing, u_max=sc.timing.u_max[:1]),
        agent=msgspec.structs.replace(sc.agent, state_scale=sc.agent.state_scale[:1],
                                      sigma_dof=sc.agent.sigma_dof[:1]),
        setpoint=msgspec.structs.replace(sc.setpoint, w_z=0.0, schedule=schedule))
    dest.write_text(scenario_to_toml(sc))
    return dest


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_the_example_plant_completes_a_run(mode: str, launch: Launch, tmp_path: Path) -> None:
    steps = STEPS if mode == "lockstep" else 3  # realtime: one wall second a step
    scenario = scenario_variant("first-order", tmp_path / "first-order.toml", steps=steps)
    run = launch(scenario, "--mode", mode, name="run")
    code, plant_code, log = run_with_example(run, tmp_path / "plant.log")
    assert code == 0, run.stderr() + log
    assert plant_code == 0, log
    assert "waiting up to 60 s for plant0 to join" in run.stdout()
    pids = run.pids_json()
    assert pids is not None and "plant0" not in pids["services"]  # nothing started it here
    summary = run.summary()
    assert summary["failed"] is None and summary["steps_done"] == steps
    assert summary["services"]["plant0"]["remote"] is True
    assert summary["services"]["plant0"]["exit_code"] == 0
    assert summary["services"]["plant0"]["counters"]["steps"] == steps
    rec_of_pair = summary["plants"]["plant0"]["recording"]
    assert rec_of_pair["ticks_recorded"] == rec_of_pair["ticks_expected"] == 10 * steps
    assert rec_of_pair["missing_ticks"] == []
    rec = run.recording()
    states = sorted(r.message.tick for r in rec.records if isinstance(r.message, PlantState))
    results = sorted(r.message.step for r in rec.records if isinstance(r.message, StepResult))
    assert states == list(range(10 * steps))
    assert results == list(range(steps + 1))
    assert sum(summary["recording"]["dropped"].values()) == 0


def test_a_scenario_tuning_one_dof_runs_with_the_example(launch: Launch, tmp_path: Path) -> None:
    run = launch(one_dof_scenario(tmp_path / "one-dof.toml", STEPS), name="one-dof")
    code, plant_code, log = run_with_example(run, tmp_path / "plant.log")
    assert code == 0, run.stderr() + log
    assert plant_code == 0 and f"{STEPS} steps, {10 * STEPS} ticks" in log, log
    assert "the run completed" in log
    summary = run.summary()
    assert summary["failed"] is None and summary["steps_done"] == STEPS
    assert summary["services"]["agent0"]["rejected"] == {}
    results = list(run.recording().of_type(StepResult))
    assert len(results) == STEPS + 1 and {len(m.y) for m in results} == {1}


def test_a_plant_of_two_dofs_fails_a_one_dof_run_at_once_in_one_line(launch: Launch,
                                                                     tmp_path: Path) -> None:
    run = launch(one_dof_scenario(tmp_path / "one-dof.toml", STEPS), name="mismatch")
    program = tmp_path / "two_dof_plant.py"
    program.write_text(TWO_DOF_PLANT)
    plant = start_example(run.out, tmp_path / "plant.log", program)
    try:
        code = run.wait(90)  # it ends by itself: no step timeout, no startup timeout
        plant_code = plant.wait(30)
    finally:
        plant.kill()
    log = (tmp_path / "plant.log").read_text()
    reason = ("agent/agent0 stopped the run: plant0 sends per-DOF vectors of 2 values "
              "(StepResult y, ref, ref_step, e_start); this scenario tunes 1 DOF "
              '(plant.dofs = ["v_x"])')
    failed = [line for line in run.stderr().splitlines() if "FAILED after" in line]
    assert code == 1 and failed, run.stderr()
    assert failed[0].startswith(f"dqpid run: FAILED after 0 of {STEPS} steps: {reason}")
    assert "no learning step" not in run.stderr()
    summary = run.summary()
    assert summary["failed"].startswith(reason)
    assert summary["services"]["agent0"]["exit_code"] == 3  # not restarted: it would recur
    assert summary["services"]["agent0"]["restarts"] == 0
    assert plant_code == 1, log
    assert "0 steps, 0 ticks" in log and f"the run stopped: {reason}" in log


def test_a_plant_stopped_by_sigterm_says_so_and_exits_143(launch: Launch,
                                                          tmp_path: Path) -> None:
    scenario = scenario_variant("first-order", tmp_path / "first-order.toml", steps=100_000)
    run = launch(scenario, name="interrupted")
    plant = start_example(run.out, tmp_path / "plant.log")
    try:
        run.wait_state("running")  # the start went out: the plant joined and runs
        plant.send_signal(signal.SIGTERM)
        plant_code = plant.wait(30)
    finally:
        plant.kill()
    log = (tmp_path / "plant.log").read_text()
    assert plant_code == 128 + signal.SIGTERM, log
    assert "stopped by SIGTERM before the run ended" in log
    assert run.wait(90) == 1  # a plant is never restarted: its exit fails the run


def test_without_a_plant_the_run_fails_in_one_line(launch: Launch, tmp_path: Path) -> None:
    scenario = scenario_variant("first-order", tmp_path / "first-order.toml", steps=3,
                                startup_timeout_s=2.0)
    run = launch(scenario, name="lonely")
    assert run.wait(60) == 1
    lines = [line for line in run.stderr().splitlines() if "no plant joined" in line]
    assert lines, run.stderr()
    assert "within 2 s (services.startup_timeout_s): plant0 never reported ready" in lines[0]
    assert f"--run-dir {run.out}" in lines[0]
