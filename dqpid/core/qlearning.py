"""The three tabular update rules and greedy selection, on (table, state, action) cells.

With T the table the action was chosen in and T' the table the next state was found in
(T' may be T, a child or an ancestor), for the A draw (B is symmetric, swap the letters):

- `van_hasselt`: a* = argmax QA_T'(s'), target r + γ·QB_T'(s', a*)   (Double Q-learning);
- `cross_max`:   target r + γ·max QB_T'(s')                          (the authors' code);
- `single`:      target r + γ·max QA_T'(s'), only QA exists           (IQ-PID baseline).

Q ← Q + α·(target − Q). Greedy: argmax (QA + QB)/2 (`single`: argmax QA; the A/B draw is
ignored). Ties go to the lowest action index (numpy argmax). With |r| ≤ 1 and α ∈ (0, 1] every
value stays within max(|Q_0|, 1/(1 − γ)), so Q stays finite.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from dqpid.core.params import UpdateRule
from dqpid.core.tables import Table

Array = NDArray[np.float64]


def greedy_action(t: Table, state: int, rule: UpdateRule) -> int:
    """Greedy action of table t at centroid `state`."""
    if rule == "single":
        return int(np.argmax(t.qa[state]))
    return int(np.argmax((t.qa[state] + t.qb[state]) / 2.0))


def td_target(
    t_next: Table, s_next: int, reward: float, gamma: float, rule: UpdateRule, use_a: bool
) -> float:
    """Bootstrapped target for an update of QA (use_a) or QB of the table the action was in."""
    if rule == "single":
        return reward + gamma * float(np.max(t_next.qa[s_next]))
    own, other = (t_next.qa, t_next.qb) if use_a else (t_next.qb, t_next.qa)
    if rule == "van_hasselt":
        a_star = int(np.argmax(own[s_next]))
        return reward + gamma * float(other[s_next, a_star])
    return reward + gamma * float(np.max(other[s_next]))


def update(
    t: Table,
    state: int,
    action: int,
    reward: float,
    t_next: Table,
    s_next: int,
    *,
    alpha: float,
    gamma: float,
    rule: UpdateRule,
    use_a: bool,
) -> float:
    """One tabular update of the drawn Q table at (state, action); returns the TD error."""
    target = td_target(t_next, s_next, reward, gamma, rule, use_a)
    q = t.qa if (use_a or rule == "single") else t.qb
    delta = target - float(q[state, action])
    q[state, action] += alpha * delta
    return delta
