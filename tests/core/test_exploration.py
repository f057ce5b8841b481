"""ε schedule, counter reset modes, and the uniform random action over every index."""

from __future__ import annotations

import math

import numpy as np
import pytest

from dqpid.core.exploration import Explorer, epsilon_at


@pytest.mark.parametrize(
    "c, eps", [(1, 0.315), (10, 0.274), (60, 0.130), (100, 0.077), (200, 0.031), (300, 0.022)]
)
def test_schedule_values_of_the_original(c: int, eps: float) -> None:
    assert epsilon_at(c, 0.02, 0.3, 60.0) == pytest.approx(eps, abs=6e-4)


def test_counter_is_incremented_before_use() -> None:
    ex = Explorer("global", 0.02, 0.3, 60.0)
    assert ex.tick(0) == pytest.approx(0.02 + 0.3 * math.exp(-1 / 60))
    assert ex.tick(5) == pytest.approx(0.02 + 0.3 * math.exp(-2 / 60))  # one global counter


def test_global_reset_on_every_refinement() -> None:
    ex = Explorer("global", 0.02, 0.3, 60.0)
    for _ in range(50):
        ex.tick(0)
    ex.on_refine(1, created=False)  # even a reused child resets the global counter
    assert ex.tick(1) == pytest.approx(epsilon_at(1, 0.02, 0.3, 60.0))


def test_none_never_resets() -> None:
    ex = Explorer("none", 0.02, 0.3, 60.0)
    for _ in range(50):
        ex.tick(0)
    ex.on_refine(1, created=True)
    assert ex.tick(1) == pytest.approx(epsilon_at(51, 0.02, 0.3, 60.0))


def test_table_counters_reset_only_for_a_new_child() -> None:
    ex = Explorer("table", 0.02, 0.3, 60.0)
    for _ in range(30):
        ex.tick(0)
    for _ in range(10):
        ex.tick(1)
    ex.on_refine(2, created=True)
    assert ex.tick(2) == pytest.approx(epsilon_at(1, 0.02, 0.3, 60.0))
    ex.on_refine(1, created=False)  # reused: keeps its 10 steps
    assert ex.tick(1) == pytest.approx(epsilon_at(11, 0.02, 0.3, 60.0))
    assert ex.tick(0) == pytest.approx(epsilon_at(31, 0.02, 0.3, 60.0))


def test_every_action_index_is_explored_including_zero() -> None:
    rng = np.random.default_rng(5)
    picks = np.array([Explorer.choose(rng, 1.0, 40, 81) for _ in range(8100)])
    counts = np.bincount(picks, minlength=81)
    assert counts[0] > 0 and np.all(counts > 0) and len(counts) == 81
    assert counts.min() > 50 and counts.max() < 150  # uniform: 100 expected per index


def test_greedy_when_epsilon_is_zero() -> None:
    rng = np.random.default_rng(5)
    assert all(Explorer.choose(rng, 0.0, 7, 9) == 7 for _ in range(100))
