"""The three update rules and greedy selection on a hand-filled 2-state × 3-action table."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dqpid.core.qlearning import greedy_action, update
from dqpid.core.tables import Table


def table(qa: list[list[float]], qb: list[list[float]]) -> Table:
    a = np.array(qa, dtype=float)
    actions = np.array([[0.0], [1.0], [2.0]])
    return Table(
        id=0,
        depth=1,
        parent=-1,
        rho=0.1,
        step=1.0,
        centre=np.array([1.0]),
        actions=actions,
        cent=np.zeros((len(a), 1)),
        qa_buf=a.copy(),
        qb_buf=np.array(qb, dtype=float),
        lo=np.array([0.0]),
        hi=np.array([2.0]),
        n=len(a),
    )


QA = [[0.0, 0.2, 0.1], [1.0, 3.0, 2.0]]
QB = [[0.3, 0.0, 0.3], [0.5, -1.0, 4.0]]


@pytest.mark.parametrize(
    "rule, use_a, target",
    [
        ("van_hasselt", True, 0.5 + 0.9 * -1.0),  # a* = argmax QA[1] = 1 -> QB[1, 1]
        ("van_hasselt", False, 0.5 + 0.9 * 2.0),  # a* = argmax QB[1] = 2 -> QA[1, 2]
        ("cross_max", True, 0.5 + 0.9 * 4.0),  # max QB[1]
        ("cross_max", False, 0.5 + 0.9 * 3.0),  # max QA[1]
        ("single", False, 0.5 + 0.9 * 3.0),  # max QA[1]; the B draw is ignored
    ],
)
def test_one_update_by_hand(rule: str, use_a: bool, target: float) -> None:
    t = table(QA, QB)
    updated_a = use_a or rule == "single"
    before = (t.qa if updated_a else t.qb)[0, 1]
    delta = update(t, 0, 1, 0.5, t, 1, alpha=0.2, gamma=0.9, rule=rule, use_a=use_a)  # type: ignore[arg-type]
    assert delta == pytest.approx(target - before)
    changed, untouched = (t.qa, t.qb) if updated_a else (t.qb, t.qa)
    assert changed[0, 1] == pytest.approx(before + 0.2 * (target - before))
    np.testing.assert_array_equal(untouched, np.array(QB if updated_a else QA))
    mask = np.ones((2, 3), bool)
    mask[0, 1] = False
    np.testing.assert_array_equal(changed[mask], np.array(QA if updated_a else QB)[mask])


def test_van_hasselt_value_is_0_08() -> None:
    t = table(QA, QB)
    update(t, 0, 1, 0.5, t, 1, alpha=0.2, gamma=0.9, rule="van_hasselt", use_a=True)
    assert t.qa[0, 1] == pytest.approx(0.08)


def test_bootstrap_from_another_table() -> None:
    t, nxt = table(QA, QB), table([[9.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    update(t, 1, 0, 0.0, nxt, 0, alpha=1.0, gamma=0.5, rule="van_hasselt", use_a=True)
    assert t.qa[1, 0] == pytest.approx(0.5 * 0.0)  # QB_next[0, argmax QA_next[0] = 0]
    update(t, 1, 0, 0.0, nxt, 0, alpha=1.0, gamma=0.5, rule="cross_max", use_a=True)
    assert t.qa[1, 0] == pytest.approx(0.5 * 1.0)


def test_greedy() -> None:
    t = table(QA, QB)
    assert greedy_action(t, 0, "van_hasselt") == 2  # mean row (0.15, 0.1, 0.2)
    assert greedy_action(t, 0, "cross_max") == 2
    assert greedy_action(t, 0, "single") == 1  # QA only
    tie = table([[1.0, 1.0, 0.0]], [[0.0, 0.0, 0.0]])
    assert greedy_action(tie, 0, "van_hasselt") == 0  # ties go to the lowest index


@settings(max_examples=60, deadline=None)
@given(
    rule=st.sampled_from(["van_hasselt", "cross_max", "single"]),
    alpha=st.floats(0.01, 1.0),
    gamma=st.floats(0.0, 0.99),
    steps=st.lists(
        st.tuples(
            st.integers(0, 1),
            st.integers(0, 2),
            st.integers(0, 1),
            st.floats(-1.0, 1.0),
            st.booleans(),
        ),
        min_size=1,
        max_size=200,
    ),
)
def test_q_stays_finite_and_bounded(
    rule: str, alpha: float, gamma: float, steps: list[tuple[int, int, int, float, bool]]
) -> None:
    t = table([[-0.7, -0.6, -0.9], [-1.0, -0.5, -0.8]], [[-0.8, -0.55, -0.6], [-0.9, -0.7, -1]])
    bound = max(1.0, 1.0 / (1.0 - gamma)) * (1 + 1e-9)
    for s, a, s2, r, use_a in steps:
        update(t, s, a, r, t, s2, alpha=alpha, gamma=gamma, rule=rule, use_a=use_a)  # type: ignore[arg-type]
        assert np.all(np.isfinite(t.qa)) and np.all(np.isfinite(t.qb))
        assert np.all(np.abs(t.qa) <= bound) and np.all(np.abs(t.qb) <= bound)
