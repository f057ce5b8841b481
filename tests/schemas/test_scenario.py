"""Scenario files: every shipped one loads, and every kind of mistake names file and key."""

from __future__ import annotations

import re
from pathlib import Path
from typing import Any

import pytest

from dqpid.core.params import ORIGINAL, RECOMMENDED
from dqpid.errors import ConfigError
from dqpid.schemas.messages import MAX_BATCH, MAX_TICKS_PER_STEP
from dqpid.schemas.scenario import load_scenario, scenario_from_dict, with_overrides
from dqpid.schemas.scenario_checks import MAX_STEPS

SCENARIOS = sorted((Path(__file__).parents[2] / "scenarios").glob("*.toml"))


@pytest.mark.parametrize("path", SCENARIOS, ids=lambda p: p.stem)
def test_shipped_scenarios_load(path: Path) -> None:
    scenario = load_scenario(path)
    assert scenario.name == path.stem
    assert scenario.steps >= 1


def test_preset_supplies_defaults_and_agent_table_overrides() -> None:
    s = scenario_from_dict({"name": "x", "preset": "original", "agent": {"gamma": 0.7}})
    assert s.agent.gamma == 0.7
    assert s.agent.factoring == ORIGINAL.factoring
    r = scenario_from_dict({"name": "x"})
    assert r.agent == RECOMMENDED


@pytest.mark.parametrize(
    ("raw", "fragment"),
    [
        ({"name": "x", "bogus": 1}, "$: Object contains unknown field `bogus`"),
        ({"name": "x", "agent": {"gamam": 0.5}}, "$.agent: Object contains unknown field `gamam`"),
        ({"name": "x", "agent": {"gamma": "high"}}, "$.agent.gamma: Expected `float`"),
        ({"name": "x", "seed": -3}, "$.seed: must be >= 0, got -3"),
        ({"name": "x", "agent": {"gamma": 1.5}}, "$.agent.gamma"),
        ({"name": "x", "plant": {"kind": "tractor"}}, "$.plant.kind"),
        ({"name": "x", "preset": "best"}, "$.preset"),
        ({"name": "x", "steps": 0}, "$.steps"),
        ({"name": "x", "setpoint": {"schedule": [{"t_s": 5, "v_x": 0, "w_z": 0}]}}, "t_s"),
        ({"name": "x", "timing": {"u_max": [0.8, -1]}}, "u_max"),
        ({"name": "x", "services": {"hang_timeout_s": -1.0}}, "$.services.hang_timeout_s"),
        ({"name": "x", "services": {"hang_timeout_s": float("nan")}}, "hang_timeout_s"),
        ({"name": "x", "agent": {"gain_param": "kd"}}, "$.agent.gain_param"),
        ({"name": "x", "agent": {"grid_floor": "lift"}}, "$.agent.grid_floor"),
        ({"name": "x", "preset": "original", "agent": {"gain_param": "ti"},
          "safe_gains": [1.0, 0.5, 1.0, 0.0]},
         "$.safe_gains[3]: a Ti (agent.gain_param 'ti') must be > 0, got 0.0"),
    ],
)
def test_config_errors_name_the_key(raw: dict[str, object], fragment: str) -> None:
    with pytest.raises(ConfigError) as info:
        scenario_from_dict(raw, "file.toml")
    assert "file.toml" in str(info.value)
    assert fragment in str(info.value)


@pytest.mark.parametrize(("raw", "suggested"), [
    ({"name": "x", "stpes": 3}, "$: Object contains unknown field `stpes` (did you mean `steps`?)"),
    ({"name": "x", "agent": {"gamam": 0.5}}, "(did you mean `gamma`?)"),
    ({"name": "x", "timing": {"tick_per_step": 5}}, "(did you mean `ticks_per_step`?)"),
    ({"name": "x", "plant": {"changes": [{**{"t_s": 1.0, "kind": "friction", "value": 1.0},
                                          "valeu": 2.0}]}}, "(did you mean `value`?)"),
])
def test_an_unknown_key_gets_the_closest_known_one_suggested(raw: dict[str, Any],
                                                             suggested: str) -> None:
    with pytest.raises(ConfigError, match=re.escape(suggested)):
        scenario_from_dict(raw, "file.toml")


