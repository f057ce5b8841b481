"""Bring your own plant: `dqpid run` of a `[plant] kind = "external"` scenario plus
examples/first_order_plant.py, as two real processes on loopback.

Proves: the run starts no plant and waits; the example (which imports no dqpid) joins from the
run folder, runs every step in lockstep and in realtime, and both exit 0 with a summary whose
recording holds every tick and step of the plant; without a plant the run fails after
services.startup_timeout_s with one line that says how to start one.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from dqpid.schemas.messages import PlantState, StepResult
from tests.integration.conftest import Launch
from tests.integration.run_harness import REPO, scenario_variant

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]

EXAMPLE = REPO / "examples" / "first_order_plant.py"
STEPS = 12


def start_example(run_dir: Path, log: Path) -> subprocess.Popen[bytes]:
    """The example plant, as a user starts it (it waits for the run to appear in run_dir)."""
    with open(log, "wb") as out:
        return subprocess.Popen([sys.executable, str(EXAMPLE), "--run-dir", str(run_dir)],
                                stdout=out, stderr=subprocess.STDOUT, cwd=run_dir.parent)


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_the_example_plant_completes_a_run(mode: str, launch: Launch, tmp_path: Path) -> None:
    steps = STEPS if mode == "lockstep" else 3  # realtime: one wall second a step
    scenario = scenario_variant("first-order", tmp_path / "first-order.toml", steps=steps)
    run = launch(scenario, "--mode", mode, name="run")
    plant = start_example(run.out, tmp_path / "plant.log")
    try:
        code = run.wait(90)
        plant_code = plant.wait(30)
    finally:
        plant.kill()
    log = (tmp_path / "plant.log").read_text()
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
    pair = summary["plants"]["plant0"]
    assert pair["ticks_recorded"] == pair["ticks_expected"] == 10 * steps
    rec = run.recording()
    states = sorted(r.message.tick for r in rec.records if isinstance(r.message, PlantState))
    results = sorted(r.message.step for r in rec.records if isinstance(r.message, StepResult))
    assert states == list(range(10 * steps))
    assert results == list(range(steps + 1))
    assert sum(summary["recording"]["dropped"].values()) == 0


def test_without_a_plant_the_run_fails_in_one_line(launch: Launch, tmp_path: Path) -> None:
    scenario = scenario_variant("first-order", tmp_path / "first-order.toml", steps=3,
                                startup_timeout_s=2.0)
    run = launch(scenario, name="lonely")
    assert run.wait(60) == 1
    lines = [line for line in run.stderr().splitlines() if "no plant joined" in line]
    assert lines, run.stderr()
    assert "within 2 s (services.startup_timeout_s): plant0 never reported ready" in lines[0]
    assert f"--run-dir {run.out}" in lines[0]
