"""Which simulator a scenario's `plant.kind` names: one table, name → factory.

A new plant is a module with a `Simulator` class and one row here (and its name in
`dqpid.schemas.plant.PlantKind`, which the scenario loader checks; a test keeps the two equal).
The one kind without a row is "external": a plant that joins a `dqpid run` over the bus and
simulates (or drives) itself (docs/plant-protocol.md).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from types import MappingProxyType

from dqpid.errors import PlantError
from dqpid.plants.husky import HuskySim
from dqpid.plants.quadrotor import QuadrotorSim
from dqpid.plants.simulator import Simulator
from dqpid.schemas.plant import EXTERNAL, PlantConfig

SimulatorFactory = Callable[[PlantConfig, float], Simulator]  # (config, tick_s) -> simulator

PLANTS: Mapping[str, SimulatorFactory] = MappingProxyType({
    "husky": HuskySim,
    "quadrotor": QuadrotorSim,
})


NO_SIMULATOR = ("plant kind 'external' has no simulator here: only `dqpid run` takes it, and "
                "waits for the plant to join (docs/plant-protocol.md)")


def make_simulator(config: PlantConfig, tick_s: float) -> Simulator:
    """The simulator of `config.kind`, ticking every `tick_s` simulated seconds."""
    if config.kind == EXTERNAL:
        raise PlantError(NO_SIMULATOR)
    try:
        factory = PLANTS[config.kind]
    except KeyError:
        known = ", ".join(repr(k) for k in PLANTS)
        raise PlantError(f"unknown plant kind {config.kind!r}; expected one of {known}") from None
    return factory(config, tick_s)
