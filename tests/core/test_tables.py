"""Tables and the tree: centroids, refinement (zoom, move, reuse, stay), navigation."""

from __future__ import annotations

from typing import Any

import msgspec
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dqpid.core.params import ORIGINAL, AgentParams
from dqpid.core.tables import TableTree


def tree(root: Any = (0.5, 0.5), **kw: Any) -> TableTree:
    p = msgspec.structs.replace(ORIGINAL, **kw)
    t = TableTree(p, state_dim=2, rng=np.random.default_rng(0))
    t.add_root(np.array(root, dtype=float))
    return t


def z(*v: float) -> np.ndarray:
    return np.array(v, dtype=float)


def test_centroids_q_rows_and_coverage() -> None:
    tr = tree()
    root = tr.tables[0]
    assert root.n_actions == 9
    assert tr.add_centroid(root, z(0.0, 0.0)) == 0
    assert tr.add_centroid(root, z(0.5, 0.0)) == 1
    assert np.all((root.qa > -1.0) & (root.qa <= -0.5)) and np.all(root.qb <= -0.5)
    assert not np.array_equal(root.qa[0], root.qa[1])
    assert tr.nearest(root, z(0.4, 0.0)) == (1, pytest.approx(0.1))
    assert tr.covers(root, z(0.1, 0.0))  # distance == rho is covered
    assert not tr.covers(root, z(0.25, 0.0))


def test_optimistic_rows() -> None:
    tr = tree(q_init="optimistic", gamma=0.5)
    root = tr.tables[0]
    tr.add_centroid(root, z(0.0, 0.0))
    assert np.all(root.qa == 2.0) and np.all(root.qb == 2.0)


def test_growth_keeps_rows() -> None:
    tr = tree()
    root = tr.tables[0]
    pts = np.random.default_rng(1).uniform(-1, 1, size=(50, 2))
    for p in pts:
        tr.add_centroid(root, p)
    np.testing.assert_array_equal(root.centroids, pts)
    assert root.qa.shape == (50, 9)


def test_zoom_then_reuse_never_duplicates() -> None:
    tr = tree()
    root = tr.tables[0]
    tr.add_centroid(root, z(0.0, 0.0))
    r = tr.refine(0, 0, 2, z(0.01, 0.0))  # action 2 = (0.8, 0.2)
    assert r.kind == "zoom" and r.child == 1 and r.located == type(r.located)(1, 0)
    child = tr.tables[1]
    assert (child.depth, child.parent) == (2, 0)
    assert child.step == pytest.approx(0.1) and child.rho == pytest.approx(0.07625)
    np.testing.assert_allclose(child.centre, [0.8, 0.2])
    np.testing.assert_array_equal(child.centroids, [[0.0, 0.0]])  # the parent's centroid
    again = tr.refine(0, 0, 2, z(0.0, 0.01))
    assert again.kind == "reuse" and again.child == 1 and len(tr.tables) == 2


def test_refine_adds_x_next_to_the_child_when_outside_its_radius() -> None:
    tr = tree()
    tr.add_centroid(tr.tables[0], z(0.0, 0.0))
    r = tr.refine(0, 0, 4, z(0.09, 0.0))  # covered by the root (0.1), not by the child
    assert r.located.table == 1 and r.located.state == 1
    np.testing.assert_array_equal(tr.tables[1].centroids, [[0.0, 0.0], [0.09, 0.0]])


def test_stay_at_l_max() -> None:
    tr = tree(l_max=1)
    tr.add_centroid(tr.tables[0], z(0.0, 0.0))
    r = tr.refine(0, 0, 3, z(0.0, 0.0))
    assert r.kind == "stay" and r.child == -1 and r.located.table == 0 and len(tr.tables) == 1


def test_recentre_moves_on_edge_and_zooms_on_centre() -> None:
    tr = tree(recentre=True)
    tr.add_centroid(tr.tables[0], z(0.0, 0.0))
    move = tr.refine(0, 0, 5, z(0.0, 0.0))  # action 5 = (0.8, 0.5): an edge
    moved = tr.tables[move.child]
    assert move.kind == "move" and moved.depth == 1 and moved.step == pytest.approx(0.3)
    np.testing.assert_allclose(moved.centre, [0.8, 0.5])
    zoom = tr.refine(move.child, 0, 4, z(0.0, 0.0))  # all-centre action
    assert zoom.kind == "zoom" and tr.tables[zoom.child].depth == 2


