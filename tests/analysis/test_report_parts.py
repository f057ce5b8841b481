"""The report's pieces on hand-made inputs: alignment, depth per DOF, refinement kinds, JSON."""

from __future__ import annotations

import json
import math
from typing import Any

import numpy as np
from hypothesis import given
from hypothesis import strategies as st

from dqpid.analysis.report import dof_depth, finite, refinement_events, step_series
from dqpid.schemas.messages import AgentStatus, Refinement


def status(step: int, *, reward: tuple[float, ...] = (), depth: tuple[int, ...] = (1,),
           tables: tuple[int, ...] = (1,), refinements: tuple[Refinement, ...] = (),
           t_ns: int = 0) -> AgentStatus:
    n = len(tables)
    return AgentStatus(agent_id="agent0", step=step, reward=reward, epsilon=(0.1 * step,) * n,
                       depth=depth, max_depth=depth, tables=tables, centroids=tables,
                       actions=(0,) * n, gains=(1.0,) * 4, refinements=refinements, t_ns=t_ns)


def test_step_series_takes_rewards_from_the_next_status_and_depth_from_its_own() -> None:
    statuses = [status(0, depth=(1, 1), tables=(1, 1)),
                status(1, reward=(0.5, -0.5), depth=(2, 1), tables=(2, 1)),
                status(2, reward=(0.7, 0.1), depth=(2, 3), tables=(2, 3))]
    s = step_series(statuses, n_steps=3, step_s=1.0)
    assert s.t_s.tolist() == [1.0, 2.0, 3.0]
    assert s.reward[:2].tolist() == [[0.5, -0.5], [0.7, 0.1]]
    assert np.isnan(s.reward[2]).all()  # status 3 is missing: step 2's reward is unknown
    assert s.depth.tolist() == [[1, 1], [2, 1], [2, 3]]
    assert s.tables[:2].tolist() == [[2, 1], [2, 3]]
    assert s.epsilon[0].tolist() == [0.1, 0.1]


def test_step_series_without_statuses_is_all_nan() -> None:
    s = step_series([], n_steps=2, step_s=0.5)
    assert s.reward.shape == (2, 1) and np.isnan(s.reward).all() and np.isnan(s.depth).all()


def test_dof_depth_per_dof_joint_and_unknown() -> None:
    per_dof = dof_depth(np.array([[1.0, 2.0], [3.0, 2.0]]), ticks_per_step=2)
    assert per_dof.tolist() == [[1, 2], [1, 2], [3, 2], [3, 2]]
    joint = dof_depth(np.array([[1.0], [2.0]]), ticks_per_step=1)
    assert joint.tolist() == [[1, 1], [2, 2]]
    unknown = dof_depth(np.array([[np.nan], [4.0]]), ticks_per_step=1)
    assert np.isnan(unknown[0]).all() and unknown[1].tolist() == [4, 4]


def ref(learner: int, parent: int, child: int, depth: int) -> Refinement:
    return Refinement(learner=learner, parent=parent, child=child, depth=depth,
                      centre=(0.5, 1.5))


def test_refinement_kinds_follow_the_parents_depth() -> None:
    statuses = [
        status(3, refinements=(ref(0, 0, 1, 2),), t_ns=3_000_000_000),
        status(5, refinements=(ref(0, 1, 2, 2), ref(1, 0, 1, 1))),
        status(8, refinements=(ref(0, 7, 3, 3),), t_ns=8_000_000_000),
    ]
    events = refinement_events(statuses, step_s=1.0)
    assert [(e["step"], e["t_s"], e["learner"], e["kind"]) for e in events] == [
        (2, 3.0, 0, "zoom"),  # root (depth 1) -> depth 2
        (4, 5.0, 0, "move"),  # depth 2 -> depth 2: recentred; no t_ns: step x step_s
        (4, 5.0, 1, "move"),  # another learner's root -> depth 1
        (7, 8.0, 0, "?"),  # parent 7 was never recorded
    ]
    assert events[0]["centre"] == [0.5, 1.5]


json_values = st.recursive(
    st.none() | st.booleans() | st.integers() | st.floats() | st.text(max_size=5),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=3), inner,
                                                                 max_size=4),
    max_leaves=20,
)


@given(json_values)
def test_finite_makes_strict_json_and_keeps_finite_values(value: Any) -> None:
    cleaned = finite(value)
    text = json.dumps(cleaned, allow_nan=False)  # raises on any NaN or infinity left
    if isinstance(value, float) and math.isfinite(value):
        assert json.loads(text) == value
    if isinstance(value, float) and not math.isfinite(value):
        assert cleaned is None


def test_finite_on_a_summary_like_dictionary() -> None:
    assert finite({"a": [1.0, float("nan")], "b": {"c": float("inf"), "d": 2}}) == {
        "a": [1.0, None], "b": {"c": None, "d": 2}}


def test_the_agent_table_names_an_integral_time_gain_t_i() -> None:
    from dqpid.analysis.report_learner import agent_table
    from dqpid.schemas.scenario import scenario_from_dict

    summary = {"agent": {"initial_gains": [1.0, 0.5, 1.0, 0.4],
                         "final_gains": [1.1, 0.6, 1.2, 0.3], "gain_travel": [0.1] * 4}}
    ti = scenario_from_dict({"name": "x", "preset": "original", "agent": {"gain_param": "ti"}})
    html = agent_table(summary, ti)
    assert "T_i[v_x]" in html and "T_i[w_z]" in html and "k_i" not in html
    assert "k_i[v_x]" in agent_table(summary, scenario_from_dict({"name": "x"}))
