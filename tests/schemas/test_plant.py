"""PlantConfig / PlantChange limits: bad `[plant]` tables fail at decode time with the key path."""

from __future__ import annotations

import msgspec
import pytest

from dqpid.errors import ConfigError
from dqpid.schemas.plant import PlantChange, PlantConfig
from dqpid.schemas.scenario import scenario_from_dict


def test_defaults_are_the_documented_ones() -> None:
    c = PlantConfig()
    assert (c.kind, c.model_version, c.noise_v_mps, c.noise_w_radps) == ("husky", 1, 0.005, 0.005)
    assert (c.hover_s, c.hover_z_m, c.changes) == (3.0, 1.0, ())


@pytest.mark.parametrize(
    ("change", "fragment"),
    [
        ({"t_s": -1.0, "kind": "friction", "value": 0.5}, "t_s"),
        ({"t_s": 1.0, "kind": "friction", "value": 0.0}, "friction factor"),
        ({"t_s": 1.0, "kind": "torque_derate", "value": 2.0}, "torque_derate"),
        ({"t_s": 1.0, "kind": "delay", "value": 1.5}, "whole ticks"),
        ({"t_s": 1.0, "kind": "delay", "value": 51}, "whole ticks"),
        ({"t_s": 1.0, "kind": "payload", "value": -1.0}, "payload"),
        ({"t_s": 1.0, "kind": "payload", "value": float("nan")}, "finite"),
        ({"t_s": 1.0, "kind": "gravity", "value": 1.0}, "kind"),
    ],
)
def test_bad_changes_name_the_key(change: dict[str, object], fragment: str) -> None:
    raw = {"name": "x", "plant": {"changes": [change]}}
    with pytest.raises(ConfigError) as info:
        scenario_from_dict(raw, "f.toml")
    assert "$.plant.changes[0]" in str(info.value) and fragment in str(info.value)


@pytest.mark.parametrize("key", ["noise_v_mps", "noise_w_radps", "hover_s", "hover_z_m",
                                 "model_version"])
def test_negative_plant_options_are_rejected(key: str) -> None:
    with pytest.raises(ConfigError, match=rf"\$\.plant\.{key}"):
        scenario_from_dict({"name": "x", "plant": {key: -1}}, "f.toml")


def test_valid_changes_round_trip() -> None:
    changes = (PlantChange(t_s=0.0, kind="delay", value=2), PlantChange(t_s=4.0, kind="payload",
                                                                          value=0.5))
    config = PlantConfig(kind="quadrotor", changes=changes)
    assert msgspec.json.decode(msgspec.json.encode(config), type=PlantConfig) == config


def test_a_change_reads_with_its_unit_where_it_has_one() -> None:
    assert PlantChange(t_s=380.0, kind="delay", value=2).value_text == "2 ticks"
    assert PlantChange(t_s=1.0, kind="friction", value=0.5).value_text == "0.5"  # a factor
    assert PlantChange(t_s=1.0, kind="payload", value=0.2).value_text == "0.2"  # a fraction
