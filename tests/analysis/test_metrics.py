"""Tracking metrics against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest

from dqpid.analysis.metrics import (
    mahalanobis_mean,
    overshoot,
    segment_bounds,
    settling_time,
    tracking_metrics,
)


def test_segment_bounds_splits_on_any_dof_change() -> None:
    ref = np.array([[1, 0], [1, 0], [1, 1], [2, 1], [2, 1]], float)
    assert segment_bounds(ref) == [(0, 2), (2, 3), (3, 5)]


def test_settling_time_is_first_time_after_which_error_stays_in_band() -> None:
    err = np.array([0.5, 0.1, 0.01, 0.03, 0.01, 0.0])
    assert settling_time(err, band=0.02, dt_s=0.1) == pytest.approx(0.4)
    assert settling_time(np.array([0.0, 0.01]), 0.02, 0.1) == 0.0
    assert settling_time(np.array([0.0, 0.5]), 0.02, 0.1) is None


def test_overshoot_is_fraction_of_step_past_the_set_point() -> None:
    y = np.array([0.2, 0.6, 1.2, 1.0])
    assert overshoot(y, ref=1.0, ref_before=0.0) == pytest.approx(0.2)
    # a downward step: going below the new set point is overshoot
    assert overshoot(np.array([0.5, -0.1]), ref=0.0, ref_before=1.0) == pytest.approx(0.1)
    assert overshoot(np.array([0.5, 0.9]), ref=1.0, ref_before=0.0) == 0.0
    # no set-point step: noise around the set point is not overshoot
    assert overshoot(np.array([0.101, 0.099]), ref=0.1, ref_before=0.1) is None


def test_overshoot_is_measured_against_the_set_point_step_of_the_dof_that_stepped() -> None:
    """Segments start when either DOF's set point changes; the other DOF has no step there."""
    dt = 0.1
    t = (np.arange(6) + 1) * dt  # each tick's end, as recorded
    ref = np.array([[1.0, 0.5]] * 3 + [[1.0, -0.5]] * 3)  # only w_z steps at tick 3
    y = np.array([[0.0, 0.0], [1.0, 0.5], [1.01, 0.5],
                  [0.99, 0.5], [1.02, -0.7], [1.0, -0.5]])
    m = tracking_metrics(t, ref, y, dt)
    first, second = m["segments"]
    assert (first["t_start_s"], second["t_start_s"]) == (0.0, 0.3)  # when the set point changed
    assert first["v_x"]["overshoot"] == pytest.approx(0.01)  # 1.01 past 1.0, step 0 -> 1
    assert second["v_x"]["overshoot"] is None  # v_x held 1.0: its 0.02 of noise is no step
    assert (second["v_x"]["stepped"], second["v_x"]["settling_time_s"]) == (False, None)
    assert m["settled_fraction"]["v_x"] == 1.0  # over its one step, not two segments
    assert second["w_z"]["overshoot"] == pytest.approx(0.2)  # -0.7 past -0.5, step of 1.0
    assert m["overshoot"]["v_x"] == pytest.approx(0.01)
    assert m["overshoot"]["w_z"] == pytest.approx(0.1)  # mean of 0 (first step) and 0.2


def test_tracking_metrics_hand_computed() -> None:
    dt = 0.1
    t = np.arange(8) * dt
    ref = np.tile([1.0, -0.5], (8, 1))
    y = np.zeros((8, 2))
    y[4:, 0] = 1.0  # v reaches the set point at tick 4
    y[:, 1] = -0.5  # w exact all along
    m = tracking_metrics(t, ref, y, dt, band_rel=0.05, band_abs=0.02)
    assert m["iae"]["v_x"] == pytest.approx(4 * 1.0 * dt)
    assert m["iae"]["w_z"] == pytest.approx(0.0)
    assert m["rmse"]["v_x"] == pytest.approx(np.sqrt(4 / 8))
    assert m["rmse_final"]["v_x"] == pytest.approx(0.0)
    assert m["settling_time_s"]["v_x"] == pytest.approx(0.4)
    assert m["mean_euclidean"] == pytest.approx(0.5)
    assert len(m["segments"]) == 1


def test_unsettled_segment_counts_as_its_duration() -> None:
    dt = 0.1
    ref = np.array([[1.0, 0.0]] * 5 + [[2.0, 0.0]] * 5)
    y = np.array([[1.0, 0.0]] * 5 + [[1.0, 0.0]] * 5)
    m = tracking_metrics(np.arange(10) * dt, ref, y, dt)
    assert m["settled_fraction"]["v_x"] == 0.5
    assert m["settling_time_s"]["v_x"] == pytest.approx((0.0 + 0.5) / 2)
    # w_z's set point is 0 from the start: no step, so no settling time at all
    assert (m["settling_time_s"]["w_z"], m["settled_fraction"]["w_z"]) == (None, None)


def test_mahalanobis_of_original_is_bounded_by_sqrt2_whatever_the_scale() -> None:
    rng = np.random.default_rng(0)
    for scale in (1e-3, 1.0, 1e3):
        e = rng.normal(size=(500, 2)) * scale
        assert mahalanobis_mean(e) <= np.sqrt(2) + 1e-9
