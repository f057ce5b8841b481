"""The agent's learning step as its state tables grow: 10^2 .. 10^5 state centroids.

An `Agent` with `state_space="centroids"` (joint factoring, so one 2-D tree) gets N centroids
in its root table through the core API (`TableTree.add_centroid`), spread uniformly over the
states a Husky run visits. Invariance is switched off (`n_invariance` beyond the run length),
so the agent never refines and every lookup scans the N-centroid root: the worst case, and the
one whose cost must not grow with N. Steps are fed synthetic observations around the set point;
a step's time is `observe` + `learn` (the online update and 32 replayed updates from the
agent's local buffer, filled beforehand), its `act` timed apart. Figures are medians.
"""

from __future__ import annotations

import time
from collections.abc import Iterable

import msgspec
import numpy as np

from dqpid.bench.procs import BenchError
from dqpid.bench.stats import percentile
from dqpid.core.agent import Agent
from dqpid.core.observation import StepObservation
from dqpid.core.params import AgentParams

REF = np.array([0.33, -0.19])
STATE_LO, STATE_HI = np.array([-0.2, -0.7]), np.array([0.9, 0.3])  # (v_x, w_z) box
TICKS = 10


def _observation(rng: np.random.Generator) -> StepObservation:
    y = REF + rng.normal(0.0, 0.1, 2)
    return StepObservation(y=y, ref=REF.copy(), ref_step=REF.copy(),
                           e_start=REF - y + rng.normal(0.0, 0.05, 2),
                           e_ticks=rng.normal(0.0, 0.05, (TICKS, 2)))


def build_agent(centroids: int, seed: int = 1) -> Agent:
    """An agent whose root table holds `centroids` state centroids (and nothing else learned)."""
    params = msgspec.structs.replace(AgentParams(), state_space="centroids",
                                     n_invariance=10**9)
    agent = Agent(params, n_dof=2, seed=seed)
    tree = agent.subs[0].tree
    root = tree.tables[0]
    rng = np.random.default_rng([seed, centroids])
    for z in rng.uniform(STATE_LO, STATE_HI, size=(centroids, 2)):
        tree.add_centroid(root, z)
    return agent


def time_steps(agent: Agent, warmup: int, steps: int, seed: int = 2) -> tuple[list[float],
                                                                             list[float]]:
    """(observe + learn, act) times in ms of `steps` learning steps after `warmup` steps."""
    rng = np.random.default_rng(seed)
    obs = _observation(rng)
    learn_ms, act_ms = [], []
    minibatch = agent.params.minibatch
    for k in range(warmup + steps):
        t0 = time.perf_counter_ns()
        agent.act(obs)
        t1 = time.perf_counter_ns()
        obs = _observation(rng)
        t2 = time.perf_counter_ns()
        report = agent.learn(agent.observe(obs))
        t3 = time.perf_counter_ns()
        if k >= warmup:
            if report.replayed != minibatch:
                raise BenchError(f"step {k} replayed {report.replayed} updates, "
                                 f"expected {minibatch}")
            learn_ms.append((t3 - t2) / 1e6)
            act_ms.append((t1 - t0) / 1e6)
    return learn_ms, act_ms


def bench_agent(sizes: Iterable[int], steps: int) -> dict[str, dict[str, float]]:
    """Median step and act times per table size, and the centroids actually held."""
    minibatch = AgentParams().minibatch
    step_ms: dict[str, float] = {}
    act_ms: dict[str, float] = {}
    held: dict[str, float] = {}
    for n in sizes:
        agent = build_agent(n)
        learn, act = time_steps(agent, warmup=minibatch + 8, steps=steps)
        step_ms[str(n)] = percentile(learn, 50)
        act_ms[str(n)] = percentile(act, 50)
        held[str(n)] = float(agent.status().centroids)
    return {"step_ms": step_ms, "act_ms": act_ms, "centroids_held": held}
