"""The plant registry names exactly the kinds a scenario may say, and refuses others."""

from __future__ import annotations

import typing

import msgspec
import pytest

from dqpid.errors import PlantError
from dqpid.plants.registry import PLANTS, make_simulator
from dqpid.schemas.plant import EXTERNAL, PlantConfig, PlantKind


def test_the_registry_and_the_scenario_schema_know_the_same_plants() -> None:
    assert set(PLANTS) | {EXTERNAL} == set(typing.get_args(PlantKind))


def test_an_external_plant_has_no_simulator_and_says_where_it_runs() -> None:
    with pytest.raises(PlantError, match=r"'external' has no simulator here: only `dqpid run`"):
        make_simulator(PlantConfig(kind="external"), 0.1)


@pytest.mark.parametrize("kind", sorted(PLANTS))
def test_every_registered_plant_builds_and_resets(kind: str) -> None:
    sim = make_simulator(PlantConfig(kind=kind), 0.1)  # type: ignore[arg-type]
    assert type(sim).__name__.lower().startswith(kind)
    reading = sim.reset()
    assert len(reading) >= 2


def test_an_unknown_kind_is_refused_with_the_known_ones() -> None:
    config = msgspec.structs.replace(PlantConfig(), kind="rover")  # bypasses the schema check
    with pytest.raises(PlantError, match=r"unknown plant kind 'rover'; expected one of 'husky'"):
        make_simulator(config, 0.1)
