"""A tiny pure-numpy 2-DOF plant for learning tests: first-order lags under the spec's loop.

Plant: dv/dt = (u − v)/τ per DOF, τ = (0.5, 0.3) s, unit gain, integrated exactly over each
0.1 s tick with the command held. Loop per tick (spec "Timing"): error from the filtered
measurement → incremental PI (clamp ±0.8) → apply for the tick → filter 0.9/0.1 with the noisy
measurement at the tick's end. 10 ticks per learning step. The set point follows a schedule
that changes every `segment_steps` steps, so that gains matter all run long.
"""

from __future__ import annotations

import copy

import numpy as np
from numpy.typing import NDArray

from dqpid.core.agent import Agent
from dqpid.core.observation import StepObservation
from dqpid.core.params import GainParam
from dqpid.core.pid import IncrementalPid, MeasurementFilter

Array = NDArray[np.float64]

# Five 20-step segments repeating every 100 steps; the last one is (0, 0), the state the plant
# starts from, so the first and the last 100 steps of a 400-step run pose the same transients.
SCHEDULE = np.array([[0.3, -0.19], [0.5, 0.3], [0.1, -0.4], [-0.2, 0.2], [0.0, 0.0]])


class ToyLoop:
    """Plant + PI + filter, stepped one learning step (10 ticks) at a time."""

    def __init__(self, seed: int = 0, segment_steps: int = 20, noise: float = 0.003,
                 gain_param: GainParam = "ki"):
        self.tau = np.array([0.5, 0.3])
        self.dt_s, self.ticks = 0.1, 10
        self.decay = np.exp(-self.dt_s / self.tau)
        self.noise = noise
        self.segment_steps = segment_steps
        self.rng = np.random.default_rng(seed)
        self.pid = IncrementalPid(2, self.dt_s, 0.8, "pi", gain_param)
        self.filter = MeasurementFilter(2, 0.1)
        self.v = np.zeros(2)
        self.step_index = 0
        self.delay_ticks = 0  # command latency, in ticks (a plant change when set mid-run)
        self._sent: list[Array] = []

    def ref_at(self, step: int) -> Array:
        seg = (step // self.segment_steps) % len(SCHEDULE)
        return SCHEDULE[seg].copy()

    def initial(self) -> StepObservation:
        return StepObservation.initial(self.filter.y.copy(), self.ref_at(0))

    def run(self, gains: Array) -> StepObservation:
        """One learning step with `gains` held; the observation after it."""
        ref = self.ref_at(self.step_index)
        self.pid.set_gains(gains)
        e_start = ref - self.filter.y
        e_ticks = np.zeros((self.ticks, 2))
        for k in range(self.ticks):
            u = self.pid.update(ref - self.filter.y)
            self._sent.append(u)
            u = self._sent.pop(0) if len(self._sent) > self.delay_ticks else np.zeros(2)
            self.v = u + (self.v - u) * self.decay
            meas = self.v + self.noise * self.rng.standard_normal(2)
            e_ticks[k] = ref - self.filter.update(meas)
        self.step_index += 1
        return StepObservation(
            y=self.filter.y.copy(),
            ref=self.ref_at(self.step_index),
            ref_step=ref,
            e_start=e_start,
            e_ticks=e_ticks,
        )

    def clone(self) -> ToyLoop:
        return copy.deepcopy(self)


def run_agent(agent: Agent, loop: ToyLoop, steps: int) -> dict[str, Array]:
    """Run `steps` learning steps; per-step mean |e| per DOF, rewards, depth, gains."""
    obs = loop.initial()
    abs_err, rewards, depth, gains = [], [], [], []
    for _ in range(steps):
        g = agent.act(obs)
        obs = loop.run(g)
        rep = agent.learn(agent.observe(obs))
        abs_err.append(np.abs(obs.e_ticks).mean(axis=0))
        rewards.append(np.mean(rep.transition.reward))
        depth.append(max(rep.depth))
        gains.append(g)
    return {
        "abs_err": np.array(abs_err),
        "reward": np.array(rewards),
        "depth": np.array(depth),
        "gains": np.array(gains),
    }


def run_fixed(gains: Array, loop: ToyLoop, steps: int) -> Array:
    """Per-step mean |e| per DOF with the gains held fixed all run."""
    out = []
    for _ in range(steps):
        obs = loop.run(gains)
        out.append(np.abs(obs.e_ticks).mean(axis=0))
    return np.array(out)
