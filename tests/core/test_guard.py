"""The no-harm guard: segment costs, its phases, and what it does to a learner on the toy plant."""

from __future__ import annotations

import msgspec
import numpy as np
import pytest

from dqpid.core import guard
from dqpid.core.agent import Agent
from dqpid.core.guard import GuardState, Tried
from dqpid.core.params import RECOMMENDED, AgentParams, validate
from tests.core import toy_plant
from tests.core.toy_plant import ToyLoop, run_agent, run_fixed

P = msgspec.structs.replace(RECOMMENDED, no_harm=True, nh_eval=3, nh_window=2, nh_measure=2,
                            nh_margin=0.1)
BAND = np.array([0.02])


def segment(g: GuardState, ref: float, e0: float, errors: list[float], tried: int = 0,
            params: AgentParams = P) -> guard.Verdict:
    """Run one segment at set point `ref` whose steps have constant errors `errors`."""
    guard.open_segment(g, np.array([ref]), np.array([e0]), BAND)
    for _ in range(tried):
        guard.explored(g, Tried(table=3, state=0, action=4))
    for e in errors:
        guard.add_step(g, np.full((10, 1), e), params)
    return guard.close_segment(g, params)


def test_a_segment_costs_its_scored_steps_per_unit_of_its_scale() -> None:
    g = GuardState()
    guard.open_segment(g, np.array([0.5, 0.0]), np.array([0.2, 0.01]), np.array([0.02, 0.02]))
    assert g.seg_scale == (0.2, 0.02)  # no set-point change before the first: |e0|, band
    guard.open_segment(g, np.array([0.1, 0.0]), np.array([0.05, 0.0]), np.array([0.02, 0.02]))
    assert g.seg_scale == pytest.approx((0.4, 0.02))  # the set-point change 0.5 → 0.1
    for e in ([0.2, 0.01], [0.1, 0.01], [0.05, 0.0], [9.0, 9.0]):  # the 4th is past nh_eval
        guard.add_step(g, np.tile(e, (10, 1)), P)
    assert g.seg_steps == 4 and guard.starts_segment(g, np.array([0.1, 0.0]), P)
    assert guard.close_segment(g, P) == ""  # the first of nh_measure = 2 segments
    assert g.costs == [pytest.approx(np.mean([0.35 / 0.4, 0.02 / 0.02]))]


def test_measure_then_revert_when_exploring_costs_more() -> None:
    g = GuardState()
    assert segment(g, 0.5, 0.5, [0.25, 0.25]) == ""
    assert segment(g, 0.0, 0.5, [0.25, 0.25]) == "measured"  # cost (0.25 + 0.25) / 0.5 = 1
    assert g.inc_cost == pytest.approx(1.0) and g.phase == "explore"
    assert segment(g, 0.5, 0.5, [0.5, 0.5]) == ""  # the learner never decided: not counted
    assert g.costs == []
    assert segment(g, 0.0, 0.5, [0.5, 0.5], tried=2) == ""
    assert segment(g, 0.5, 0.5, [0.5, 0.5], tried=1) == "revert"  # 2 > 1 × 1.1
    assert g.phase == "measure" and g.reverts == 1 and g.tried == []


def test_promote_then_restore_when_the_new_gains_measure_worse() -> None:
    g = GuardState(inc_table=1, inc_cost=1.0, phase="explore")
    assert segment(g, 0.5, 0.5, [0.2, 0.2], tried=3) == ""
    assert segment(g, 0.0, 0.5, [0.2, 0.2], tried=1) == "promote"  # 0.8 < 1 × 0.9
    assert guard.most_tried(g) == Tried(3, 0, 4)
    guard.promoted(g, 7)
    assert (g.inc_table, g.prev_table, g.phase, g.promotions) == (7, 1, "measure", 1)
    segment(g, 0.5, 0.5, [0.5, 0.5])
    assert segment(g, 0.0, 0.5, [0.5, 0.5]) == "restore"  # 2 > the replaced 1 × 1.1
    assert (g.inc_table, g.inc_cost, g.phase, g.restores) == (1, 1.0, "explore", 1)


def test_one_far_costlier_explored_segment_reverts_at_once() -> None:
    long_window = msgspec.structs.replace(P, nh_window=5)
    g = GuardState(inc_cost=1.0, phase="explore")
    assert segment(g, 0.5, 0.5, [0.5, 0.5], tried=1, params=long_window) == ""  # 2 < 3 × 1
    assert segment(g, 0.0, 0.5, [1.0, 1.0, 1.0], tried=1, params=long_window) == "revert"  # 6
    assert g.phase == "measure" and g.reverts == 1


