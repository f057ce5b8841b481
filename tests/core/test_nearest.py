"""Nearest-centroid search: the sorted-axis index answers exactly what a full scan answers."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from dqpid.core.nearest import SortedAxisIndex, scan, sq_dist
from dqpid.core.params import ORIGINAL
from dqpid.core.tables import TableTree


def reference(cent: np.ndarray, z: np.ndarray) -> tuple[int, float]:
    """Squared distances in Python floats, axis by axis; the first minimum wins."""
    best, best_d2 = -1, float("inf")
    for i, row in enumerate(cent):
        d2 = 0.0
        for k in range(len(z)):
            d = float(row[k]) - float(z[k])
            d2 = d * d if k == 0 else d2 + d * d
        if d2 < best_d2:
            best, best_d2 = i, d2
    return best, best_d2


def test_scan_and_squared_distances_by_hand() -> None:
    cent = np.array([[0.0, 0.0], [3.0, 4.0], [1.0, 1.0], [1.0, 1.0]])
    np.testing.assert_array_equal(sq_dist(cent, np.array([1.0, 1.0])), [2.0, 13.0, 0.0, 0.0])
    assert scan(cent, np.array([1.0, 1.0])) == (2, 0.0)  # a tie goes to the lower row
    assert scan(cent, np.array([3.0, 3.0])) == (1, 1.0)


lattice = st.integers(-12, 12).map(lambda v: v / 4)  # coarse: exact ties are common
rows = st.lists(st.tuples(lattice, lattice), min_size=1, max_size=40)


@settings(max_examples=60, deadline=None)
@given(st.lists(rows, min_size=1, max_size=6), st.lists(st.tuples(lattice, lattice),
                                                        min_size=1, max_size=8))
def test_index_matches_a_full_scan_as_rows_are_appended(
    batches: list[list[tuple[float, float]]], queries: list[tuple[float, float]]
) -> None:
    cent = np.zeros((0, 2))
    index = SortedAxisIndex()
    for batch in batches:
        cent = np.vstack([cent, np.array(batch, dtype=float)])
        index.update(cent, len(cent))
        assert list(np.diff(index.keys) >= 0) == [True] * (len(cent) - 1)
        assert sorted(index.order.tolist()) == list(range(len(cent)))
        for q in queries:
            z = np.array(q, dtype=float)
            assert index.nearest(cent, z) == reference(cent, z)


def test_index_on_many_spread_rows_visits_few_and_still_agrees() -> None:
    rng = np.random.default_rng(5)
    cent = rng.uniform(-1, 1, size=(20_000, 2))
    index = SortedAxisIndex()
    index.update(cent, 15_000)  # rows beyond count are not part of the answer
    for z in rng.uniform(-1.2, 1.2, size=(30, 2)):
        assert index.nearest(cent, z) == scan(cent[:15_000], z)
    index.update(cent, 20_000)
    for z in rng.uniform(-1.2, 1.2, size=(30, 2)):
        assert index.nearest(cent, z) == scan(cent, z)


def test_non_finite_queries_and_rows_fall_back_to_the_scan() -> None:
    cent = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    index = SortedAxisIndex()
    index.update(cent, 3)
    for z in (np.array([np.nan, 0.0]), np.array([np.inf, 0.0])):
        i, d2 = index.nearest(cent, z)
        j, e2 = scan(cent, z)
        assert i == j and (d2 == e2 or (np.isnan(d2) and np.isnan(e2)))
    bad = np.vstack([cent, [[np.nan, 0.0]]])
    index.update(bad, 4)
    assert not index.usable
    i, d2 = index.nearest(bad, np.array([1.9, 0.0]))
    assert i == 3 and np.isnan(d2)  # numpy's argmin takes the first nan, and so does the index


def test_a_large_table_answers_through_the_index_like_a_scan() -> None:
    tree = TableTree(ORIGINAL, state_dim=2, rng=np.random.default_rng(0))
    root = tree.add_root(np.array([0.5, 0.5]))
    rng = np.random.default_rng(9)
    for zc in rng.uniform(-1, 1, size=(3_000, 2)):
        tree.add_centroid(root, zc)
    queries = rng.uniform(-1, 1, size=(20, 2))
    for z in queries:
        i, d = tree.nearest(root, z)
        j, e2 = scan(root.centroids, z)
        assert (i, d) == (j, float(np.sqrt(e2)))
    for zc in rng.uniform(-1, 1, size=(10, 2)):  # a few more: the remembered answers refresh
        tree.add_centroid(root, zc)
    for z in queries:
        j, e2 = scan(root.centroids, z)
        assert tree.nearest(root, z) == (j, float(np.sqrt(e2)))
