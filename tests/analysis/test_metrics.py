"""Tracking metrics against hand-computed values."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from dqpid.analysis.metrics import (
    mahalanobis_mean,
    overshoot,
    phase_bounds,
    segment_bounds,
    settling_time,
    tracking_metrics,
)
from dqpid.schemas.plant import CHANGE_DUE_EPS_S


def test_segment_bounds_splits_on_any_dof_change() -> None:
    ref = np.array([[1, 0], [1, 0], [1, 1], [2, 1], [2, 1]], float)
    assert segment_bounds(ref) == [(0, 2), (2, 3), (3, 5)]


def test_settling_time_is_the_first_sample_after_the_last_one_outside_the_band() -> None:
    # python-control's step_info: err[0] at the step (t = 0); |e| >= band is outside.
    err = np.array([0.5, 0.1, 0.01, 0.03, 0.01, 0.0])
    assert settling_time(err, band=0.02, dt_s=0.1) == pytest.approx(0.4)
    assert settling_time(np.array([0.5, 0.02, 0.0]), 0.02, 0.1) == pytest.approx(0.2)  # on it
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
    # Outside until tick 3 (its end at 0.4 s); tick 4's end, 0.5 s, is the first sample after.
    assert m["settling_time_s"]["v_x"] == pytest.approx(0.5)
    assert m["mean_euclidean"] == pytest.approx(0.5)
    assert len(m["segments"]) == 1


def test_unsettled_segment_counts_as_its_duration() -> None:
    dt = 0.1
    ref = np.array([[1.0, 0.0]] * 5 + [[2.0, 0.0]] * 5)
    y = np.array([[1.0, 0.0]] * 5 + [[1.0, 0.0]] * 5)
    m = tracking_metrics(np.arange(10) * dt, ref, y, dt)
    assert m["settled_fraction"]["v_x"] == 0.5
    # The first step (from rest to 1) is outside the band only at the step: settled at the
    # first tick's end, 0.1 s; the second never settles and counts as its 0.5 s.
    assert m["settling_time_s"]["v_x"] == pytest.approx((0.1 + 0.5) / 2)
    # w_z's set point is 0 from the start: no step, so no settling time at all
    assert (m["settling_time_s"]["w_z"], m["settled_fraction"]["w_z"]) == (None, None)


def test_mahalanobis_of_original_is_bounded_by_sqrt2_whatever_the_scale() -> None:
    rng = np.random.default_rng(0)
    for scale in (1e-3, 1.0, 1e3):
        e = rng.normal(size=(500, 2)) * scale
        assert mahalanobis_mean(e) <= np.sqrt(2) + 1e-9


def _phased_trace(n: int = 10, dt: float = 0.1) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Tick ends (as recorded), a constant set point, and y off by 1 on v_x in ticks 0-3 and
    by 2 on w_z in ticks 4-9 (errors e = ref - y: +1 and -2)."""
    t = (np.arange(n) + 1) * dt
    ref = np.tile([0.5, -0.5], (n, 1))
    y = ref.copy()
    y[:4, 0] -= 1.0
    y[4:, 1] += 2.0
    return t, ref, y


def test_without_a_plant_change_one_phase_is_the_whole_run_exactly() -> None:
    t, ref, y = _phased_trace()
    m = tracking_metrics(t, ref, y, 0.1)
    (phase,) = m["phases"]
    assert (phase["t0_s"], phase["t1_s"]) == (0.0, 1.0)
    assert phase["iae"] == m["iae"] and phase["rmse"] == m["rmse"]  # the same expressions


def test_a_change_between_tick_starts_begins_its_phase_with_the_next_tick() -> None:
    t, ref, y = _phased_trace()
    # 0.35 s is inside tick 3 (0.3-0.4 s): it applies at tick 4, whose start is 0.4 s.
    first, second = tracking_metrics(t, ref, y, 0.1, change_t_s=[0.35])["phases"]
    assert (first["t0_s"], first["t1_s"], second["t0_s"], second["t1_s"]) == (0.0, 0.4, 0.4, 1.0)
    assert first["iae"] == pytest.approx({"v_x": 4 * 1.0 * 0.1, "w_z": 0.0}, abs=1e-15)
    assert first["rmse"] == pytest.approx({"v_x": 1.0, "w_z": 0.0}, abs=1e-15)
    assert second["iae"] == pytest.approx({"v_x": 0.0, "w_z": 6 * 2.0 * 0.1}, abs=1e-15)
    assert second["rmse"] == pytest.approx({"v_x": 0.0, "w_z": 2.0}, abs=1e-15)


def test_a_change_on_a_tick_boundary_begins_its_phase_with_that_tick() -> None:
    t, ref, y = _phased_trace(20)
    recorded = np.round(t * 1e9) / 1e9  # as read back from t_ns
    # In floating point the recorded start of tick 11 (its end minus T) lies below 1.1 s; the
    # plant applies a change at 1.1 s at tick 11 all the same (1.1 <= 11·T + eps).
    assert recorded[11] - 0.1 < 1.1 <= 11 * 0.1 + CHANGE_DUE_EPS_S
    for times in (t, recorded):
        for change_s, k in ((0.2, 2), (0.4, 4), (0.7, 7), (1.1, 11)):
            assert phase_bounds(times, 0.1, [change_s]) == [(0, k), (k, 20)], (change_s, k)
    first, second = tracking_metrics(recorded, ref, y, 0.1, change_t_s=[0.4])["phases"]
    assert (first["t1_s"], second["t0_s"], second["t1_s"]) == (0.4, 0.4, 2.0)
    assert first["iae"]["w_z"] == 0.0 and second["iae"]["v_x"] == 0.0


def test_changes_the_run_did_not_reach_or_started_with_make_no_boundary() -> None:
    t, ref, y = _phased_trace()
    # 1.0 s is the run's end: the tick that would apply it never ran; 0 is in force throughout
    for changes in ([1.0], [400.0], [0.0], [0.0, 1.0, 400.0]):
        (phase,) = tracking_metrics(t, ref, y, 0.1, change_t_s=changes)["phases"]
        assert (phase["t0_s"], phase["t1_s"]) == (0.0, 1.0), changes
    # changes due at the same tick make one boundary, in any order
    assert phase_bounds(t, 0.1, [0.8, 0.35, 0.4, 400.0]) == [(0, 4), (4, 8), (8, 10)]
    assert phase_bounds(np.zeros(0), 0.1, [0.4]) == []


@given(change_s=st.floats(0.0, 3.0), dt=st.sampled_from([0.1, 0.05, 0.02]))
def test_a_phase_begins_at_the_tick_the_plant_applies_the_change(change_s: float,
                                                                 dt: float) -> None:
    """DisturbedPlant applies a change at the first tick k with t_s <= k·T + eps."""
    n = 100
    t = (np.arange(n) + 1) * dt
    applied = next((k for k in range(n) if change_s <= k * dt + CHANGE_DUE_EPS_S), n)
    expected = [(0, applied), (applied, n)] if 0 < applied < n else [(0, n)]
    assert phase_bounds(t, dt, [change_s]) == expected


def test_gain_names_follow_the_parametrization() -> None:
    from dqpid.analysis.metrics import gain_names

    assert gain_names(4) == ["k_p[v_x]", "k_i[v_x]", "k_p[w_z]", "k_i[w_z]"]
    assert gain_names(4, "ti") == ["k_p[v_x]", "T_i[v_x]", "k_p[w_z]", "T_i[w_z]"]
    assert gain_names(6)[2] == "k_d[v_x]"
