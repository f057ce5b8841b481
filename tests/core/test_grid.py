"""Gain grids and depth schedules, by hand."""

from __future__ import annotations

import numpy as np
import pytest

from dqpid.core.grid import build_grid, grid_bounds, nearest_action, radius_at, step_at


@pytest.mark.parametrize(
    "depth, step",
    [(1, 0.3), (2, 0.1), (3, 0.3 / 6.75), (4, 0.025), (5, 0.016), (8, 0.00625)],
)
def test_step_schedule(depth: int, step: float) -> None:
    assert step_at(depth, 0.3) == pytest.approx(step)


@pytest.mark.parametrize(
    "depth, rho",
    [
        (1, 0.1),
        (2, 0.07625),
        (3, 0.064375),
        (4, 0.0525),
        (5, 0.040625),
        (6, 0.02875),
        (7, 0.016875),
        (8, 0.005),
    ],
)
def test_radius_schedule(depth: int, rho: float) -> None:
    assert radius_at(depth, 0.1, 0.005, 8) == pytest.approx(rho)


def test_schedules_reject_depth_zero() -> None:
    with pytest.raises(ValueError):
        step_at(0, 0.3)
    with pytest.raises(ValueError):
        radius_at(0, 0.1, 0.005, 8)


def test_additive_grid_first_gain_fastest() -> None:
    grid, c = build_grid([0.5, 1.0], 0.3, "additive", 0.01, 50.0)
    expected = [[g0, g1] for g1 in (0.7, 1.0, 1.3) for g0 in (0.2, 0.5, 0.8)]
    np.testing.assert_allclose(grid, expected)
    np.testing.assert_array_equal(c, [0.5, 1.0])
    np.testing.assert_allclose(grid[4], [0.5, 1.0])  # index 4 = all centre


def test_four_gains_make_81_actions_with_40_the_centre() -> None:
    grid, _ = build_grid([0.5, 0.51, 0.5, 0.51], 0.3, "additive", 0.01, 50.0)
    assert grid.shape == (81, 4)
    np.testing.assert_allclose(grid[40], [0.5, 0.51, 0.5, 0.51])
    np.testing.assert_allclose(grid[1 + 3 * 2], [0.5, 0.81, 0.2, 0.21])


def test_zero_centre_rule() -> None:
    grid, _ = build_grid([0.0], 0.3, "additive", 0.01, 50.0)
    np.testing.assert_allclose(grid[:, 0], [0.0, 0.3, 0.6])


def test_negative_values_clip_to_zero() -> None:
    grid, _ = build_grid([0.1], 0.3, "additive", 0.01, 50.0)
    np.testing.assert_allclose(grid[:, 0], [0.0, 0.1, 0.4])


def test_duplicates_removed_after_clipping_keep_first_and_order() -> None:
    grid, _ = build_grid([2.0, 1.0], 0.5, "additive", 0.01, 2.0)
    # gain 0 values {1.5, 2, 2.5 -> 2}: the third column of every row duplicates the second
    expected = [[1.5, 0.5], [2.0, 0.5], [1.5, 1.0], [2.0, 1.0], [1.5, 1.5], [2.0, 1.5]]
    np.testing.assert_allclose(grid, expected)
    assert len(np.unique(grid, axis=0)) == len(grid)


def test_multiplicative_grid_lifts_zero_to_the_floor() -> None:
    grid, c = build_grid([1.0, 0.0], 1.0, "multiplicative", 0.01, 50.0)
    expected = [[g0, g1] for g1 in (0.005, 0.01, 0.02) for g0 in (0.5, 1.0, 2.0)]
    np.testing.assert_allclose(grid, expected)
    np.testing.assert_allclose(c, [1.0, 0.01])


def test_multiplicative_ceiling() -> None:
    grid, _ = build_grid([40.0], 0.5, "multiplicative", 0.01, 50.0)
    np.testing.assert_allclose(grid[:, 0], [40.0 / 1.5, 40.0, 50.0])


def test_bounds_and_nearest_action() -> None:
    grid, _ = build_grid([0.5, 1.0], 0.3, "additive", 0.01, 50.0)
    lo, hi = grid_bounds(grid)
    np.testing.assert_allclose(lo, [0.2, 0.7])
    np.testing.assert_allclose(hi, [0.8, 1.3])
    assert nearest_action(grid, np.array([0.75, 0.76])) == 2  # (0.8, 0.7)
    assert nearest_action(grid, np.array([0.5, 1.0])) == 4


def test_bad_centre() -> None:
    with pytest.raises(ValueError, match="finite"):
        build_grid([np.nan], 0.3, "additive", 0.01, 50.0)


def test_hybrid_grid_takes_the_larger_of_additive_and_multiplicative_steps() -> None:
    from dqpid.core.grid import gain_values

    # small gain: the additive step dominates (0.04 -> 0.54, down clipped at 0)
    assert gain_values(0.04, 0.5, "hybrid", 50.0).tolist() == pytest.approx([0.0, 0.04, 0.54])
    # large gain: the factor f = 1.5 dominates (5 -> 7.5 up, 5 / 1.5 down)
    assert gain_values(5.0, 0.5, "hybrid", 50.0).tolist() == pytest.approx([10 / 3, 5.0, 7.5])
    # zero gain: the additive rule {0, s, 2s}
    assert gain_values(0.0, 0.5, "hybrid", 50.0).tolist() == pytest.approx([0.0, 0.5, 1.0])
    # the ceiling still clips
    assert gain_values(40.0, 0.5, "hybrid", 50.0).tolist() == pytest.approx([80 / 3, 40.0, 50.0])


def test_shrink_makes_the_step_small_enough_for_a_non_negative_low_value() -> None:
    from dqpid.core.grid import gain_values

    # c 0.1, s 0.3: 0.3*0.9^n <= 0.1 first at n = 11 (0.9^10 = 0.349 > 1/3 >= 0.9^11 = 0.314)
    s = 0.3 * 0.9**11
    assert gain_values(0.1, 0.3, "additive", 50.0, shrink=True).tolist() == pytest.approx(
        [0.1 - s, 0.1, 0.1 + s])
    assert gain_values(0.5, 0.3, "additive", 50.0, shrink=True).tolist() == pytest.approx(
        [0.2, 0.5, 0.8])  # nothing below 0: the step stays
    assert gain_values(0.0, 0.3, "additive", 50.0, shrink=True).tolist() == [0.0, 0.3, 0.6]
    grid, _ = build_grid([0.1, 0.5], 0.3, "additive", 0.01, 50.0, shrink=True)
    assert grid.shape == (9, 2)  # three distinct values per gain, where clipping would keep 0
    np.testing.assert_allclose(grid_bounds(grid)[0], [0.1 - s, 0.2])


def test_a_non_positive_integral_time_becomes_the_step() -> None:
    grid, _ = build_grid([0.5, 0.1], 0.3, "additive", 0.01, 50.0,
                         integral_time=[False, True])
    assert sorted(set(grid[:, 0].tolist())) == pytest.approx([0.2, 0.5, 0.8])
    assert sorted(set(grid[:, 1].tolist())) == pytest.approx([0.1, 0.3, 0.4])  # 0 -> 0.3
    # a zero centre {0, s, 2s} has Ti {s, s, 2s}: the duplicate is dropped
    grid, _ = build_grid([0.0], 0.3, "additive", 0.01, 50.0, integral_time=[True])
    assert grid[:, 0].tolist() == pytest.approx([0.3, 0.6])