def test_recentre_zooms_when_the_moved_grid_would_be_identical() -> None:
    # centre 0 gives {0, s, 2s}; recentring on s would give {0, s, 2s} again
    tr = tree(root=(0.0, 0.0), recentre=True)
    tr.add_centroid(tr.tables[0], z(0.0, 0.0))
    action = 1 + 3 * 1  # (0.3, 0.3): index 1 of both gains
    np.testing.assert_allclose(tr.tables[0].actions[action], [0.3, 0.3])
    assert tr.refine(0, 0, action, z(0.0, 0.0)).kind == "zoom"


def make_two_branches() -> TableTree:
    """root {A=(0,0), B=(0.5,0)}; child 1 at A; child 2 at B; child 3 (of 2) at B."""
    tr = tree()
    root = tr.tables[0]
    tr.add_centroid(root, z(0.0, 0.0))
    tr.add_centroid(root, z(0.5, 0.0))
    assert tr.refine(0, 0, 4, z(0.0, 0.0)).child == 1
    assert tr.refine(0, 1, 4, z(0.5, 0.0)).child == 2
    assert tr.refine(2, 0, 4, z(0.5, 0.0)).child == 3
    return tr


def test_navigation_descends_into_covering_children() -> None:
    tr = make_two_branches()
    loc = tr.locate(0, z(0.5, 0.01))
    assert (loc.table, loc.state) == (3, 0)
    assert tr.tables[3].depth == 3


def test_navigation_climbs_then_re_descends() -> None:
    tr = make_two_branches()
    loc = tr.locate(1, z(0.5, 0.01))  # child 1 (at A) does not cover: climb to root, go to B
    assert (loc.table, loc.state) == (3, 0)


def test_navigation_stops_at_the_covering_ancestor() -> None:
    tr = make_two_branches()
    loc = tr.locate(3, z(0.58, 0.0))  # outside 3 (0.064) and 2 (0.076), inside root (0.1)
    assert (loc.table, loc.state) == (0, 1)


def test_root_adds_a_centroid_when_nothing_covers() -> None:
    tr = make_two_branches()
    loc = tr.locate(3, z(3.0, 3.0))
    assert (loc.table, loc.state) == (0, 2)
    np.testing.assert_array_equal(tr.tables[0].centroids[2], [3.0, 3.0])


def test_single_state_space() -> None:
    tr = tree(state_space="single")
    root = tr.tables[0]
    tr.add_centroid(root, z(0.3, 0.3))
    assert tr.nearest(root, z(100.0, -5.0)) == (0, 0.0)
    assert tr.covers(root, z(100.0, -5.0))
    with pytest.raises(ValueError, match="exactly one centroid"):
        tr.add_centroid(root, z(0.0, 0.0))
    r = tr.refine(0, 0, 2, z(9.0, 9.0))
    assert r.located == type(r.located)(1, 0) and tr.tables[1].n == 1


def brute_nearest(cent: np.ndarray, q: np.ndarray) -> tuple[int, float]:
    """Reference: squared distances axis by axis, the first minimum wins (ties: lowest index)."""
    diffs = [[float(c[k]) - float(q[k]) for k in range(len(q))] for c in cent]
    d2 = [sum(d * d for d in row) for row in diffs]
    i = min(range(len(d2)), key=lambda j: (d2[j], j))
    return i, float(np.sqrt(d2[i]))


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.lists(st.integers(-8, 8), min_size=1, max_size=6), min_size=1, max_size=5),
    st.lists(st.tuples(st.integers(-8, 8), st.integers(-8, 8)), min_size=1, max_size=6),
)
def test_remembered_lookups_match_a_full_scan_as_tables_grow(
    batches: list[list[int]], queries: list[tuple[int, int]]
) -> None:
    # A coarse lattice (multiples of 0.25) makes exact ties common: the lower index must win.
    tr = tree()
    root = tr.tables[0]
    qs = [z(a / 4, b / 4) for a, b in queries]
    for batch in batches:
        for v in batch:
            tr.add_centroid(root, z(v / 4, (v * 3 % 5) / 4))
        for q in qs:
            assert tr.nearest(root, q) == brute_nearest(root.centroids, q)
            assert tr.nearest_memo(root, q) == brute_nearest(root.centroids, q)[0]


