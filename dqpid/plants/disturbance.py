"""What lies between the PID and the ideal simulator: plant changes, command delay and noise.

`DisturbedPlant` wraps a `Simulator`. Per tick it applies the plant changes whose time has come
(in simulated seconds from the start of learning), delays the command by the current number of
ticks (zeros before the first command), runs the simulator for the tick and adds white
Gaussian measurement noise from the generator given at reset. The noise draw happens every
tick, even with zero std, so the random stream (and a recording) does not depend on it.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from numpy.typing import NDArray

from dqpid.errors import PlantError
from dqpid.plants.simulator import Reading, Simulator, measure
from dqpid.schemas.plant import CHANGE_DUE_EPS_S, MAX_DELAY_TICKS, PlantChange, PlantConfig

Array = NDArray[np.float64]


class DisturbedPlant:
    """A simulator with its scenario's changes, command delay and measurement noise."""

    def __init__(self, sim: Simulator, config: PlantConfig):
        self.sim = sim
        self._changes = sorted(config.changes, key=lambda c: c.t_s)  # stable: file order kept
        self.dofs = config.dofs
        self._noise_std = np.array(config.noise_std(), dtype=np.float64)
        self._idle = (0.0,) * len(config.dofs)  # the command before the first one
        self._rng: np.random.Generator | None = None
        self._next = 0
        self.delay_ticks = 0
        self._sent: deque[tuple[float, ...]] = deque(maxlen=MAX_DELAY_TICKS + 1)

    def reset(self, rng: np.random.Generator) -> Reading:
        """Nominal plant at rest (settled or hovering); changes pending from t = 0 again."""
        self._rng = rng
        self._next = 0
        self.delay_ticks = 0
        self._sent.clear()
        return self.sim.reset()

    def apply_due_changes(self, t_s: float) -> tuple[PlantChange, ...]:
        """Apply every change with t_s <= the given time not applied yet; returns them."""
        due: list[PlantChange] = []
        limit = t_s + CHANGE_DUE_EPS_S
        while self._next < len(self._changes) and self._changes[self._next].t_s <= limit:
            change = self._changes[self._next]
            self._apply(change)
            due.append(change)
            self._next += 1
        return tuple(due)

    def _apply(self, change: PlantChange) -> None:
        if change.kind == "friction":
            self.sim.set_friction(change.value)
        elif change.kind == "torque_derate":
            self.sim.set_torque_derate(change.value)
        elif change.kind == "payload":
            self.sim.set_payload(change.value)
        else:
            self.delay_ticks = int(change.value)

    def tick(self, u: Array) -> tuple[Reading, Array, tuple[float, ...]]:
        """One control tick: (noise-free reading, noisy measurement of each tuned DOF, command
        actually applied)."""
        if self._rng is None:
            raise PlantError("plant used before reset(): call reset(rng) first")
        self._sent.append(tuple(float(v) for v in u))
        lag = self.delay_ticks
        applied = self._sent[-1 - lag] if len(self._sent) > lag else self._idle
        reading = self.sim.apply(*applied)
        noise = self._noise_std * self._rng.standard_normal(len(self._idle))
        measured = np.array(measure(reading, self.dofs)) + noise
        return reading, measured, applied