def test_a_plant_change_backs_the_gains_off_until_the_cost_is_back() -> None:
    g = GuardState(inc_table=2, inc_cost=1.0, phase="measure")
    segment(g, 0.5, 0.5, [2.0, 2.0])
    assert segment(g, 0.0, 0.5, [2.0, 2.0]) == "detune"  # the same gains: 8 > 3 × 1
    assert (g.changes, g.prev_table, g.prev_cost, g.base_cost) == (1, 2, 8.0, 1.0)
    guard.detuned(g, 5)
    segment(g, 0.5, 0.5, [1.0, 1.0])
    assert segment(g, 0.0, 0.5, [1.0, 1.0]) == "detune"  # better (4 < 8), still > 3 × 1
    assert (g.prev_table, g.prev_cost, g.detunes) == (5, 4.0, 2)
    guard.detuned(g, 6)
    segment(g, 0.5, 0.5, [0.3, 0.3])
    assert segment(g, 0.0, 0.5, [0.3, 0.3]) == "measured"  # 1.2: back within 3× of before
    assert (g.inc_table, g.inc_cost, g.base_cost, g.phase) == (6, pytest.approx(1.2), None,
                                                                "explore")


def test_a_back_off_can_be_measured_in_fewer_segments() -> None:
    """nh_change_measure = 1: each back-off is judged after one segment, an ordinary
    incumbent still after nh_measure (2)."""
    quick = msgspec.structs.replace(P, nh_change_measure=1)
    g = GuardState(inc_table=2, inc_cost=1.0, phase="measure")
    assert segment(g, 0.5, 0.5, [2.0, 2.0], params=quick) == ""  # 1 of 2 (no change yet)
    assert segment(g, 0.0, 0.5, [2.0, 2.0], params=quick) == "detune"
    guard.detuned(g, 5)
    assert segment(g, 0.5, 0.5, [1.0, 1.0], params=quick) == "detune"  # one segment: 4 > 3
    guard.detuned(g, 6)
    assert segment(g, 0.0, 0.5, [0.3, 0.3], params=quick) == "measured"
    assert (g.inc_table, g.inc_cost, g.base_cost) == (6, pytest.approx(1.2), None)
    g.phase = "measure"  # the next measure of this incumbent takes nh_measure segments again
    assert segment(g, 0.5, 0.5, [0.3, 0.3], params=quick) == ""


def test_backing_off_that_costs_more_is_undone() -> None:
    g = GuardState(inc_table=2, inc_cost=1.0, phase="measure")
    segment(g, 0.5, 0.5, [2.0, 2.0])
    assert segment(g, 0.0, 0.5, [2.0, 2.0]) == "detune"
    guard.detuned(g, 5)
    segment(g, 0.5, 0.5, [3.0, 3.0])
    assert segment(g, 0.0, 0.5, [3.0, 3.0]) == "restore"  # 12 > 8 × 1.1: the change wants more
    assert (g.inc_table, g.inc_cost, g.phase) == (2, 8.0, "explore")


def test_within_the_margin_it_explores_on() -> None:
    g = GuardState(inc_cost=1.0, phase="explore")
    segment(g, 0.5, 0.5, [0.26, 0.26], tried=1)
    assert segment(g, 0.0, 0.5, [0.24, 0.24], tried=1) == "explore_on"
    assert g.phase == "explore" and g.tried == [] and g.inc_cost == 1.0


def test_options_are_validated() -> None:
    bad = msgspec.structs.replace(P, nh_eval=0, nh_window=0, nh_measure=0, nh_margin=1.0,
                                  nh_change=1.0, nh_detune=1.0, nh_detunes=-1)
    fields = {p.split(":")[0] for p in validate(bad, 2)}
    assert fields == {"nh_eval", "nh_window", "nh_measure", "nh_margin", "nh_change",
                      "nh_detune", "nh_detunes"}


# --- on the toy plant -------------------------------------------------------------------------
GOOD = np.array([1.2, 2.5, 1.2, 4.0])  # well-damped PI for the toy plant's lags
STEPS = 300


def guarded(params: AgentParams, gains: np.ndarray, **kw: object) -> AgentParams:
    return msgspec.structs.replace(params, initial_gains=tuple(float(g) for g in gains), **kw)


