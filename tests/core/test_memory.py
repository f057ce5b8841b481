"""Temporal memory: N equal consecutive comparisons fire invariance; warm-up never counts."""

from __future__ import annotations

import pytest

from dqpid.core.memory import InvarianceMemory


def test_fires_after_n_equal_comparisons_and_restarts() -> None:
    m = InvarianceMemory(3, "table_state_action")
    k = m.key(0, 1, 2)
    assert [m.observe(k) for _ in range(4)] == [False, False, False, True]  # 4 equal steps
    assert [m.observe(k) for _ in range(3)] == [False, False, True]  # restarted at 0


def test_a_different_key_breaks_the_run() -> None:
    m = InvarianceMemory(2, "table_state_action")
    a, b = m.key(0, 0, 1), m.key(0, 1, 1)
    assert [m.observe(x) for x in (a, a, b, b, b)] == [False, False, False, False, True]


def test_table_action_key_ignores_the_state() -> None:
    m = InvarianceMemory(2, "table_action")
    assert m.key(3, 0, 5) == m.key(3, 7, 5)
    assert [m.observe(m.key(3, s, 5)) for s in (0, 1, 2)] == [False, False, True]


def test_warm_up_is_recorded_but_never_counted() -> None:
    m = InvarianceMemory(2, "table_state_action")
    k = m.key(0, 0, 0)
    for _ in range(10):
        m.record(k)
    assert m.count == 0
    # the first counted comparison is against the last warm-up key
    assert [m.observe(k), m.observe(k)] == [False, True]


def test_n_must_be_positive() -> None:
    with pytest.raises(ValueError, match=">= 1"):
        InvarianceMemory(0, "table_action")
