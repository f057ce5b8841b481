"""Tuned DOFs come from the plant and the scenario: a 3-DOF quadrotor (v_x, v_z, w_z) through
the schema, the simulator, the control loop, the learner, the metrics and the summary."""

from __future__ import annotations

import tomllib
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dqpid.analysis.metrics import gain_names, tracking_metrics
from dqpid.errors import ConfigError, PlantError
from dqpid.inprocess import make_agent, run_inprocess
from dqpid.plants.loop import ControlLoop
from dqpid.plants.quadrotor import QuadrotorSim
from dqpid.plants.registry import PLANTS
from dqpid.plants.simulator import Commands, measure
from dqpid.schemas.messages import StepResult
from dqpid.schemas.plant import DEFAULT_DOFS, PLANT_DOFS, PlantConfig
from dqpid.schemas.scenario import (
    load_scenario,
    scenario_digest,
    scenario_from_dict,
    scenario_to_toml,
)
from dqpid.services.agent.step_check import step_problem

SCENARIOS = Path(__file__).resolve().parents[2] / "scenarios"
THREE = ("v_x", "v_z", "w_z")


def three_dof(**extra: Any) -> dict[str, Any]:
    """A short 3-DOF quadrotor scenario as a TOML table, with `extra` top-level keys."""
    return {"name": "q3", "steps": 4, "plant": {"kind": "quadrotor", "dofs": list(THREE)},
            "timing": {"u_max": [0.8, 2.0, 0.15]},
            "agent": {"state_scale": [1.0, 1.0, 1.0], "sigma_dof": [0.035] * 3},
            "setpoint": {"v_x": 0.1, "v_z": 0.2, "w_z": 0.2}, **extra}


def test_every_simulator_offers_the_dofs_the_schema_names_for_it() -> None:
    for kind, factory in PLANTS.items():
        assert factory.dofs == PLANT_DOFS[kind]  # type: ignore[attr-defined]
        assert set(DEFAULT_DOFS) <= set(PLANT_DOFS[kind])  # every old scenario still fits


def test_a_scenario_without_dofs_tunes_the_default_two_and_keeps_its_text() -> None:
    sc = load_scenario(SCENARIOS / "quadrotor.toml")
    assert sc.dofs == DEFAULT_DOFS and sc.n_dof == 2
    text = scenario_to_toml(sc)
    # The later keys at their defaults are left out: older scenarios keep their TOML and digest.
    assert "dofs" not in text and "v_z" not in text and "v_y" not in text
    assert scenario_from_dict(msgspec.to_builtins(sc)) == sc


def test_a_three_dof_scenario_round_trips_through_its_toml() -> None:
    sc = scenario_from_dict(three_dof())
    assert sc.dofs == THREE and sc.n_dof == 3
    again = scenario_from_dict(tomllib.loads(scenario_to_toml(sc)))
    assert again == sc and scenario_digest(again) == scenario_digest(sc)
    assert 'dofs = [\n    "v_x",\n    "v_z",\n    "w_z",\n]' in scenario_to_toml(sc)


@pytest.mark.parametrize(("change", "message"), [
    ({"plant": {"kind": "husky", "dofs": ["v_x", "v_z"]}},
     r"\$\.plant\.dofs: husky tunes a non-empty subset of \['v_x', 'w_z'\]"),
    ({"plant": {"kind": "quadrotor", "dofs": ["w_z", "v_x"]}}, r"in that order"),
    ({"plant": {"kind": "quadrotor", "dofs": []}}, r"non-empty"),
    ({"timing": {"u_max": [0.8, 0.15]}},
     r"\$\.timing\.u_max: needs one clamp per tuned DOF \(3: v_x, v_z, w_z\), got 2"),
    ({"agent": {"sigma_dof": [0.035] * 3}},
     r"\$\.agent\.state_scale: needs one value per tuned DOF \(3\), got 2"),
    ({"safe_gains": [0.5] * 4}, r"\$\.safe_gains: needs 6 finite gains >= 0 \(pi, 3 DOF\)"),
])
def test_a_bad_dof_setting_names_its_key(change: dict[str, Any], message: str) -> None:
    with pytest.raises(ConfigError, match=message):
        scenario_from_dict(three_dof(**change))


def test_a_set_point_of_an_untuned_dof_is_refused() -> None:
    with pytest.raises(ConfigError, match=r"\$\.setpoint\.v_z: v_z is not tuned"):
        scenario_from_dict({"name": "h", "plant": {"kind": "quadrotor"},
                            "setpoint": {"v_x": 0.1, "v_z": 0.3}})
    with pytest.raises(ConfigError, match=r"\$\.setpoint\.schedule\[1\]\.v_z: v_z is not tuned"):
        scenario_from_dict({"name": "h", "setpoint": {"schedule": [
            {"t_s": 0, "v_x": 0.1, "w_z": 0.0}, {"t_s": 5, "v_x": 0.1, "w_z": 0.0, "v_z": 1.0}]}})


def test_commands_go_to_the_slots_of_the_tuned_dofs() -> None:
    commands = Commands(PLANT_DOFS["quadrotor"], ("v_x", "w_z"), "quadrotor")
    assert commands.split((0.5, -0.1)) == (0.5, 0.0, -0.1)  # untuned v_z: no command
    assert Commands(PLANT_DOFS["quadrotor"], THREE, "quadrotor").split((1, 2, 3)) == (1, 2, 3)
    with pytest.raises(PlantError, match=r"expected 2 commands \(v_x, w_z\), got 3"):
        commands.split((0.5, 0.0, 0.1))
    with pytest.raises(PlantError, match=r"husky cannot tune \['v_z'\]"):
        Commands(PLANT_DOFS["husky"], ("v_x", "v_z"), "husky")