def test_remembered_lookups_are_forgotten_when_the_tables_are_replaced() -> None:
    tr = tree()
    root = tr.tables[0]
    tr.add_centroid(root, z(0.0, 0.0))
    tr.add_centroid(root, z(1.0, 0.0))
    assert tr.nearest(root, z(0.9, 0.0))[0] == 1
    other = tree()  # as a checkpoint restore does: a new list of tables with the same ids
    other.add_centroid(other.tables[0], z(1.0, 0.0))
    other.add_centroid(other.tables[0], z(0.0, 0.0))
    tr.tables = other.tables
    assert tr.nearest(tr.tables[0], z(0.9, 0.0))[0] == 0


def test_bracketing_prefers_the_deepest_table() -> None:
    tr = tree()
    tr.add_centroid(tr.tables[0], z(0.0, 0.0))
    tr.refine(0, 0, 8, z(0.0, 0.0))  # child centred on (0.8, 0.8), step 0.1
    assert tr.bracketing(z(0.75, 0.85)) == 1
    assert tr.bracketing(z(0.3, 0.5)) == 0
    assert tr.bracketing(z(5.0, 0.5)) == -1


ops = st.lists(
    st.tuples(st.integers(0, 80), st.floats(-0.3, 0.3), st.floats(-0.3, 0.3)),
    min_size=1,
    max_size=30,
)


@settings(max_examples=40, deadline=None)
@given(
    steps=ops,
    grid=st.sampled_from(["additive", "multiplicative"]),
    recentre=st.booleans(),
    l_max=st.integers(1, 8),
)
def test_refinement_only_shrinks_and_respects_l_max(
    steps: list[tuple[int, float, float]], grid: str, recentre: bool, l_max: int
) -> None:
    p: AgentParams = msgspec.structs.replace(ORIGINAL, grid=grid, recentre=recentre, l_max=l_max)
    tr = TableTree(p, state_dim=2, rng=np.random.default_rng(0))
    tr.add_root(np.array([0.5, 1.0]))
    tr.add_centroid(tr.tables[0], z(0.0, 0.0))
    cur, state = 0, 0
    for action, a, b in steps:
        t = tr.tables[cur]
        r = tr.refine(cur, state, action % t.n_actions, z(a, b))
        cur, state = r.located.table, r.located.state
    for t in tr.tables[1:]:
        parent = tr.tables[t.parent]
        assert t.rho <= parent.rho and t.step <= parent.step
        assert t.depth in (parent.depth, parent.depth + 1) and 1 <= t.depth <= l_max
        assert np.all(t.actions >= 0) and np.all(np.isfinite(t.actions))
        assert len(np.unique(t.actions, axis=0)) == t.n_actions
    # every table but the root is exactly one child entry: no duplicated refinement
    assert sum(len(t.children) for t in tr.tables) == len(tr.tables) - 1


def test_shrink_applies_to_child_grids_not_the_root() -> None:
    tr = tree(root=(0.05, 0.5), grid_floor="shrink")
    root = tr.tables[0]
    np.testing.assert_allclose(root.lo, [0.0, 0.2])  # the root clips, as the authors' code
    tr.add_centroid(root, z(0.0, 0.0))
    r = tr.refine(0, 0, 1, z(0.01, 0.0))  # action 1 = (0.05, 0.2)
    child = tr.tables[r.child]
    np.testing.assert_allclose(child.centre, [0.05, 0.2])
    # step s(2) = 0.1 > 0.05: 0.1 * 0.9^7 is the first step with 0.05 - s >= 0 (0.9^6 = 0.53)
    np.testing.assert_allclose(child.lo, [0.05 - 0.1 * 0.9**7, 0.1])
    assert child.step == pytest.approx(0.1) and child.n_actions == 9


def test_integral_time_grids_never_hold_a_zero_ti_and_damp_to_the_highest() -> None:
    tr = tree(root=(0.5, 0.05), gain_param="ti")
    root = tr.tables[0]
    assert sorted(set(root.actions[:, 1].tolist())) == pytest.approx([0.05, 0.3, 0.35])
    damp = tr.damping_action(0, np.array([True, True]), kp_up=False, per_dof=2)
    np.testing.assert_allclose(root.actions[damp], [0.5, 0.35])  # least integral action