@pytest.mark.parametrize(("raw", "said"), [
    ({"name": "x", "agent": {"steps": 3}},
     "$.agent: Object contains unknown field `steps` (`steps` belongs at the top level, above "
     "every [table])"),
    ({"name": "x", "timing": {"hang_timeout_s": 3.0}}, "(`hang_timeout_s` belongs in [services])"),
    ({"name": "x", "plant": {"kind": "huskyy"}},
     "$.plant.kind: Invalid enum value 'huskyy' (expected one of 'external', 'husky', "
     "'quadrotor')"),
    ({"name": "x", "agent": {"gain_param": "kd"}},
     "$.agent.gain_param: Invalid enum value 'kd' (expected one of 'ki', 'ti')"),
    ({"name": "x", "agent": {"initial_gains": "auto"}},
     "$.agent.initial_gains: Invalid enum value 'auto' (expected one of 'autotune', 'random', "
     "a list of numbers)"),
    ({"name": "x", "agent": {"gain_param": "ti", "gain_form": "pid"}},
     "$.agent.gain_param: 'ti' is the authors' PI (Kp, Ti) and needs gain_form 'pi'"),
])
def test_a_key_in_the_wrong_table_or_a_bad_choice_says_where_and_what(raw: dict[str, Any],
                                                                      said: str) -> None:
    with pytest.raises(ConfigError, match=re.escape(said)) as info:
        scenario_from_dict(raw, "file.toml")
    assert "\n" not in str(info.value)  # one line


def test_a_key_like_none_gets_no_suggestion_and_every_problem_is_listed() -> None:
    with pytest.raises(ConfigError) as info:
        scenario_from_dict({"name": "x", "zzzz": 1}, "file.toml")
    assert str(info.value).endswith("unknown field `zzzz`")
    with pytest.raises(ConfigError) as info:
        scenario_from_dict({"name": "x", "seed": -1, "steps": 0,
                            "services": {"max_restarts": -1}}, "file.toml")
    assert "$.services.max_restarts: must be >= 0, got -1" in str(info.value)
    assert "$.seed: must be >= 0, got -1" in str(info.value)
    assert "$.steps: must be in [1, 10000000] (MAX_STEPS), got 0" in str(info.value)


@pytest.mark.parametrize("name", ["../../x", ".", "..", "a/b", "-x", "", "x" * 65, "a b"])
def test_a_name_that_is_no_identifier_is_refused(name: str) -> None:
    with pytest.raises(ConfigError, match=r"\$\.name: must be 1-64 letters"):
        scenario_from_dict({"name": name}, "file.toml")


def test_steps_have_an_upper_bound() -> None:
    assert scenario_from_dict({"name": "x", "steps": MAX_STEPS}).steps == MAX_STEPS
    with pytest.raises(ConfigError, match=r"\$\.steps: must be in \[1, 10000000\]"):
        scenario_from_dict({"name": "x", "steps": 2**64})


NAN, INF = float("nan"), float("inf")
CHANGE = {"t_s": 1.0, "kind": "friction", "value": 1.0}


