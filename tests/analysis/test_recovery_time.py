"""Recovery times after a plant change, on synthetic series with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from dqpid.analysis.recovery_time import (
    recovery_time,
    recovery_times,
    rolling_sum,
    step_iae,
    summarise,
)


def test_rolling_sum_is_a_trailing_window_shorter_at_the_start() -> None:
    x = np.array([[1.0, 0.0], [2.0, 1.0], [3.0, 0.0], [4.0, 1.0]])
    assert rolling_sum(x, 2).tolist() == [[1.0, 0.0], [3.0, 1.0], [5.0, 1.0], [7.0, 1.0]]
    assert rolling_sum(x, 10)[:, 0].tolist() == [1.0, 3.0, 6.0, 10.0]


def test_step_iae_sums_each_step_after_the_prefix() -> None:
    ref = np.zeros((8, 2))
    y = np.array([[9.0, 9.0]] * 2 + [[1.0, -2.0]] * 3 + [[0.5, 0.0]] * 3)
    steps = step_iae(ref, y, dt_s=0.1, ticks_per_step=3, skip_ticks=2)
    assert steps == pytest.approx(np.array([[0.3, 0.6], [0.15, 0.0]]))
    with pytest.raises(ValueError, match="whole steps"):
        step_iae(ref, y, dt_s=0.1, ticks_per_step=3)


T = np.arange(1.0, 31.0)  # sample ends 1..30 s
ORACLE = np.ones(30)


def _run(bad: dict[int, float]) -> np.ndarray:
    """A rolling IAE of 1.0 (the oracle's) but at these sample ends."""
    run = np.ones(30)
    for t, v in bad.items():
        run[t - 1] = v
    return run


def test_recovery_is_the_first_sample_back_within_the_bound_after_leaving() -> None:
    run = _run({t: 2.0 for t in range(11, 16)} | {16: 1.1})  # out at 11..15, 1.1 ≤ 1.2 at 16
    assert recovery_time(run, ORACLE, T, change_s=10.0, end_s=30.0) == 6.0
    # a later excursion does not move it: the first return counts
    assert recovery_time(_run({11: 2.0, 25: 3.0}), ORACLE, T, 10.0, 30.0) == 2.0


def test_a_run_that_never_leaves_recovered_at_once() -> None:
    assert recovery_time(_run({5: 9.0, 11: 1.2}), ORACLE, T, 10.0, 30.0) == 0.0


def test_a_run_out_at_the_change_or_before_it_leaves_at_the_first_sample_after() -> None:
    run = _run({t: 2.0 for t in range(3, 18)})
    assert recovery_time(run, ORACLE, T, 10.0, 30.0) == 8.0


def test_not_back_by_the_phase_end_is_no_recovery_even_if_back_later() -> None:
    run = _run({t: 2.0 for t in range(11, 26)})  # back at 26, after the next change at 20
    assert recovery_time(run, ORACLE, T, 10.0, 20.0) is None
    assert recovery_time(run, ORACLE, T, 10.0, 30.0) == 16.0
    assert recovery_time(run, ORACLE, T, 10.0, 30.0, ratio=2.5) == 0.0


def test_recovery_times_from_step_samples_take_the_bad_time_plus_the_window() -> None:
    # 100 steps of 1 s; the oracle costs 0.1 a step. The run too, but on v_x, 1.0 a step for
    # 10 steps after the change at 40 s: its rolling 20 s IAE exceeds 1.2 x the oracle's (2.4
    # against 2.0) while one of those steps is in the window, up to the sample ending at 69 s.
    oracle = np.full((100, 2), 0.1)
    run = oracle.copy()
    run[40:50, 0] = 1.0
    times = recovery_times(run, oracle, step_s=1.0, phases=[(40.0, 100.0)])
    assert times == [[30.0, 0.0]]
    assert recovery_times(run, oracle, 1.0, [(40.0, 60.0)]) == [[None, 0.0]]
    assert recovery_times(run, oracle, 1.0, [(40.0, 100.0)], window_s=5.0) == [[15.0, 0.0]]
    with pytest.raises(ValueError, match="whole number"):
        recovery_times(run, oracle, 1.0, [(40.0, 100.0)], window_s=2.5)
    with pytest.raises(ValueError, match="shape"):
        recovery_times(run[:50], oracle, 1.0, [(40.0, 100.0)])


def test_summarise_counts_a_seed_that_never_recovers_as_the_phase_length() -> None:
    some = summarise([10.0, None, 20.0], phase_s=100.0)
    assert (some.mean_s, some.never, some.seeds) == (pytest.approx(130.0 / 3), 1, 3)
    assert some.text == "≥ 43 s (1/3 never)"
    assert summarise([10.0, 20.0], 100.0).text == "15 s"
    assert summarise([None, None], 420.0).text == "> 420 s"
    with pytest.raises(ValueError):
        summarise([], 100.0)
