"""AgentParams validation names the field at fault, and each option type has one definition."""

from __future__ import annotations

import re
from pathlib import Path
from typing import get_args

import pytest

from dqpid.core import params
from dqpid.core.params import PRESETS, AgentParams, PresetName, validate


def test_presets_are_valid() -> None:
    for p in PRESETS.values():
        assert validate(p, 2) == []


@pytest.mark.parametrize(
    ("fields", "problem"),
    [
        ({"band_rel": -0.1}, "band_rel: must be >= 0, got -0.1"),
        ({"band_abs": 0.0}, "band_abs: must be > 0, got 0.0"),
        ({"epsilon0": -0.1}, "epsilon0: must be >= 0, got -0.1"),
        ({"epsilon1": -0.1}, "epsilon1: must be >= 0, got -0.1"),
        ({"epsilon0": 0.6, "epsilon1": 0.6}, "epsilon1: epsilon0 + epsilon1 must be <= 1, got 1.2"),
        ({"sigma": 0.0}, "sigma: must be > 0, got 0.0"),
        ({"sigma_dof": (0.035, 0.0)}, "sigma_dof: values must be > 0"),
        ({"gain_max": float("inf")}, "gain_max: must be finite, got inf"),
        ({"alpha": float("nan")}, "alpha: must be finite, got nan"),
        ({"state_scale": (1.0, float("-inf"))}, "state_scale: must be finite, got -inf"),
        ({"gain_param": "ti", "gain_form": "pid"},
         "gain_param: 'ti' is the authors' PI (Kp, Ti) and needs gain_form 'pi', got 'pid'"),
        ({"gain_param": "ti", "no_harm": True}, "gain_param: 'ti' does not combine with "
         "no_harm (its detuning scales every gain down, which raises the integral action of a "
         "Ti)"),
        ({"gain_param": "ti", "initial_gains": (1.0, 0.5, 1.0, 0.0)},
         "initial_gains: gain_param 'ti': every Ti (the second gain of a DOF) must be > 0"),
        ({"initial_floor": -0.1}, "initial_floor: must be in [0, gain_max = 50], got -0.1"),
    ],
)
def test_one_check_and_one_key_per_field(fields: dict[str, object], problem: str) -> None:
    assert validate(AgentParams(**fields), 2) == [problem]  # type: ignore[arg-type]


OPTION_TYPES = ["GainForm", "GainParam", "GridFloor", "RewardKind", "RewardWindow", "UpdateRule",
                "EpsilonReset", "Factoring", "GridKind", "MemoryKey", "PresetName"]


def test_option_types_are_defined_once_in_params() -> None:
    """The modules that act on an option import its type (`Literal[...]` objects are cached,
    so an identity check would not see a second definition: read the sources)."""
    core = Path(params.__file__).parent
    for name in OPTION_TYPES:
        homes = [f.name for f in sorted(core.glob("*.py"))
                 if re.search(rf"^{name}\b[^=\n]*=", f.read_text(encoding="utf-8"), re.MULTILINE)]
        assert homes == ["params.py"], f"{name} defined in {homes}"


def test_preset_names_match_the_presets() -> None:
    assert sorted(get_args(PresetName)) == sorted(PRESETS)
