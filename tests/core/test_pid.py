"""Incremental PID: coefficients, ticks by hand, clamp anti-windup, bumpless switching."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dqpid.core.pid import (
    IncrementalPid,
    MeasurementFilter,
    from_gain_param,
    pid_coefficients,
    split_gains,
    ti_coefficients,
    to_gain_param,
)


def test_coefficients_by_hand() -> None:
    # kp 2, ki 1, kd 0.5, T 0.1: k1 = 2 + 0.1 + 5, k2 = -2 - 10, k3 = 5
    k1, k2, k3 = pid_coefficients(np.array([2.0]), np.array([1.0]), np.array([0.5]), 0.1)
    assert k1[0] == pytest.approx(7.1)
    assert k2[0] == pytest.approx(-12.0)
    assert k3[0] == pytest.approx(5.0)


def test_integral_time_coefficients_by_hand() -> None:
    # the authors' PI, Kp 2, Ti 0.5 s, T 0.1: k1 = Kp = 2, k2 = -Kp + Kp*T/Ti = -1.6, k3 = 0
    k1, k2, k3 = ti_coefficients(np.array([2.0]), np.array([0.5]), 0.1)
    assert (k1[0], k2[0], k3[0]) == pytest.approx((2.0, -1.6, 0.0))


def test_integral_time_pi_puts_the_integral_on_the_previous_error() -> None:
    pid = IncrementalPid(1, 0.1, 0.8, "pi", "ti")
    pid.set_gains([2.0, 0.5])
    # du = Kp*(e_k - e_{k-1}) + Kp*T/Ti*e_{k-1}: no integral on the first tick (e_{-1} = 0)
    assert pid.update([0.1])[0] == pytest.approx(0.2)
    assert pid.update([0.1])[0] == pytest.approx(0.2 + 0.4 * 0.1)
    assert pid.update([0.3])[0] == pytest.approx(0.24 + 2.0 * 0.2 + 0.4 * 0.1)
    # the same PI by parallel gains (ki = Kp/Ti = 4) integrates e_k instead
    ki_pid = IncrementalPid(1, 0.1, 0.8, "pi")
    ki_pid.set_gains([2.0, 4.0])
    assert ki_pid.update([0.1])[0] == pytest.approx(0.2 + 0.4 * 0.1)


def test_integral_time_must_be_positive() -> None:
    pid = IncrementalPid(2, 0.1, 0.8, "pi", "ti")
    with pytest.raises(ValueError, match="every Ti"):
        pid.set_gains([1.0, 0.5, 1.0, 0.0])
    with pytest.raises(ValueError, match="needs gain_form 'pi'"):
        IncrementalPid(2, 0.1, 0.8, "pid", "ti")


def test_parallel_gains_convert_to_integral_time_and_back() -> None:
    ti = to_gain_param([2.0, 4.0, 1.0, 0.0, 3.0, 0.01, 60.0, 80.0], "ti", 50.0)
    # Ti = kp/ki; ki = 0 -> gain_max; Ti above gain_max -> gain_max; kp clipped, ki is not
    assert ti.tolist() == pytest.approx([2.0, 0.5, 1.0, 50.0, 3.0, 50.0, 50.0, 50.0 / 80.0])
    assert from_gain_param([2.0, 0.5, 1.0, 4.0], "ti").tolist() == pytest.approx(
        [2.0, 4.0, 1.0, 0.25])
    assert to_gain_param([2.0, 60.0], "ki", 50.0).tolist() == [2.0, 50.0]


def test_split_gains_layout_per_dof() -> None:
    kp, ki, kd = split_gains([1, 2, 3, 4], 2, "pi")
    assert kp.tolist() == [1, 3] and ki.tolist() == [2, 4] and kd.tolist() == [0, 0]
    kp, ki, kd = split_gains([1, 2, 3, 4, 5, 6], 2, "pid")
    assert kp.tolist() == [1, 4] and ki.tolist() == [2, 5] and kd.tolist() == [3, 6]
    with pytest.raises(ValueError, match="expected 4 gains"):
        split_gains([1, 2, 3], 2, "pi")


def test_pi_ticks_clamp_and_anti_windup() -> None:
    pid = IncrementalPid(1, 0.1, 0.8, "pi")
    pid.set_gains([1.0, 2.0])  # k1 = 1 + 2*0.1 = 1.2, k2 = -1
    # history starts at 0: the first tick gets the proportional kick kp*e plus ki*T*e
    assert pid.update([0.5])[0] == pytest.approx(0.6)
    assert pid.update([0.5])[0] == pytest.approx(0.7)  # 0.6 + 1.2*0.5 - 0.5
    assert pid.update([0.5])[0] == pytest.approx(0.8)
    assert pid.update([0.5])[0] == pytest.approx(0.8)  # 0.9 clamped
    # anti-windup: the clamped 0.8 (not 0.9) is the new u_{k-1}
    assert pid.update([-0.1])[0] == pytest.approx(0.8 - 0.12 - 0.5)


def test_pid_derivative_uses_two_past_errors() -> None:
    pid = IncrementalPid(1, 0.1, 100.0, "pid")
    pid.set_gains([1.0, 0.0, 0.1])  # k1 = 1 + 1 = 2, k2 = -1 - 2 = -3, k3 = 1
    pid.update([1.0])  # u = 2
    pid.update([1.0])  # u = 2 + 2 - 3 = 1
    assert pid.update([0.0])[0] == pytest.approx(1.0 + 0.0 - 3.0 + 1.0)


def test_gain_switch_is_bumpless_and_keeps_history() -> None:
    pid = IncrementalPid(2, 0.1, 0.8, "pi")
    pid.set_gains([1.0, 1.0, 1.0, 1.0])
    for _ in range(5):
        pid.update([0.2, -0.1])
    for _ in range(3):
        u_settled = pid.update([0.0, 0.0])
    pid.set_gains([5.0, 9.0, 0.1, 3.0])
    # e = 0 and e_{k-1} = 0: the output does not move whatever the new gains are
    np.testing.assert_array_equal(pid.update([0.0, 0.0]), u_settled)
    # history survives set_gains: the next tick uses the new gains on the stored e_{k-1} = 0
    u = pid.update([0.1, 0.0])
    np.testing.assert_allclose(
        u, np.clip(u_settled + np.array([0.1 * 5 + 0.1 * 9 * 0.1, 0.0]), -0.8, 0.8)
    )


def test_rejects_negative_gains() -> None:
    pid = IncrementalPid(2, 0.1, 0.8, "pi")
    with pytest.raises(ValueError, match=">= 0"):
        pid.set_gains([1.0, -0.1, 1.0, 1.0])


def test_filter_first_order() -> None:
    f = MeasurementFilter(1, 0.1)
    assert f.update([1.0])[0] == pytest.approx(0.1)
    assert f.update([1.0])[0] == pytest.approx(0.19)


@settings(max_examples=60, deadline=None)
@given(
    gains=st.lists(st.floats(0, 50), min_size=4, max_size=4),
    errors=st.lists(st.tuples(st.floats(-10, 10), st.floats(-10, 10)), min_size=1, max_size=40),
    u_max=st.floats(0.05, 5),
)
def test_output_within_limits(
    gains: list[float], errors: list[tuple[float, float]], u_max: float
) -> None:
    pid = IncrementalPid(2, 0.1, u_max, "pi")
    pid.set_gains(gains)
    for e in errors:
        u = pid.update(e)
        assert np.all(np.abs(u) <= u_max)
