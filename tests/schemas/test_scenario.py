"""Scenario files: every shipped one loads, and every kind of mistake names file and key."""

from __future__ import annotations

from pathlib import Path

import pytest

from dqpid.core.params import ORIGINAL, RECOMMENDED
from dqpid.errors import ConfigError
from dqpid.schemas.scenario import load_scenario, scenario_from_dict, with_overrides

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
    ],
)
def test_config_errors_name_the_key(raw: dict[str, object], fragment: str) -> None:
    with pytest.raises(ConfigError) as info:
        scenario_from_dict(raw, "file.toml")
    assert "file.toml" in str(info.value)
    assert fragment in str(info.value)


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
