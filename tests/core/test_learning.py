"""Learning on the tiny 2-DOF toy plant (tests/core/toy_plant.py), 400 steps per run.

What each preset is expected to do here, measured when these tests were written:

- `original` on the set-point schedule refines (depth 4 at seed 1234) but does not track
  measurably better than its own random initial gains (whole-run IAE 1.03 / 0.98 of them; its
  mean reward goes 0.64 → 0.56 from the first to the last 100 steps). That matches the
  project's prototype finding. At a fixed set point it reproduces the authors' behaviour: a
  chain of refinements down to depth 8 with the reward at ≈ 1 (this is not learning either:
  every stable gain settles there).
- `recommended` learns on the schedule: over seeds 1..5 its last-100-step IAE is 0.60 of the
  fixed random initial gains' on the same steps (broken variants that take the argmin or
  negate the reward score 0.8–5.7), and its mean reward rises on every seed.
"""

from __future__ import annotations

import numpy as np
import pytest

from dqpid.core.agent import Agent
from dqpid.core.params import ORIGINAL, RECOMMENDED
from tests.core import toy_plant
from tests.core.toy_plant import ToyLoop, run_agent, run_fixed

STEPS = 400


def test_original_on_the_schedule_refines_and_does_no_harm() -> None:
    agent = Agent(ORIGINAL, seed=1234)
    run = run_agent(agent, ToyLoop(seed=1234), STEPS)
    fixed = run_fixed(agent.root_gains, ToyLoop(seed=1234), STEPS)
    assert run["depth"].max() >= 4
    assert np.all(np.isfinite(run["reward"])) and np.all(np.abs(run["reward"]) <= 1.0)
    ratio = run["abs_err"].sum(axis=0) / fixed.sum(axis=0)
    assert np.all(ratio <= 1.1), f"original vs its fixed initial gains: {ratio}"


def test_original_at_a_fixed_set_point_reproduces_the_authors_run(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    monkeypatch.setattr(toy_plant, "SCHEDULE", np.array([[0.21, 0.21]]))
    agent = Agent(ORIGINAL, seed=1234)
    run = run_agent(agent, ToyLoop(seed=1234), STEPS)
    first, last = run["reward"][:50].mean(), run["reward"][-100:].mean()
    assert first < last and last > 0.99, (first, last)
    assert run["depth"].max() == 8
    tables = agent.subs[0].tree.tables
    assert sorted(t.depth for t in tables) == list(range(1, 9))  # one chain, no duplicates
    err = run["abs_err"]
    assert np.all(err[-100:].mean(axis=0) < err[:100].mean(axis=0))


def test_recommended_learns_on_the_schedule() -> None:
    last_ratio, rises = [], []
    for seed in range(1, 6):
        agent = Agent(RECOMMENDED, seed=seed)
        run = run_agent(agent, ToyLoop(seed=seed), STEPS)
        fixed = run_fixed(agent.root_gains, ToyLoop(seed=seed), STEPS)
        last_ratio.append(run["abs_err"][-100:].sum() / fixed[-100:].sum())
        rises.append(run["reward"][-100:].mean() - run["reward"][:100].mean())
        # the schedule repeats every 100 steps: the last 100 pose the first 100's transients
        assert run["abs_err"][-100:].sum() < run["abs_err"][:100].sum()
    assert np.mean(last_ratio) <= 0.8, f"last-100 IAE / fixed initial gains: {last_ratio}"
    assert all(r > 0.1 for r in rises), f"reward rise, last 100 - first 100: {rises}"
