"""The warm-start page's per-phase oracle and recovery times, on a tiny adaptation scenario."""

from __future__ import annotations

from collections.abc import Sequence

import msgspec
import numpy as np
import pytest

from dqpid.analysis.adaptation import phase_iae
from dqpid.analysis.warm_start import (
    ORACLE,
    measure,
    oracle_runs,
    recovery,
    render,
    run_job_with_steps,
)
from dqpid.plants.tuning import grid_search_gains
from dqpid.schemas.plant import PlantChange
from dqpid.schemas.scenario import Scenario, scenario_from_dict, scenario_to_toml


def tiny_tuner(scenario: Scenario, changes: Sequence[PlantChange]) -> Sequence[float]:
    return grid_search_gains(scenario, kp_grid=(0.5, 4.0), ki_grid=(0.5, 8.0), duration_s=5.0,
                             refine=False, changes=changes).gains


TINY = scenario_from_dict({
    "name": "tiny-adapt", "steps": 30,
    "plant": {"kind": "husky", "changes": [{"t_s": 12.0, "kind": "delay", "value": 3}]},
    "setpoint": {"schedule": [{"t_s": 0, "v_x": 0.3, "w_z": 0.4},
                              {"t_s": 8, "v_x": -0.2, "w_z": -0.4}]},
})


def test_the_oracle_run_switches_gains_per_phase_and_its_steps_add_up() -> None:
    runs, schedule = oracle_runs(TINY, [1, 2], tune=tiny_tuner)
    assert [(p.start_s, p.end_s) for p in schedule] == [(0.0, 12.0), (12.0, 30.0)]
    for seed, run in zip((1, 2), runs, strict=True):
        steps = np.asarray(run["step_iae"]["metrics"])
        assert steps.shape == (30, 2)
        iae = run["metrics"]["iae"]
        assert steps.sum(axis=0) == pytest.approx([iae["v_x"], iae["w_z"]], rel=1e-9)
        per_phase = [[p["iae"][d] for d in ("v_x", "w_z")] for p in run["metrics"]["phases"]]
        assert np.array(per_phase) == pytest.approx(phase_iae(TINY, seed, schedule), rel=1e-9)
    # the seeds change the noise only: different runs of the same gains
    assert runs[0]["metrics"]["iae"] != runs[1]["metrics"]["iae"]
    # against itself, the oracle never leaves the bound
    rec = recovery(runs, runs, schedule, TINY.step_s)
    assert [c["change"] for c in rec["metrics"]] == ["12 s delay 3"]
    assert rec["metrics"][0]["v_x"]["per_seed"] == [0.0, 0.0]


def test_sweep_runs_carry_their_steps_in_learning_time_after_the_autotune_prefix() -> None:
    runs, schedule = oracle_runs(TINY, [1], tune=tiny_tuner)
    held = msgspec.structs.replace(TINY, seed=1, tuned_gains=schedule[0].oracle)
    fixed = msgspec.json.decode(run_job_with_steps(scenario_to_toml(held), "fixed-tuned"))
    steps = np.asarray(fixed["step_iae"]["metrics"])
    assert steps.shape == (30, 2)
    assert steps.sum(axis=0) == pytest.approx(
        [fixed["metrics"]["iae"][d] for d in ("v_x", "w_z")], rel=1e-9)
    # before the change it is the oracle run itself, step for step
    assert steps[:12] == pytest.approx(np.asarray(runs[0]["step_iae"]["metrics"])[:12],
                                       rel=1e-12)
    tuned = msgspec.json.decode(run_job_with_steps(scenario_to_toml(held), "fixed-autotune"))
    assert np.asarray(tuned["step_iae"]["metrics"]).shape == (30, 2)  # the 80 s prefix left out
    assert tuned["autotune"]["t1_s"] == 80.0

    rec = recovery([tuned], runs, schedule, TINY.step_s)
    for signal in ("metrics", "metrics_raw"):
        (change,) = rec[signal]
        assert change["phase_s"] == 18.0
        for dof in ("v_x", "w_z"):
            (t,) = change[dof]["per_seed"]
            assert t is None or 0.0 <= t <= 18.0
    data = {"tiny-adapt": {"changes": 1, "oracle": [
        {"t0_s": p.start_s, "t1_s": p.end_s, "change": "", "gains": list(p.oracle)}
        for p in schedule], "rows": {
            "fixed-autotune": {**measure([tuned]), "recovery": rec},
            "adaptive": {**measure([tuned]), "recovery": rec},
            ORACLE: measure(runs)}}}
    page = render(data, 1)
    assert "recovery after 12 s delay 3 (v / w)" in page
    assert "| oracle (per phase) |" in page and page.count(" – |") == 2
