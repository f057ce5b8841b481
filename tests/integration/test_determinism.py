"""Lockstep distributed runs are reproducible bit for bit and equal `dqpid sim`.

Two `dqpid run`s of the same scenario and seed (started together, so their processes
interleave differently on the shared cores) must record the same PlantState, StepResult,
GainCommand and AgentStatus payloads in the same order, byte for byte once the
wall-clock fields are zeroed; and their summary metrics must equal an in-process run's to 1e-9
(the per-tick gains and filtered measurements exactly), per plant phase too.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import pytest

from dqpid.inprocess import run_inprocess
from dqpid.schemas.messages import AgentStatus, GainCommand, PlantState, StepResult
from dqpid.schemas.plant import PlantChange
from dqpid.schemas.scenario import load_scenario, scenario_to_toml
from tests.integration.conftest import Launch
from tests.integration.run_harness import SCENARIOS, scenario_variant, wall_free_payloads

pytestmark = [pytest.mark.integration, pytest.mark.timeout(120)]

COMPARED = (PlantState, StepResult, GainCommand, AgentStatus)


def assert_close(a: Any, b: Any, where: str = "$") -> None:
    """Same structure; numbers equal to 1e-9 (absolute or relative)."""
    if isinstance(a, dict):
        assert isinstance(b, dict) and set(a) == set(b), f"{where}: keys {a.keys()} {b.keys()}"
        for k in a:
            assert_close(a[k], b[k], f"{where}.{k}")
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), where
        for i, (x, y) in enumerate(zip(a, b, strict=True)):
            assert_close(x, y, f"{where}[{i}]")
    elif isinstance(a, float) or isinstance(b, float):
        same = math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-9) or (math.isnan(a) and math.isnan(b))
        assert same, f"{where}: {a} != {b}"
    else:
        assert a == b, f"{where}: {a!r} != {b!r}"


def test_two_lockstep_runs_are_identical_and_equal_dqpid_sim(launch: Launch, tmp_path: Path,
                                                             ) -> None:
    # 40 steps of husky-schedule cross its first set-point change (t = 33 s).
    path = scenario_variant("husky-schedule", tmp_path / "det.toml", steps=40,
                            checkpoint_every=7)
    runs = [launch(path, "--quiet", name=n) for n in ("a", "b")]
    for run in runs:
        assert run.wait(90) == 0, run.stderr()
    a, b = (wall_free_payloads(run.recording(), COMPARED) for run in runs)
    assert set(a) == set(b)
    assert len(a["plant/plant0/state"]) == 400 and len(a["agent/agent0/gains"]) == 40
    stored = [run.summary()["services"]["agent0"]["counters"]["replay_stored"] for run in runs]
    assert stored[0] == stored[1] > 0  # the replay path was exercised, the same way
    for topic in a:
        assert a[topic] == b[topic], f"{topic} differs between two runs of the same seed"

    summary = runs[0].summary()
    sim = run_inprocess(runs[0].scenario())
    for key in ("metrics", "metrics_raw", "sim_time_s"):
        assert_close(summary[key], sim.summary[key], key)
    for key in ("final_gains", "initial_gains", "max_depth", "tables", "centroids",
                "reward_first_quarter", "reward_last_quarter"):
        assert_close(summary["agent"][key], sim.summary["agent"][key], f"agent.{key}")
    states = sorted(runs[0].recording().of_type(PlantState), key=lambda s: s.tick)
    arrays = sim.trace.arrays()
    assert np.array_equal(np.array([s.gains for s in states]), arrays["gains"])
    assert np.array_equal(np.array([s.y_filt for s in states]), arrays["y_filt"])


def test_a_lockstep_run_splits_into_the_plant_phases_of_dqpid_sim(launch: Launch,
                                                                  tmp_path: Path) -> None:
    """The supervisor rebuilds the summary from the recording: its phases are dqpid sim's."""
    sc = load_scenario(SCENARIOS / "husky-schedule.toml")
    # 12.05 s lies inside a tick: the change applies at the next tick's start, 12.1 s; the
    # 30-step run never reaches the schedule's own change at 400 s.
    changes = (*sc.plant.changes, PlantChange(t_s=12.05, kind="delay", value=2))
    sc = msgspec.structs.replace(sc, steps=30,
                                 plant=msgspec.structs.replace(sc.plant, changes=changes))
    path = tmp_path / "phases.toml"
    path.write_text(scenario_to_toml(sc))
    run = launch(path, "--quiet")
    assert run.wait(90) == 0, run.stderr()
    summary, sim = run.summary(), run_inprocess(run.scenario()).summary
    for key in ("metrics", "metrics_raw"):
        assert [(p["t0_s"], p["t1_s"]) for p in summary[key]["phases"]] == [
            (0.0, 12.1), (12.1, 30.0)]
        assert_close(summary[key]["phases"], sim[key]["phases"], f"{key}.phases")
    assert "IAE 12.1–30 s" in run.stdout()