@pytest.mark.parametrize(
    ("raw", "message"),
    [
        ({"setpoint": {"v_x": NAN}}, "$.setpoint.v_x: must be finite, got nan"),
        ({"setpoint": {"w_z": -INF}}, "$.setpoint.w_z: must be finite, got -inf"),
        ({"setpoint": {"schedule": [{"t_s": 0, "v_x": INF, "w_z": 0}]}},
         "$.setpoint.schedule[0].v_x: must be finite, got inf"),
        ({"setpoint": {"schedule": [{"t_s": 0, "v_x": 0, "w_z": 0},
                                    {"t_s": NAN, "v_x": 0, "w_z": 0}]}},
         "$.setpoint.schedule[1].t_s: must be finite, got nan"),
        ({"timing": {"control_dt_s": NAN}}, "$.timing.control_dt_s: Expected `float` > 0.0"),
        ({"timing": {"control_dt_s": INF}}, "$.timing.control_dt_s: must be finite, got inf"),
        ({"timing": {"time_scale": NAN}}, "$.timing.time_scale: Expected `float` > 0.0"),
        ({"timing": {"time_scale": INF}}, "$.timing.time_scale: must be finite, got inf"),
        ({"timing": {"u_max": [0.8, NAN]}}, "$.timing.u_max[1]: Expected `float` > 0.0"),
        ({"timing": {"u_max": [INF, 0.8]}}, "$.timing.u_max[0]: must be finite, got inf"),
        ({"timing": {"filter_alpha": NAN}}, "$.timing.filter_alpha: must be finite, got nan"),
        ({"plant": {"hover_s": INF}}, "$.plant.hover_s: must be finite, got inf"),
        ({"plant": {"hover_s": NAN}}, "$.plant.hover_s: Expected `float` >= 0.0"),
        ({"plant": {"hover_z_m": INF}}, "$.plant.hover_z_m: must be finite, got inf"),
        ({"plant": {"noise_v_mps": INF}}, "$.plant.noise_v_mps: must be finite, got inf"),
        ({"plant": {"changes": [{**CHANGE, "value": NAN}]}},
         "$.plant.changes[0]: friction value must be finite, got nan"),
        ({"plant": {"changes": [{**CHANGE, "t_s": INF}]}},
         "$.plant.changes[0].t_s: must be finite, got inf"),
        ({"services": {"startup_timeout_s": INF}},
         "$.services.startup_timeout_s: must be finite, got inf"),
        ({"services": {"stop_timeout_s": NAN}},
         "$.services.stop_timeout_s: Expected `float` > 0.0"),
        ({"services": {"step_timeout_s": INF}},
         "$.services.step_timeout_s: must be finite, got inf"),
        ({"services": {"hang_timeout_s": INF}},
         "$.services.hang_timeout_s: must be finite, got inf"),
        ({"agent": {"gain_max": INF}}, "$.agent.gain_max: must be finite, got inf"),
        ({"agent": {"sigma_dof": [0.035, NAN]}}, "$.agent.sigma_dof: must be finite, got nan"),
        ({"tuned_gains": [1.0, 1.0, NAN, 1.0]}, "$.tuned_gains[2]: must be finite, got nan"),
        ({"safe_gains": [1.0, INF, 1.0, 1.0]}, "$.safe_gains[1]: must be finite, got inf"),
    ],
)
def test_non_finite_settings_are_refused(raw: dict[str, Any], message: str) -> None:
    with pytest.raises(ConfigError) as info:
        scenario_from_dict({"name": "x", **raw}, "file.toml")
    assert str(info.value) == f"file.toml: {message}"


def test_non_finite_toml_literals_are_refused(tmp_path: Path) -> None:
    path = tmp_path / "nan.toml"
    path.write_text('name = "nan"\n[setpoint]\nv_x = nan\n')
    with pytest.raises(ConfigError, match=r"\$\.setpoint\.v_x: must be finite, got nan"):
        load_scenario(path)


@pytest.mark.parametrize("key", ["startup_timeout_s", "stop_timeout_s", "step_timeout_s"])
@pytest.mark.parametrize("value", [-1.0, 0.0])
def test_timeouts_must_be_positive(key: str, value: float) -> None:
    with pytest.raises(ConfigError, match=rf"\$\.services\.{key}: Expected `float` > 0\.0"):
        scenario_from_dict({"name": "x", "services": {key: value}})


def test_minibatch_and_ticks_per_step_stay_within_the_wire_limits() -> None:
    """A larger SampleRequest.n or StepResult would be refused: the run would stall."""
    scenario_from_dict({"name": "x", "agent": {"minibatch": MAX_BATCH},
                        "timing": {"ticks_per_step": MAX_TICKS_PER_STEP}})
    with pytest.raises(ConfigError) as info:
        scenario_from_dict({"name": "x", "agent": {"minibatch": MAX_BATCH + 1}})
    assert str(info.value).endswith(
        f"$.agent.minibatch: must be <= {MAX_BATCH} (MAX_BATCH of a SampleRequest), "
        f"got {MAX_BATCH + 1}")
    for ticks in (0, MAX_TICKS_PER_STEP + 1):
        with pytest.raises(ConfigError) as info:
            scenario_from_dict({"name": "x", "timing": {"ticks_per_step": ticks}})
        assert str(info.value).endswith(
            f"$.timing.ticks_per_step: must be in [1, {MAX_TICKS_PER_STEP}] "
            f"(MAX_TICKS_PER_STEP of a StepResult), got {ticks}")


def test_safe_gains_lie_within_zero_and_gain_max() -> None:
    ok = scenario_from_dict({"name": "x", "agent": {"gain_max": 50.0},
                             "safe_gains": [0.0, 50.0, 1.0, 2.0]})
    assert ok.safe_gains == (0.0, 50.0, 1.0, 2.0)
    for gains, message in [
        ([1.0, 1e6, 1.0, 1.0],
         "$.safe_gains[1]: must be in [0, agent.gain_max = 50], got 1000000.0"),
        ([1.0, 1.0, -0.5, 1.0], "$.safe_gains[2]: must be in [0, agent.gain_max = 50], got -0.5"),
        ([1.0, 1.0, 1.0], "$.safe_gains: needs 4 finite gains >= 0 (pi, 2 DOF), got 3"),
    ]:
        with pytest.raises(ConfigError) as info:
            scenario_from_dict({"name": "x", "agent": {"gain_max": 50.0}, "safe_gains": gains})
        assert str(info.value) == f"<scenario>: {message}"
    with pytest.raises(ConfigError, match=r"\$\.tuned_gains\[0\]: must be >= 0, got -1"):
        scenario_from_dict({"name": "x", "tuned_gains": [-1.0, 1.0, 1.0, 1.0]})
    big = scenario_from_dict({"name": "x", "tuned_gains": [1e3, 1.0, 1.0, 1.0]})
    assert big.tuned_gains[0] == 1e3  # a fixed baseline is not bound to the learner's ceiling


