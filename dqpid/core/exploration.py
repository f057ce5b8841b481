"""ε-greedy exploration with the decaying schedule ε = ε0 + ε1·exp(−c/τ).

c counts the learning steps (not skipped by the gate) since the last reset and is incremented
*before* use, so the first step after a reset uses c = 1. Reset modes (`epsilon_reset`):

- `global`: one counter per learner, reset to 0 on every refinement (zoom, move or reuse);
- `table`:  one counter per table; ε is read from the table the action is chosen in; a newly
  created table starts at 0, a reused one keeps its count;
- `none`:   one counter, never reset.

A random action is uniform over ALL of the table's actions (index 0 included; the original
never explored index 0).
"""

from __future__ import annotations

import math

import numpy as np

from dqpid.core.params import EpsilonReset


def epsilon_at(count: int, epsilon0: float, epsilon1: float, tau: float) -> float:
    """ε for counter value `count`."""
    return epsilon0 + epsilon1 * math.exp(-count / tau)


class Explorer:
    """Step counters and the ε-greedy draw of one learner."""

    def __init__(self, mode: EpsilonReset, epsilon0: float, epsilon1: float, tau: float):
        self.mode: EpsilonReset = mode
        self.epsilon0, self.epsilon1, self.tau = epsilon0, epsilon1, tau
        self.count = 0  # global / none
        self.table_counts: dict[int, int] = {}  # table mode

    def current(self, table: int) -> int:
        if self.mode == "table":
            return self.table_counts.get(table, 0)
        return self.count

    def tick(self, table: int) -> float:
        """Count one learning step in `table` and return the ε to use for it."""
        if self.mode == "table":
            self.table_counts[table] = self.table_counts.get(table, 0) + 1
        else:
            self.count += 1
        return self.epsilon(table)

    def epsilon(self, table: int) -> float:
        return epsilon_at(self.current(table), self.epsilon0, self.epsilon1, self.tau)

    def on_refine(self, table: int, created: bool) -> None:
        """Reset after a refinement into `table` (`created`: it did not exist before)."""
        if self.mode == "global":
            self.count = 0
        elif self.mode == "table" and created:
            self.table_counts[table] = 0

    @staticmethod
    def choose(rng: np.random.Generator, eps: float, greedy: int, n_actions: int) -> int:
        """With probability eps a uniform action in [0, n_actions), else `greedy`."""
        if rng.random() < eps:
            return int(rng.integers(n_actions))
        return greedy
