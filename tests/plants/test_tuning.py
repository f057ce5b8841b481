"""Tuning helpers: the grid search returns its grid's per-DOF optimum; the relay finds Ku, Pu."""

from __future__ import annotations

import json
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from numpy.typing import NDArray

from dqpid.errors import PlantError
from dqpid.plants.loop import ControlLoop
from dqpid.plants.tuning import (
    TunedGains,
    cached_gains,
    compute_gains,
    fixed_gain_iae,
    grid_search_gains,
    nominal_scenario,
    relay_autotune,
    relay_oscillation,
    tuning_cache_key,
    ziegler_nichols,
)
from dqpid.schemas.plant import PlantChange
from tests.plants.plant_helpers import MakeScenario


def test_nominal_scenario_drops_noise_changes_and_schedule(make_scenario: MakeScenario) -> None:
    s = make_scenario(noise=True, changes=[{"t_s": 5.0, "kind": "delay", "value": 1}],
                      raw={"setpoint": {"schedule": [{"t_s": 0, "v_x": 0.2, "w_z": 0.1},
                                                     {"t_s": 9, "v_x": 0.4, "w_z": 0.3}]}})
    n = nominal_scenario(s)
    assert (n.plant.noise_v_mps, n.plant.noise_w_radps, n.plant.changes) == (0.0, 0.0, ())
    assert [(g.v_x, g.w_z) for g in n.setpoint.segments()] == [(0.2, 0.1)]


def test_grid_search_returns_the_per_dof_optimum_of_its_grid(make_scenario: MakeScenario) -> None:
    scenario = make_scenario("husky", 0.33, -0.19)
    kp, ki = (0.5, 2.0), (0.25, 2.0)
    tuned = grid_search_gains(scenario, kp_grid=kp, ki_grid=ki, duration_s=10.0, refine=False)
    loop = ControlLoop(nominal_scenario(scenario), 0)
    scores = {(p, i): fixed_gain_iae(loop, [p, i, p, i], 10.0) for p in kp for i in ki}
    for d in range(2):
        best = min(scores, key=lambda c: scores[c][d])
        assert tuned.gains[2 * d: 2 * d + 2] == best
    assert tuned.runs == 5
    assert tuned.iae == pytest.approx(fixed_gain_iae(loop, tuned.gains, 10.0).tolist())


def test_refinement_never_makes_the_grid_result_worse(make_scenario: MakeScenario) -> None:
    scenario = make_scenario("quadrotor", 0.07, 0.22)
    coarse = grid_search_gains(scenario, kp_grid=(1.0, 2.0), ki_grid=(0.0, 0.5), duration_s=10.0,
                               refine=False)
    fine = grid_search_gains(scenario, kp_grid=(1.0, 2.0), ki_grid=(0.0, 0.5), duration_s=10.0)
    assert all(f <= c + 1e-12 for f, c in zip(fine.iae, coarse.iae, strict=True))
    assert fine.runs == 4 + 9 + 1


@pytest.mark.parametrize("lag", [0, 1, 3])
def test_relay_on_an_integrator_with_delay(lag: int) -> None:
    """y' = K·u(t − L): the relay cycle has period 4L and amplitude h·K·L, L = (lag + ½)·T."""
    k_gain, dt, h = 2.0, 0.1, 0.1
    queue = deque([np.zeros(1)] * lag)
    y = np.zeros(1)

    def tick(u: NDArray[np.float64]) -> NDArray[np.float64]:
        nonlocal y
        queue.append(u.copy())
        y = y + k_gain * dt * queue.popleft()
        return y.copy()

    amp, period = relay_oscillation(tick, np.array([0.5]), np.array([h]), u_max=np.array([1.0]),
                                    alpha=1.0, dt_s=dt, ticks=400)
    lag_s = (lag + 0.5) * dt  # the zero-order hold adds half a period
    assert period[0] == pytest.approx(4 * lag_s)
    assert amp[0] == pytest.approx(h * k_gain * lag_s)


def test_relay_without_oscillation_is_an_error() -> None:
    with pytest.raises(PlantError, match="no sustained oscillation"):
        relay_oscillation(lambda u: np.zeros(1), np.array([1.0]), np.array([0.1]),
                          u_max=np.array([1.0]), alpha=0.1, dt_s=0.1, ticks=100)


def test_ziegler_nichols_rules() -> None:
    assert ziegler_nichols(10.0, 2.0, "pi") == pytest.approx((4.5, 2.7))
    assert ziegler_nichols(10.0, 2.0, "pid") == pytest.approx((6.0, 6.0, 1.5))