def test_missing_and_malformed_files(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="not found"):
        load_scenario(tmp_path / "nope.toml")
    bad = tmp_path / "bad.toml"
    bad.write_text("name = [unclosed\n")
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_scenario(bad)


def test_overrides_revalidate_and_switch_preset() -> None:
    s = scenario_from_dict({"name": "x", "preset": "recommended"})
    o = with_overrides(s, preset="original", seed=7, steps=3)
    assert (o.seed, o.steps, o.agent) == (7, 3, ORIGINAL)
    with pytest.raises(ConfigError):
        with_overrides(s, steps=-1)


def test_overrides_keep_the_files_agent_table_unless_the_preset_changes() -> None:
    """`dqpid sim/run/compare` pass None for every option not given: no option, no change."""
    s = scenario_from_dict({"name": "x", "preset": "original",
                            "agent": {"minibatch": 4, "cer": True}})
    assert with_overrides(s, seed=None, steps=None, preset=None) == s
    assert with_overrides(s, seed=5, preset="original").agent == s.agent
    assert with_overrides(s, preset="recommended").agent == RECOMMENDED


def test_a_short_hang_timeout_loads_but_does_not_launch(tmp_path: Path) -> None:
    from dqpid.cli import main
    from dqpid.schemas.scenario import check_launchable, scenario_to_toml

    short = scenario_from_dict({"name": "x", "services": {"hang_timeout_s": 2.0}})
    check_launchable(scenario_from_dict({"name": "x", "services": {"hang_timeout_s": 0.0}}))
    with pytest.raises(ConfigError, match=r"hang_timeout_s: must be 0 \(not watched\) or >= 5"):
        check_launchable(short)  # a recording may hold it (older runs): it loads above
    path = tmp_path / "short.toml"
    path.write_text(scenario_to_toml(short))
    assert main(["run", str(path), "--out", str(tmp_path / "out")]) == 2  # before anything starts
    assert not (tmp_path / "out" / "pids.json").exists()


def test_a_bad_agent_value_is_not_also_blamed_on_settings_checked_against_it() -> None:
    with pytest.raises(ConfigError) as info:
        scenario_from_dict({"name": "x", "agent": {"gain_max": float("nan")},
                            "safe_gains": [1.0, 1.0, 1.0, 1.0]}, "file.toml")
    assert "$.agent.gain_max: must be finite, got nan" in str(info.value)
    assert "safe_gains" not in str(info.value)  # valid gains, checked against a bad ceiling


def test_a_scenario_built_in_python_carries_the_preset_it_names() -> None:
    from dqpid.schemas.scenario import Scenario

    built = Scenario(name="bare")
    assert built.agent == RECOMMENDED and built.preset == "recommended"
    assert scenario_from_dict({"name": "bare"}).agent == built.agent
    assert scenario_from_dict({"name": "bare", "preset": "original"}).agent == ORIGINAL


def test_every_shipped_scenario_names_its_preset() -> None:
    import tomllib

    for path in sorted((Path(__file__).resolve().parents[2] / "scenarios").glob("*.toml")):
        assert "preset" in tomllib.loads(path.read_text()), path.name


def test_an_external_plant_takes_neither_plant_changes_nor_the_autotune() -> None:
    base = {"name": "x", "plant": {"kind": "external"}}
    assert scenario_from_dict(base).plant.kind == "external"
    with pytest.raises(ConfigError, match=r"\$\.plant\.changes: an external plant's changes"):
        scenario_from_dict({**base, "plant": {"kind": "external", "changes": [
            {"t_s": 1.0, "kind": "friction", "value": 0.5}]}})
    with pytest.raises(ConfigError, match=r"\$\.agent\.initial_gains: 'autotune' runs the relay"):
        scenario_from_dict({**base, "agent": {"initial_gains": "autotune"}})
