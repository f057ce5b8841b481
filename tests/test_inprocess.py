"""The in-process run on the real plants: short learning runs, and full runs marked slow.

The full runs reproduce what the paper shows with `original` (the Husky reaches the set points
and depth l_max = 8 within 400 s) and check that `recommended` learns where learning can show
(a set-point schedule with a plant change) better than its own random initial gains.
"""

from __future__ import annotations

import math
from pathlib import Path

import msgspec
import numpy as np
import pytest

from dqpid.inprocess import make_agent, run_inprocess
from dqpid.schemas.scenario import Scenario, load_scenario, with_overrides

SCENARIOS = Path(__file__).parents[1] / "scenarios"


def scenario(name: str, **overrides: object) -> Scenario:
    return with_overrides(load_scenario(SCENARIOS / f"{name}.toml"), **overrides)


def mean_reward(result_arrays: dict[str, np.ndarray], lo: int, hi: int) -> float:
    reward = result_arrays["reward"]
    return float(reward.reshape(len(reward), -1)[lo:hi].mean())


def all_finite(metrics: dict[str, object]) -> bool:
    for key in ("rmse", "rmse_final", "iae", "settling_time_s", "overshoot"):
        values = metrics[key]
        assert isinstance(values, dict)
        if not all(math.isfinite(v) for v in values.values()):
            return False
    return True


@pytest.mark.parametrize("plant", ["husky", "quadrotor"])
def test_short_original_run_refines_and_its_reward_rises(plant: str) -> None:
    result = run_inprocess(scenario(plant, steps=60, preset="original"))
    arrays = result.trace.arrays()
    assert all_finite(result.summary["metrics"]) and all_finite(result.summary["metrics_raw"])
    assert result.summary["agent"]["max_depth"] >= 2
    assert mean_reward(arrays, 40, 60) > mean_reward(arrays, 0, 20) + 0.1
    assert len(arrays["t_s"]) == 600


@pytest.mark.parametrize("plant", ["husky-schedule", "quadrotor-schedule"])
def test_short_recommended_run_moves_its_gains_and_its_reward_rises(plant: str) -> None:
    result = run_inprocess(scenario(plant, steps=60, preset="recommended"))
    arrays = result.trace.arrays()
    assert all_finite(result.summary["metrics"])
    assert mean_reward(arrays, 40, 60) > mean_reward(arrays, 0, 20) + 0.1
    assert np.any(np.abs(result.summary["agent"]["gain_travel"]) > 0.1)


def test_baseline_holds_the_learners_initial_gains() -> None:
    s = scenario("husky", steps=5)
    fixed = run_inprocess(s, baseline="fixed-initial")
    gains = fixed.trace.arrays()["gains"]
    assert np.all(gains == gains[0])
    assert gains[0].tolist() == make_agent(s).root_gains.tolist()


@pytest.mark.slow
def test_original_reproduces_the_papers_husky_run() -> None:
    result = run_inprocess(scenario("husky", preset="original"))
    m, agent = result.summary["metrics"], result.summary["agent"]
    assert agent["max_depth"] == 8  # l_max, as the paper reports within 400 s
    assert m["rmse_final"]["v_x"] < 0.005 and m["rmse_final"]["w_z"] < 0.005
    assert agent["reward_last_quarter"] > 0.95


@pytest.mark.slow
@pytest.mark.timeout(900)  # six 800-step runs: the 120 s hang guard is too short on a busy host
def test_recommended_beats_its_random_initial_gains_on_the_husky_schedule() -> None:
    learned, fixed = [], []
    for seed in (1, 2, 3):
        s = scenario("husky-schedule", seed=seed)
        learned.append(run_inprocess(s).summary["metrics"]["iae"])
        fixed.append(run_inprocess(s, baseline="fixed-initial").summary["metrics"]["iae"])
    for dof in ("v_x", "w_z"):
        ratio = np.mean([x[dof] for x in learned]) / np.mean([x[dof] for x in fixed])
        assert ratio < 0.9, f"{dof}: recommended / fixed initial = {ratio:.2f}"