@pytest.mark.parametrize(("kind", "v", "w"), [("husky", 0.33, -0.19), ("quadrotor", 0.07, 0.22)])
def test_relay_autotune_gives_stabilising_gains(make_scenario: MakeScenario, kind: str, v: float,
                                                w: float) -> None:
    scenario = make_scenario(kind, v, w)
    result = relay_autotune(scenario)
    assert all(k > 0 and np.isfinite(k) for k in (*result.ku, *result.pu_s, *result.gains))
    loop = ControlLoop(nominal_scenario(scenario), 0)
    loop.reset()
    tail = [loop.step(result.gains if i == 0 else None) for i in range(40)][-10:]
    final_error = np.abs(np.concatenate([r.ref - r.y_filt for r in tail])).max(axis=0)
    assert np.all(final_error < 0.1 * np.abs([v, w]))  # settled on the set point, no limit cycle


def test_cache_key_tracks_what_the_gains_depend_on(make_scenario: MakeScenario) -> None:
    base = make_scenario("husky", 0.3, 0.1)
    key = tuning_cache_key(base, "grid")
    assert tuning_cache_key(base, "relay") != key
    same = make_scenario("husky", 0.3, 0.1, noise=True,
                         changes=[{"t_s": 9.0, "kind": "delay", "value": 1}],
                         raw={"seed": 99, "steps": 7, "name": "other"})
    assert tuning_cache_key(same, "grid") == key
    for other in (make_scenario("husky", 0.4, 0.1), make_scenario("quadrotor", 0.3, 0.1),
                  make_scenario(raw={"timing": {"u_max": [0.5, 0.8]}}),
                  make_scenario(raw={"agent": {"gain_form": "pid"}})):
        assert tuning_cache_key(other, "grid") != key


def test_cached_gains_computes_once_and_survives_corruption(make_scenario: MakeScenario,
                                                           tmp_path: Path) -> None:
    scenario = make_scenario("husky", 0.33, -0.19)
    first = cached_gains(scenario, "relay", tmp_path)
    (entry,) = tmp_path.glob("relay-*.json")
    assert json.loads(entry.read_text())["gains"] == first.tolist()
    entry.write_text(json.dumps({**json.loads(entry.read_text()), "gains": [9, 9, 9, 9]}))
    assert cached_gains(scenario, "relay", tmp_path).tolist() == [9, 9, 9, 9]  # read, not rerun
    entry.write_text("{not json")
    assert np.array_equal(cached_gains(scenario, "relay", tmp_path), first)  # recomputed
    assert np.array_equal(compute_gains(scenario, "relay"), first)
    unknown: Any = "bayes"
    with pytest.raises(PlantError, match="unknown tuning method"):
        compute_gains(scenario, unknown)


def test_nominal_scenario_applies_the_given_changes_from_the_start(
        make_scenario: MakeScenario) -> None:
    s = make_scenario(changes=[{"t_s": 5.0, "kind": "delay", "value": 1}])
    later = [PlantChange(t_s=40.0, kind="delay", value=3),
             PlantChange(t_s=90.0, kind="friction", value=0.4)]
    n = nominal_scenario(s, later)
    assert n.plant.changes == (PlantChange(t_s=0.0, kind="delay", value=3),
                               PlantChange(t_s=0.0, kind="friction", value=0.4))
    assert nominal_scenario(s).plant.changes == ()


def test_grid_search_on_a_changed_plant_tunes_it_not_the_nominal_one(
        make_scenario: MakeScenario) -> None:
    # 300 ms of command delay: the aggressive gains that win on the direct link limit-cycle.
    scenario = make_scenario("husky", 0.33, -0.19)
    delay = [PlantChange(t_s=123.0, kind="delay", value=3)]

    def tune(changes: list[PlantChange]) -> TunedGains:
        return grid_search_gains(scenario, kp_grid=(0.5, 4.0), ki_grid=(0.5, 8.0),
                                 duration_s=10.0, refine=False, changes=changes)

    nominal, changed = tune([]), tune(delay)
    assert nominal.gains != changed.gains
    assert max(changed.gains) < max(nominal.gains)
    loop = ControlLoop(nominal_scenario(scenario, delay), 0)
    assert changed.iae == pytest.approx(fixed_gain_iae(loop, changed.gains, 10.0).tolist())
    assert np.all(fixed_gain_iae(loop, changed.gains, 10.0)
                  <= fixed_gain_iae(loop, nominal.gains, 10.0))
