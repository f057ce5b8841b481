"""The adaptation scenarios and the tool that measures whether their plant changes are material."""

from __future__ import annotations

import argparse
import itertools
from collections.abc import Sequence
from pathlib import Path

import msgspec
import pytest

from dqpid.analysis.adaptation import (
    LAST_PHASE_MIN_S,
    gain_ratio,
    markdown,
    measure,
    parse_change,
    phase_iae,
    phases,
)
from dqpid.plants.tuning import grid_search_gains
from dqpid.schemas.plant import PlantChange
from dqpid.schemas.scenario import Scenario, load_scenario, scenario_from_dict

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"


@pytest.mark.parametrize("name", ["husky-adapt", "quadrotor-adapt"])
def test_adaptation_scenarios_load_and_keep_their_promises(name: str) -> None:
    s = load_scenario(SCENARIOS / f"{name}.toml")
    segments = s.setpoint.segments()
    end_s = s.steps * s.step_s
    lengths = [b.t_s - a.t_s for a, b in itertools.pairwise(segments)]
    lengths.append(end_s - segments[-1].t_s)
    assert all(20 <= n <= 60 for n in lengths), lengths
    for dof, u_max in zip(("v_x", "w_z"), s.timing.u_max, strict=True):
        values = {getattr(g, dof) for g in segments}
        assert min(values) < 0 < max(values) and len({abs(v) for v in values}) >= 3
        if s.plant.kind == "husky":  # the command is cmd_vel itself: reachable within u_max
            assert max(abs(v) for v in values) < u_max
    changes = s.plant.changes
    assert changes and all(0 < c.t_s < end_s for c in changes)
    assert end_s - max(c.t_s for c in changes) >= LAST_PHASE_MIN_S


def tiny_tuner(scenario: Scenario, changes: Sequence[PlantChange]) -> Sequence[float]:
    return grid_search_gains(scenario, kp_grid=(0.5, 4.0), ki_grid=(0.5, 8.0), duration_s=5.0,
                             refine=False, changes=changes).gains


def tiny_husky(steps: int = 20, change_s: float = 10.0) -> Scenario:
    return scenario_from_dict({
        "name": "tiny-adapt", "steps": steps,
        "plant": {"kind": "husky", "changes": [{"t_s": change_s, "kind": "delay", "value": 3}]},
        "setpoint": {"schedule": [{"t_s": 0, "v_x": 0.3, "w_z": 0.4},
                                  {"t_s": 6, "v_x": -0.2, "w_z": -0.4},
                                  {"t_s": 14, "v_x": 0.5, "w_z": 0.2}]},
    })


def test_phases_tune_each_plant_from_the_changes_so_far() -> None:
    s = tiny_husky()
    before, after = phases(s, tiny_tuner)
    assert (before.start_s, before.end_s, before.changes) == (0.0, 10.0, ())
    assert (after.start_s, after.end_s) == (10.0, 20.0)
    assert after.changes == s.plant.changes
    assert before.oracle != after.oracle  # the delay moves the oracle (as in test_tuning)


def test_phase_iae_adds_up_to_the_whole_run_and_matches_the_inprocess_baseline() -> None:
    from dqpid.inprocess import run_inprocess

    s = tiny_husky()
    schedule = phases(s, tiny_tuner)
    gains = (1.0, 2.0, 1.5, 2.5)
    per_phase = phase_iae(s, 3, schedule, gains)
    assert per_phase.shape == (2, 2) and (per_phase > 0).all()
    fixed = msgspec.structs.replace(s, seed=3, tuned_gains=gains)
    summary = run_inprocess(fixed, baseline="fixed-tuned").summary
    iae = summary["metrics"]["iae"]
    assert per_phase.sum(axis=0).tolist() == pytest.approx([iae["v_x"], iae["w_z"]], rel=1e-9)


def test_the_tool_runs_on_a_tiny_variant() -> None:
    s = tiny_husky()
    rows = measure(s, [1, 2], tune=tiny_tuner, autotune=(4.0, 8.0, 4.0, 8.0))
    assert [(r.dof, r.change) for r in rows] == [("v_x", "10 s delay 3"), ("w_z", "10 s delay 3")]
    for r in rows:
        assert r.gain_ratio == gain_ratio(r.before, r.after) >= 1.0
        assert r.iae_ratio_after == r.iae_fixed_after / r.iae_oracle_after
        assert r.after_s == 10.0 and r.autotune == (4.0, 8.0)
    assert max(r.gain_ratio for r in rows) > 1.0
    table = markdown(rows, [1, 2]).splitlines()
    assert len(table) == 2 + len(rows) and "seeds 1..2" in table[0]
    assert table[2].startswith("| tiny-adapt | 10 s delay 3 | v_x |")


def test_gain_ratio_is_the_largest_factor_either_way() -> None:
    assert gain_ratio((2.0, 1.0), (1.0, 3.0)) == 3.0
    assert gain_ratio((2.0, 0.0), (2.0, 0.0)) == 1.0
    assert gain_ratio((2.0, 0.0), (2.0, 0.1)) == float("inf")


def test_changes_on_the_command_line_are_validated() -> None:
    assert parse_change("380:delay:2") == PlantChange(t_s=380.0, kind="delay", value=2)
    for bad in ("380:delay:2.5", "380:wind:1", "380:delay"):
        with pytest.raises(argparse.ArgumentTypeError):
            parse_change(bad)