def autotune_start(name: str, steps: int) -> Scenario:
    sc = scenario(name, steps=steps)
    return msgspec.structs.replace(
        sc, agent=msgspec.structs.replace(sc.agent, initial_gains="autotune"))


def test_an_autotune_start_counts_its_prefix_and_starts_the_learner_on_its_gains() -> None:
    sc = autotune_start("husky", 20)
    result = run_inprocess(sc)
    tuned = result.summary["autotune"]
    assert tuned["t1_s"] == pytest.approx(80.0) and tuned["ticks"] == 800
    assert result.summary["sim_time_s"] == pytest.approx(80.0 + 20 * sc.step_s)
    assert len(result.trace.arrays()["t_s"]) == 800 + 20 * sc.timing.ticks_per_step
    assert result.agent is not None
    assert result.agent.root_gains.tolist() == tuned["gains"]
    # The same run with those gains given as initial_gains learns the same, bar the prefix.
    given = msgspec.structs.replace(sc, agent=msgspec.structs.replace(
        sc.agent, initial_gains=tuple(tuned["gains"])))
    assert make_agent(given).root_gains.tolist() == tuned["gains"]


def test_fixed_autotune_holds_the_gains_of_its_own_prefix() -> None:
    sc = scenario("husky", steps=15)
    result = run_inprocess(sc, baseline="fixed-autotune")
    gains = result.trace.arrays()["gains"]
    tuned = result.summary["autotune"]["gains"]
    assert np.all(gains[800:] == tuned) and result.summary["agent"]["initial_gains"] == tuned
    assert result.summary["sim_time_s"] == pytest.approx(80.0 + 15 * sc.step_s)
    assert "autotune" not in run_inprocess(sc, baseline="fixed-tuned").summary


def test_the_authors_variant_learns_and_records_kp_and_ti() -> None:
    from dqpid.analysis.compare import STANDARD_VARIANTS, scenario_for
    from dqpid.core.pid import to_gain_param
    from dqpid.plants.tuning import cached_gains

    sc = scenario_for(scenario("husky"), STANDARD_VARIANTS["original-authors"], 3, 80)
    assert (sc.agent.gain_param, sc.agent.grid_floor, sc.agent.rule) == ("ti", "shrink",
                                                                         "cross_max")
    result = run_inprocess(sc)
    agent = result.summary["agent"]
    assert agent["gain_names"] == ["k_p[v_x]", "T_i[v_x]", "k_p[w_z]", "T_i[w_z]"]
    assert result.agent is not None
    assert result.agent.root_gains.min() >= 0.31  # the authors' max(2U, 0.31) draw
    gains = result.trace.arrays()["gains"]
    assert np.all(gains[:, 1::2] > 0) and agent["max_depth"] >= 2
    # Baselines of a Ti scenario hold their (kp, ki) gains as (Kp, Ti) in the same loop.
    tuned = run_inprocess(sc, baseline="fixed-tuned").trace.arrays()["gains"]
    expected = to_gain_param(cached_gains(sc, "grid"), "ti", sc.agent.gain_max)
    assert np.all(tuned == expected)
    adaptive = run_inprocess(with_overrides(sc, steps=5), baseline="adaptive")
    assert np.all(adaptive.trace.arrays()["gains"][800:, 1::2] > 0)


def test_a_ctrl_c_keeps_the_steps_run_and_says_how_far_it_got() -> None:
    def interrupt_after_ten(step: int, info: dict[str, object]) -> None:
        if step == 9:
            raise KeyboardInterrupt

    sc = scenario("husky", steps=40)
    cut = run_inprocess(sc, progress=interrupt_after_ten)
    assert cut.summary["steps_done"] == 10
    assert cut.summary["stopped"] == "by SIGINT after 10 of 40 steps"
    whole = run_inprocess(with_overrides(sc, steps=10))  # the same ten steps, not cut
    assert np.array_equal(cut.trace.arrays()["y_filt"], whole.trace.arrays()["y_filt"])
    assert cut.summary["metrics"] == whole.summary["metrics"]
    assert "stopped" not in whole.summary
