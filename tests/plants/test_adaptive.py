"""The adaptive tuner on synthetic first-order plants whose answers are known in closed form."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from dqpid.core.pid import IncrementalPid
from dqpid.plants.adaptive import (
    AdaptivePiTuner,
    AdaptiveSettings,
    FirstOrderModel,
    Rls,
    first_order_model,
    simc_pi,
)

DT_S = 0.1
TICKS = 10  # per learning step


def test_rls_converges_to_a_first_order_plant() -> None:
    rng = np.random.default_rng(3)
    a, b, c = 0.9, 0.2, 0.05
    rls = Rls(4, forgetting=0.995, p0=100.0, p_trace_max=1e4)
    y, u_prev = 0.0, 0.0
    for k in range(2000):
        u = float(rng.choice([-1.0, 1.0])) if k % 7 == 0 else u_prev  # telegraph input
        y_next = a * y + b * u + c + rng.normal(0.0, 0.002)
        rls.update(np.array([y, u, u_prev, 1.0]), y_next)
        y, u_prev = y_next, u
    assert rls.theta[0] == pytest.approx(a, abs=0.01)
    assert rls.theta[1] == pytest.approx(b, abs=0.01)
    assert rls.theta[2] == pytest.approx(0.0, abs=0.01)
    assert rls.theta[3] == pytest.approx(c, abs=0.01)


def test_the_discrete_model_reads_as_its_continuous_first_order_plant() -> None:
    gain, tau = 2.0, 1.5
    a = math.exp(-DT_S / tau)
    model = first_order_model([a, gain * (1 - a), 0.0, 0.0], DT_S)
    assert model.gain == pytest.approx(gain)
    assert model.tau_s == pytest.approx(tau)
    assert model.theta_s == pytest.approx(DT_S / 2)  # the zero-order hold alone
    # half the input one tick later: half a tick of extra mean delay
    assert first_order_model([a, 0.5, 0.5, 0.0], DT_S).theta_s == pytest.approx(DT_S)
    # an integrator: τ/K is the inverse slope, T/b
    integrator = first_order_model([1.0, 0.04, 0.0, 0.0], DT_S)
    assert integrator.tau_s == math.inf
    assert integrator.tau_over_k == pytest.approx(DT_S / 0.04)


def test_simc_gains_follow_skogestads_formula() -> None:
    lag = FirstOrderModel(gain=2.0, tau_s=1.5, theta_s=0.3, tau_over_k=0.75)
    kp, ki = simc_pi(lag, tau_c_s=0.3)
    assert kp == pytest.approx(1.5 / (2.0 * (0.3 + 0.3)))  # kp = τ / (K (τc + θ))
    assert ki == pytest.approx(kp / 1.5)  # τI = min(τ, 4 (τc + θ)) = τ
    slow = FirstOrderModel(gain=2.0, tau_s=10.0, theta_s=0.3, tau_over_k=5.0)
    kp, ki = simc_pi(slow, tau_c_s=0.3)
    assert ki == pytest.approx(kp / (4 * 0.6))  # τI = 4 (τc + θ) < τ


def closed_loop(tuner: AdaptivePiTuner, gain_of_step: list[float], ref_of_step: list[float],
                noise: float = 0.0, seed: int = 0) -> list[np.ndarray]:
    """A first-order plant K(1 − a)/(z − a) on one DOF under the loop's PI; the tuner sees
    y and u as ControlLoop records them and sets the gains at each step boundary."""
    rng = np.random.default_rng(seed)
    a = math.exp(-DT_S / 1.0)
    pid = IncrementalPid(1, DT_S, u_max=5.0, gain_form="pid" if tuner.per_dof == 3 else "pi")
    pid.set_gains(tuner.gains)
    x = y = 0.0
    tuner.start([y])
    held = []
    for gain, ref in zip(gain_of_step, ref_of_step, strict=True):
        ys, us = np.empty((TICKS, 1)), np.empty((TICKS, 1))
        for k in range(TICKS):
            u = pid.update([ref - y])
            x = a * x + gain * (1 - a) * float(u[0])
            y = x + rng.normal(0.0, noise)
            ys[k], us[k] = y, u
        tuner.observe(ys, us)
        held.append(tuner.retune())
        pid.set_gains(held[-1])
    return held


def square_wave(steps: int, period: int = 8) -> list[float]:
    return [0.5 if (i // period) % 2 == 0 else -0.5 for i in range(steps)]


def one_dof_tuner(gains: tuple[float, float] = (1.0, 1.0)) -> AdaptivePiTuner:
    return AdaptivePiTuner(gains, n_dof=1, dt_s=DT_S, u_max=5.0, gain_max=50.0)


def test_the_tuner_retunes_after_the_plant_gain_doubles() -> None:
    tuner = one_dof_tuner()
    steps = 200
    held = closed_loop(tuner, [1.0] * (steps // 2) + [2.0] * (steps // 2), square_wave(steps))
    before, after = held[steps // 2 - 1], held[-1]
    model = first_order_model([math.exp(-DT_S), 1 - math.exp(-DT_S), 0.0, 0.0], DT_S)
    expected = np.array(simc_pi(model, max(model.theta_s, tuner.settings.tau_c_min_s)))
    assert before == pytest.approx(expected, rel=0.15)  # converged to the SIMC design
    assert after == pytest.approx(expected / 2.0, rel=0.15)  # kp and ki halve with K doubled
    assert tuner.retunes[0] >= 2


def test_gain_changes_are_rate_limited_and_clipped() -> None:
    settings = AdaptiveSettings()
    tuner = one_dof_tuner((60.0, 0.2))  # above gain_max: clipped from the start
    assert tuner.gains[0] == 50.0
    held = [tuner.gains.copy(), *closed_loop(tuner, [1.0] * 60, square_wave(60))]
    for prev, new in itertools.pairwise(held):
        limit = np.maximum(settings.rate * prev, settings.min_step)
        assert np.all(np.abs(new - prev) <= limit + 1e-12)
        assert np.all((new >= 0.0) & (new <= 50.0))
    assert not np.allclose(held[-1], held[0])


def test_without_excitation_the_gains_are_kept() -> None:
    tuner = one_dof_tuner((1.0, 1.0))
    held = closed_loop(tuner, [1.0] * 100, [0.0] * 100, noise=0.002)  # regulation at rest
    assert all(np.array_equal(g, [1.0, 1.0]) for g in held)
    assert tuner.retunes[0] == 0


def test_pid_form_keeps_kd_and_designs_kp_ki() -> None:
    tuner = AdaptivePiTuner([1.0, 1.0, 0.03], n_dof=1, dt_s=DT_S, u_max=5.0, gain_max=50.0)
    held = closed_loop(tuner, [1.0] * 100, square_wave(100))
    assert held[-1][2] == 0.03
    assert not np.allclose(held[-1][:2], [1.0, 1.0])