def test_a_tuned_climb_replaces_the_altitude_hold() -> None:
    held = QuadrotorSim(PlantConfig(kind="quadrotor"))
    climbing = QuadrotorSim(PlantConfig(kind="quadrotor", dofs=THREE))
    for sim in (held, climbing):
        assert sim.reset().z == pytest.approx(1.0, abs=0.02)  # both take off under the hold
    assert held.apply(0.0, 0.0).v_z == pytest.approx(0.0, abs=0.01)
    readings = [climbing.apply(0.0, 1.0, 0.0) for _ in range(10)]  # +1 m/s² for 1 s
    assert readings[-1].v_z == pytest.approx(1.0, rel=0.15)
    assert readings[-1].z > readings[0].z > 1.0
    assert measure(readings[-1], THREE) == (readings[-1].v_x, readings[-1].v_z,
                                            readings[-1].w_z)
    zero = QuadrotorSim(PlantConfig(kind="quadrotor", dofs=THREE))
    zero.reset()
    zs = [zero.apply(0.0, 0.0, 0.0).z for _ in range(5)]  # hover thrust: it keeps its height
    assert max(abs(z - zs[0]) for z in zs) < 0.05


def test_the_loop_steps_one_column_per_tuned_dof() -> None:
    sc = scenario_from_dict(three_dof())
    loop = ControlLoop(sc, 0)
    obs = loop.reset()
    assert obs.ref.tolist() == [0.1, 0.2, 0.2] and loop.n_gains == 6
    res = loop.step([0.5, 0.2, 1.0, 0.5, 0.5, 0.2])
    for column in (res.ref, res.y_raw, res.y_true, res.y_filt, res.u, res.u_applied):
        assert column.shape == (sc.timing.ticks_per_step, 3)
    assert res.ref[0].tolist() == [0.1, 0.2, 0.2]
    assert res.u[:, 1].max() > 0  # the climb PID acts on its own error
    assert res.pose.shape == (sc.timing.ticks_per_step, 6)
    with pytest.raises(PlantError, match=r"expected 6 gains \(3 DOF, pi\)"):
        loop.step([0.5] * 4)


def test_the_learner_and_the_summary_take_the_scenario_dofs() -> None:
    sc = scenario_from_dict(three_dof())
    assert make_agent(sc).n_dof == 3 and len(make_agent(sc).gains) == 6
    summary = run_inprocess(sc).summary
    for key in ("iae", "rmse", "settling_time_s"):
        assert list(summary["metrics"][key]) == list(THREE)
    assert summary["agent"]["gain_names"] == [f"{k}[{d}]" for d in THREE for k in ("k_p", "k_i")]


def test_metrics_name_their_columns_and_refuse_a_mismatch() -> None:
    t = np.arange(1, 11) * 0.1
    ref = np.tile([0.1, 0.2, 0.3], (10, 1))
    m = tracking_metrics(t, ref, ref * 0.5, 0.1, dofs=THREE)
    assert m["iae"] == pytest.approx({"v_x": 0.05, "v_z": 0.1, "w_z": 0.15})
    assert list(m["segments"][0]) == ["t_start_s", "duration_s", *THREE]
    with pytest.raises(ValueError, match=r"one column per DOF \(v_x, w_z\)"):
        tracking_metrics(t, ref, ref, 0.1)
    assert gain_names(9, dofs=THREE)[-3:] == ["k_p[w_z]", "k_i[w_z]", "k_d[w_z]"]


def test_an_agent_checks_a_step_result_against_its_scenario_dofs() -> None:
    row = (0.0, 0.0, 0.0)
    msg = StepResult(plant_id="plant0", step=1, t_ns=0, y=row, ref=row, ref_step=row,
                     e_start=row, e_ticks=(row,) * 10)
    assert step_problem(msg, 3) == ""
    assert step_problem(msg, 2) == "wrong_shape"


def test_the_env_observes_and_acts_on_every_tuned_dof() -> None:
    from dqpid.plants.env import DqpidEnv

    env = DqpidEnv(SCENARIOS / "quadrotor-3dof.toml", seed=3)
    assert env.observation_space.shape == (6,) and env.action_space.shape == (6,)
    obs, _ = env.reset()
    assert obs[3:].tolist() == [0.07, 0.2, 0.22]  # the first set point of each DOF
    obs, *_ = env.step(np.full(6, 0.5))
    assert obs.shape == (6,)


@settings(max_examples=12, deadline=None)
@given(chosen=st.lists(st.sampled_from(PLANT_DOFS["quadrotor"]), min_size=1, max_size=3,
                       unique=True),
       values=st.lists(st.floats(-0.5, 0.5, allow_nan=False), min_size=3, max_size=3))
def test_any_subset_of_the_plant_dofs_is_a_scenario_and_a_loop(chosen: list[str],
                                                               values: list[float]) -> None:
    dofs = [d for d in PLANT_DOFS["quadrotor"] if d in chosen]  # the plant's order
    n = len(dofs)
    raw = {"name": "q", "plant": {"kind": "quadrotor", "dofs": dofs, "hover_s": 0.5},
           "timing": {"u_max": [0.5] * n, "ticks_per_step": 2},
           "agent": {"state_scale": [1.0] * n, "sigma_dof": [0.035] * n},
           "setpoint": dict(zip(dofs, values, strict=False))}
    sc = scenario_from_dict(raw)
    assert scenario_from_dict(tomllib.loads(scenario_to_toml(sc))) == sc
    loop = ControlLoop(sc, 0)
    assert loop.reset().ref.tolist() == values[:n]
    res = loop.step([0.3] * (2 * n))
    assert res.y_true.shape == res.u_applied.shape == (2, n)