@pytest.mark.parametrize(("mode", "no_harm"),
                         [("lockstep", False), ("realtime", False), ("lockstep", True)],
                         ids=["lockstep", "realtime", "lockstep-no-harm"])
def test_an_autotune_start_runs_distributed_as_in_process(launch: Launch, tmp_path: Path,
                                                          mode: str, no_harm: bool) -> None:
    """The plant runs the relay prefix, StepResult(0) carries its gains, the agent starts
    from them: lockstep equals dqpid sim to 1e-9, the no-harm guard's counts and incumbent
    too; realtime (fast) gets the same prefix."""
    sc = load_scenario(SCENARIOS / "husky-schedule.toml")
    guard = (dict(no_harm=True, nh_eval=4, nh_measure=1, nh_window=1, nh_detune_ki=0.4,
                  nh_change_measure=1, nh_descend=2, nh_trust=3.0, nh_probe=0.5)
             if no_harm else {})
    sc = msgspec.structs.replace(
        sc, steps=60 if no_harm else 30, mode=mode,
        timing=msgspec.structs.replace(sc.timing, time_scale=40.0),
        agent=msgspec.structs.replace(sc.agent, initial_gains="autotune", **guard))
    path = tmp_path / "autotune.toml"
    path.write_text(scenario_to_toml(sc))
    run = launch(path, "--quiet")
    assert run.wait(120) == 0, run.stderr()
    summary, sim = run.summary(), run_inprocess(run.scenario()).summary
    assert summary["autotune"]["ticks"] == sim["autotune"]["ticks"] == 800
    if mode == "realtime":  # same plant and noise stream, but the learner's timing differs
        assert summary["autotune"] == sim["autotune"]
        return
    for key in ("metrics", "metrics_raw", "sim_time_s", "autotune"):
        assert_close(summary[key], sim[key], key)
    for key in ("initial_gains", "final_gains", "tables", "reward_last_quarter"):
        assert_close(summary["agent"][key], sim["agent"][key], f"agent.{key}")
    if no_harm:
        nh = summary["agent"]["no_harm"]
        assert nh == sim["agent"]["no_harm"]
        assert sum(nh["reverts"]) + sum(nh["promotions"]) > 0  # the guard judged something


def test_a_three_dof_quadrotor_runs_distributed_as_in_process(launch: Launch,
                                                              tmp_path: Path) -> None:
    """quadrotor-3dof tunes v_x, v_z and w_z: every message carries three DOFs, and lockstep
    `dqpid run` equals `dqpid sim` to 1e-9 (per-tick gains and measurements exactly)."""
    path = scenario_variant("quadrotor-3dof", tmp_path / "q3.toml", steps=25)
    run = launch(path, "--quiet")
    assert run.wait(90) == 0, run.stderr()
    summary, sim = run.summary(), run_inprocess(run.scenario())
    assert run.scenario().dofs == ("v_x", "v_z", "w_z")
    for key in ("metrics", "metrics_raw", "sim_time_s"):
        assert_close(summary[key], sim.summary[key], key)
    assert list(summary["metrics"]["iae"]) == ["v_x", "v_z", "w_z"]
    for key in ("initial_gains", "final_gains", "gain_names", "tables",
                "reward_first_quarter", "reward_last_quarter"):
        assert_close(summary["agent"][key], sim.summary["agent"][key], f"agent.{key}")
    rec = run.recording()
    states = sorted(rec.of_type(PlantState), key=lambda s: s.tick)
    assert {len(s.ref) for s in states} == {3} and {len(s.gains) for s in states} == {6}
    arrays = sim.trace.arrays()
    for column in ("gains", "y_filt", "y_raw", "ref", "u"):
        assert np.array_equal(np.array([getattr(s, column) for s in states]), arrays[column])
    assert {len(c.gains) for c in rec.of_type(GainCommand)} == {6}