def test_at_a_fixed_set_point_the_loop_keeps_the_incumbent(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(toy_plant, "SCHEDULE", np.array([[0.3, -0.2]]))
    agent = Agent(guarded(RECOMMENDED, GOOD, no_harm=True), seed=5)
    run = run_agent(agent, ToyLoop(seed=5), STEPS)
    fixed = run_fixed(GOOD, ToyLoop(seed=5), STEPS)
    np.testing.assert_array_equal(run["gains"], np.tile(GOOD, (STEPS, 1)))
    np.testing.assert_array_equal(run["abs_err"], fixed)  # the same run as the gains held
    unguarded = run_agent(Agent(guarded(RECOMMENDED, GOOD), seed=5), ToyLoop(seed=5), STEPS)
    assert not np.array_equal(unguarded["gains"], run["gains"])  # without it, gains move


def test_random_exploration_from_good_gains_does_little_harm() -> None:
    """ε = 1 and a wide grid (gains ×4 or /4): every excited decision is a random, mostly bad
    action. The guard reverts the costlier windows: measured at seeds 3 and 4, 1.55 and 1.38
    of the good gains' IAE held fixed, against 2.5 and 3.1 without it."""
    wild = dict(epsilon0=1.0, epsilon1=0.0, k_step=3.0)
    fixed = run_fixed(GOOD, ToyLoop(seed=3), STEPS).sum()
    agent = Agent(guarded(RECOMMENDED, GOOD, no_harm=True, **wild), seed=3)
    with_guard = run_agent(agent, ToyLoop(seed=3), STEPS)["abs_err"].sum()
    without = run_agent(Agent(guarded(RECOMMENDED, GOOD, **wild), seed=3), ToyLoop(seed=3),
                        STEPS)["abs_err"].sum()
    assert sum(s.guard.reverts for s in agent.subs if s.guard) > 0
    assert with_guard < 0.7 * without and without / fixed > 2.0, (with_guard / fixed,
                                                                  without / fixed)


def test_from_poor_gains_it_promotes_better_ones() -> None:
    poor = np.array([0.2, 0.1, 0.2, 0.1])  # sluggish: the error decays over many steps
    agent = Agent(guarded(RECOMMENDED, poor, no_harm=True), seed=2)
    run = run_agent(agent, ToyLoop(seed=2), STEPS)
    fixed = run_fixed(poor, ToyLoop(seed=2), STEPS)
    assert all(s.guard is not None and s.guard.promotions > 0 for s in agent.subs)
    assert run["abs_err"][-100:].sum() < 0.8 * fixed[-100:].sum()


def test_after_a_latency_change_it_backs_off_and_beats_the_gains_held() -> None:
    """At step 150 the commands get 0.5 s of latency: the good gains oscillate behind it.
    The guard sees the cost jump on both DOFs, backs off and ends far below the gains held
    (measured at seeds 1 and 2: 0.46 and 0.34 of their IAE after the change)."""
    for seed in (1, 2):
        runs = []
        for agent in (Agent(guarded(RECOMMENDED, GOOD, no_harm=True), seed=seed), None):
            loop, err = ToyLoop(seed=seed), []
            obs = loop.initial()
            for k in range(400):
                loop.delay_ticks = 5 if k >= 150 else 0
                obs = loop.run(agent.act(obs) if agent is not None else GOOD)
                if agent is not None:
                    agent.learn(agent.observe(obs))
                err.append(np.abs(obs.e_ticks).mean(axis=0))
            runs.append((agent, np.array(err)))
        (agent, guarded_err), (_, fixed_err) = runs
        assert agent is not None
        assert all(s.guard is not None and s.guard.changes >= 1 for s in agent.subs)
        assert guarded_err[150:].sum() < 0.6 * fixed_err[150:].sum()


def _latency_run(params: AgentParams, seed: int) -> tuple[Agent, np.ndarray]:
    """The toy loop with 0.5 s of command latency from step 150; per step mean |e| per DOF."""
    agent, loop, err = Agent(params, seed=seed), ToyLoop(seed=seed), []
    obs = loop.initial()
    for k in range(400):
        loop.delay_ticks = 5 if k >= 150 else 0
        obs = loop.run(agent.act(obs))
        agent.learn(agent.observe(obs))
        err.append(np.abs(obs.e_ticks).mean(axis=0))
    return agent, np.array(err)


def test_a_back_off_can_lower_the_integral_gains_more() -> None:
    """nh_detune_ki backs each ki off by its own factor, so ki/kp falls (a longer integral
    time, the way model-based rules answer more delay); with 0 the back-off keeps ki/kp."""
    base = guarded(RECOMMENDED, GOOD, no_harm=True)
    assert base.nh_detune_ki == 0.4  # the default, chosen by measurement
    for params, factor in ((msgspec.structs.replace(base, nh_detune_ki=0.0), [0.5, 0.5]),
                           (msgspec.structs.replace(base, nh_detune_ki=0.2), [0.5, 0.2])):
        agent, _ = _latency_run(params, seed=1)
        for sub in agent.subs:
            assert sub.guard is not None and sub.guard.changes >= 1
            tables = sub.tree.tables
            assert any(t.parent >= 0 and np.allclose(t.centre, tables[t.parent].centre * factor)
                       for t in tables), "no table is its parent's centre backed off"


def test_the_back_off_factors_are_validated() -> None:
    bad = msgspec.structs.replace(P, nh_detune_ki=1.0, nh_change_measure=-1)
    assert {p.split(":")[0] for p in validate(bad, 2)} == {"nh_detune_ki", "nh_change_measure"}
    good = msgspec.structs.replace(P, nh_detune_ki=0.2, nh_change_measure=1)
    assert validate(good, 2) == []


def test_a_descending_chain_goes_on_while_each_back_off_is_cheaper() -> None:
    """nh_descend: past the cost that ends a chain, back-offs go on while each measures cheaper
    than the one before by nh_margin; the first that does not is kept, one that costs more is
    undone. Without it the chain stops as soon as the cost is back within nh_change."""
    for descend, verdicts in ((0, ["measured"]), (2, ["detune", "detune", "measured"])):
        params = msgspec.structs.replace(P, nh_descend=descend)
        g = GuardState(inc_table=2, inc_cost=1.0, phase="measure")
        segment(g, 0.5, 0.5, [2.0, 2.0], params=params)
        assert segment(g, 0.0, 0.5, [2.0, 2.0], params=params) == "detune"  # 8 > 3 × 1
        got, table = [], 5
        for cost in (0.5, 0.3, 0.29):  # 2, 1.2, 1.16: each below 3 × 1; cheaper, then not
            guard.detuned(g, table)
            segment(g, 0.5, 0.5, [cost, cost], params=params)
            got.append(segment(g, 0.0, 0.5, [cost, cost], params=params))
            if got[-1] != "detune":
                break
            table += 1
        assert got == verdicts
        assert g.base_cost is None and g.phase == "explore"
    params = msgspec.structs.replace(P, nh_descend=2)
    g = GuardState(inc_table=2, inc_cost=1.0, phase="measure")
    for cost in (2.0, 0.5):  # the change (8), then a cheaper back-off (2): descend once more
        segment(g, 0.5, 0.5, [cost, cost], params=params)
        assert segment(g, 0.0, 0.5, [cost, cost], params=params) == "detune"
        guard.detuned(g, g.inc_table + 3)
    segment(g, 0.5, 0.5, [0.6, 0.6], params=params)
    assert segment(g, 0.0, 0.5, [0.6, 0.6], params=params) == "restore"  # 2.4 > 2 × 1.1
    assert (g.inc_table, g.inc_cost) == (5, 2.0)


def test_a_costly_first_measure_probes_lower_gains_without_counting_a_change() -> None:
    for probe, first in ((0.0, "measured"), (5.0, "measured"), (1.0, "detune")):
        params = msgspec.structs.replace(P, nh_probe=probe, nh_descend=1)
        g = GuardState()
        segment(g, 0.5, 0.5, [1.0, 1.0], params=params)
        assert segment(g, 0.0, 0.5, [1.0, 1.0], params=params) == first  # cost 4
        assert g.changes == 0
    guard.detuned(g, 7)
    segment(g, 0.5, 0.5, [0.5, 0.5], params=params)
    assert segment(g, 0.0, 0.5, [0.5, 0.5], params=params) == "detune"  # 2 < 4 × 0.9
    guard.detuned(g, 8)
    segment(g, 0.5, 0.5, [0.6, 0.6], params=params)
    assert segment(g, 0.0, 0.5, [0.6, 0.6], params=params) == "restore"  # 2.4 > 2 × 1.1
    assert (g.inc_table, g.inc_cost, g.changes) == (7, 2.0, 0)


def test_explored_gains_stay_within_the_trust_region() -> None:
    """ε = 1 on a wide grid (gains ×4 or /4 per move): with nh_trust 2 no commanded gain is
    more than 2× or less than half the incumbent's of its moment; without it many are."""
    wild = dict(epsilon0=1.0, epsilon1=0.0, k_step=3.0)
    outside = {}
    for trust in (0.0, 2.0):
        agent = Agent(guarded(RECOMMENDED, GOOD, no_harm=True, nh_trust=trust, **wild), seed=3)
        loop, n = ToyLoop(seed=3), 0
        obs = loop.initial()
        for _ in range(STEPS):
            inc = np.concatenate([s.tree.tables[s.guard.inc_table].centre
                                  for s in agent.subs if s.guard is not None])
            gains = agent.act(obs)
            n += int(np.any((gains > 2 * inc + 1e-9) | (gains < inc / 2 - 1e-9)))
            obs = loop.run(gains)
            agent.learn(agent.observe(obs))
        outside[trust] = n
    assert outside[2.0] == 0 and outside[0.0] > 20, outside


def test_the_probe_descend_and_trust_options_are_validated() -> None:
    bad = msgspec.structs.replace(P, nh_descend=-1, nh_trust=1.0, nh_probe=-0.5)
    assert {p.split(":")[0] for p in validate(bad, 2)} == {"nh_descend", "nh_trust", "nh_probe"}
    good = msgspec.structs.replace(P, nh_descend=4, nh_trust=3.0, nh_probe=1.0)
    assert validate(good, 2) == []
