"""Agent API and mechanics: seeding, step 1, warm-up, invariance, gate, replay, foreign data."""

from __future__ import annotations

from typing import Any

import msgspec
import numpy as np
import pytest

from dqpid.core.agent import Agent
from dqpid.core.learner import ReplayItem
from dqpid.core.observation import Hint, StepObservation, Transition
from dqpid.core.params import ORIGINAL, RECOMMENDED, AgentParams, preset
from dqpid.core.replay import ReplayBuffer
from dqpid.errors import ConfigError, LearnerError
from tests.core.toy_plant import ToyLoop

GREEDY: dict[str, Any] = dict(epsilon0=0.0, epsilon1=0.0)


def params(base: AgentParams = ORIGINAL, **kw: Any) -> AgentParams:
    return msgspec.structs.replace(base, **kw)


def settled(y: Any = (0.2, 0.1), ref: Any = None) -> StepObservation:
    """A step that ended exactly on the set point (reward +1, not excited)."""
    y_arr = np.array(y, dtype=float)
    r = y_arr.copy() if ref is None else np.array(ref, dtype=float)
    e = r - y_arr
    return StepObservation(y=y_arr, ref=r, ref_step=r, e_start=e, e_ticks=np.tile(e, (10, 1)))


def step(agent: Agent, obs: StepObservation, obs_next: StepObservation) -> Any:
    agent.act(obs)
    return agent.learn(agent.observe(obs_next))


def run(agent: Agent, loop: ToyLoop, n: int) -> list[np.ndarray]:
    obs, gains = loop.initial(), []
    for _ in range(n):
        g = agent.act(obs)
        obs = loop.run(g)
        agent.learn(agent.observe(obs))
        gains.append(g)
    return gains


def test_same_seed_same_run_other_seed_other_run() -> None:
    a = run(Agent(ORIGINAL, seed=3), ToyLoop(seed=0), 60)
    b = run(Agent(ORIGINAL, seed=3), ToyLoop(seed=0), 60)
    c = run(Agent(ORIGINAL, seed=4), ToyLoop(seed=0), 60)
    assert all(np.array_equal(x, y) for x, y in zip(a, b, strict=True))
    assert not all(np.array_equal(x, y) for x, y in zip(a, c, strict=True))


def test_root_gains_and_layout_shared_by_factorings() -> None:
    joint = Agent(ORIGINAL, seed=11)
    per = Agent(params(factoring="per_dof"), seed=11)
    np.testing.assert_array_equal(joint.root_gains, per.root_gains)
    assert np.all((joint.root_gains >= 0.0) & (joint.root_gains <= 2.0))
    assert joint.subs[0].tree.tables[0].n_actions == 81
    assert [s.tree.tables[0].n_actions for s in per.subs] == [9, 9]
    assert [s.gain_slice for s in per.subs] == [slice(0, 2), slice(2, 4)]
    np.testing.assert_array_equal(joint.status().gains, joint.root_gains)
    pid = Agent(params(gain_form="pid", factoring="per_dof"), seed=11)
    assert [s.tree.tables[0].n_actions for s in pid.subs] == [27, 27]


def test_first_centroid_is_the_first_state() -> None:
    obs = settled(y=(0.1, -0.3), ref=(0.3, 0.2))
    vel = Agent(ORIGINAL, seed=1)
    vel.act(obs)
    np.testing.assert_allclose(vel.subs[0].tree.tables[0].centroids, [[0.1, -0.3]])
    err = Agent(params(state="error", factoring="per_dof"), seed=1)
    err.act(obs)
    np.testing.assert_allclose([s.tree.tables[0].centroids[0, 0] for s in err.subs], [0.2, 0.5])


def test_state_scale_divides_before_distances() -> None:
    a = Agent(params(state_scale=(1.0, 10.0)), seed=1)
    a.act(settled(y=(0.1, 0.5)))
    np.testing.assert_allclose(a.subs[0].tree.tables[0].centroids, [[0.1, 0.05]])


def test_first_gains_are_a_root_grid_row() -> None:
    a = Agent(ORIGINAL, seed=2)
    g = a.act(settled())
    root = a.subs[0].tree.tables[0]
    assert any(np.array_equal(g, row) for row in root.actions)


def test_warm_up_grows_only_the_root_and_never_counts() -> None:
    a = Agent(params(n_invariance=2, **GREEDY), seed=1)
    fired = []
    for k in range(10):
        far = settled(y=(0.2 + 0.5 * (k == 3), 0.1))  # step 3 ends far away: root grows
        obs = settled() if k != 4 else far
        rep = step(a, obs, far)
        fired.append(rep.invariance[0])
        if k < 8:
            assert rep.warmup and rep.table == (0,) and a.subs[0].memory.count == 0
    assert a.subs[0].tree.tables[0].n == 2
    assert fired == [False] * 9 + [True]  # recorded at 7, counted at 8 and 9


def test_invariance_refines_when_x_next_is_covered() -> None:
    a = Agent(params(n_invariance=2, warmup_steps=0, **GREEDY), seed=1)
    reports = [step(a, settled(), settled()) for _ in range(3)]
    assert [r.invariance[0] for r in reports] == [False, False, True]
    assert reports[-1].refinement == ("zoom",) and reports[-1].depth == (2,)
    assert reports[-1].transition.hints[0].next_table == 1 == a.subs[0].current
    assert a.status().refinements == 1 and a.subs[0].explorer.count == 0  # ε reset


def test_invariance_with_x_next_not_covered_is_a_variant_step() -> None:
    a = Agent(params(n_invariance=2, warmup_steps=0, **GREEDY), seed=1)
    step(a, settled(), settled())
    step(a, settled(), settled())
    rep = step(a, settled(), settled(y=(3.0, 3.0)))
    assert rep.invariance == (True,) and rep.refinement == ("",)
    assert len(a.subs[0].tree.tables) == 1 and a.subs[0].tree.tables[0].n == 2
    assert rep.table == (0,) and a.subs[0].memory.count == 0


def test_learn_gate_skips_settled_steps() -> None:
    a = Agent(RECOMMENDED, seed=1)
    q_before = [s.tree.tables[0].qa.copy() for s in a.subs if s.tree.tables[0].n]
    rep = step(a, settled(), settled())
    assert rep.gated == (True, True) and rep.td_error == (0.0, 0.0) and not rep.stored
    assert len(a.buffer) == 0 and all(s.explorer.count == 0 for s in a.subs)
    assert all(s.memory.previous is None for s in a.subs)
    assert q_before == []  # the root had no centroid before the first act
    q_root = [np.hstack([s.tree.tables[0].qa, s.tree.tables[0].qb]) for s in a.subs]
    # v (DOF 0) starts outside its band, w inside: only the v learner learns
    obs = settled(y=(0.0, 0.1), ref=(0.3, 0.1))
    rep = step(a, obs, settled(y=(0.25, 0.1), ref=(0.3, 0.1)))
    assert rep.gated == (False, True) and rep.stored and len(a.buffer) == 1
    assert a.subs[0].explorer.count == 1 and a.subs[1].explorer.count == 0
    q_now = [np.hstack([s.tree.tables[0].qa, s.tree.tables[0].qb]) for s in a.subs]
    assert not np.array_equal(q_now[0], q_root[0])
    np.testing.assert_array_equal(q_now[1], q_root[1])


def test_replay_starts_above_the_minibatch() -> None:
    a = Agent(params(factoring="per_dof"), seed=5)
    loop, obs, replayed = ToyLoop(seed=1), None, []
    obs = loop.initial()
    for _ in range(36):
        a.act(obs)
        obs = loop.run(a.gains)
        replayed.append(a.learn(a.observe(obs)).replayed)
    assert replayed[:32] == [0] * 32 and replayed[32:] == [64] * 4  # 2 sub-learners x 32


def test_replay_service_contract_reproduces_local_replay() -> None:
    p = params(RECOMMENDED, cer=True, minibatch=8)
    local = Agent(p, seed=9)
    remote = Agent(p, seed=9, local_replay=False)
    service: ReplayBuffer[Transition] = ReplayBuffer(p.replay_capacity)
    loop_a, loop_b = ToyLoop(seed=2), ToyLoop(seed=2)
    obs_a, obs_b = loop_a.initial(), loop_b.initial()
    for _ in range(150):
        ga, gb = local.act(obs_a), remote.act(obs_b)
        np.testing.assert_array_equal(ga, gb)
        obs_a, obs_b = loop_a.run(ga), loop_b.run(gb)
        local.learn(local.observe(obs_a))
        tr = remote.observe(obs_b)
        if remote.stores(tr):
            service.append(tr)
        batch = service.sample(p.minibatch, remote.next_sample_seed(), p.cer)
        rep = remote.learn(tr, batch)
    assert rep.replayed > 0 and len(service) == len(local.buffer) > 8
    for s_l, s_r in zip(local.subs, remote.subs, strict=True):
        for t_l, t_r in zip(s_l.tree.tables, s_r.tree.tables, strict=True):
            np.testing.assert_array_equal(t_l.qa, t_r.qa)
            np.testing.assert_array_equal(t_l.qb, t_r.qb)


def test_own_replay_updates_exactly_the_hinted_cell() -> None:
    a = Agent(params(warmup_steps=0), seed=4)
    run(a, ToyLoop(seed=3), 20)
    sub = a.subs[0]
    tr = a.buffer[5]
    hint = tr.hints[0]
    t = sub.tree.tables[hint.table]
    z = sub.scaled(a.state_of(tr.y, tr.ref))
    state = sub.tree.nearest(t, z)[0]
    qa, qb = t.qa.copy(), t.qb.copy()
    item = ReplayItem(
        z=z,
        z_next=sub.scaled(a.state_of(tr.y_next, tr.ref_next)),
        gains=np.array(tr.gains),
        reward=tr.reward[0],
        hint=hint,
        use_a=hint.use_a,
    )
    assert sub.replay([item]) == (1, 0)
    changed = (t.qa != qa) | (t.qb != qb)
    assert changed.sum() == 1 and changed[state, hint.action]
    assert (t.qa != qa).any() == hint.use_a


def foreign(a: Agent, gains: Any, **kw: Any) -> Transition:
    base = dict(
        source="someone-else",
        seq=0,
        y=(0.2, 0.1),
        ref=(0.2, 0.1),
        gains=tuple(gains),
        reward=(0.5,),
        y_next=(0.2, 0.1),
        ref_next=(0.2, 0.1),
        excited=(True, True),
        hints=(Hint(99, 99, 99, True),),
    )
    return Transition(**{**base, **kw})


def test_foreign_transitions_map_to_the_nearest_bracketed_action_or_are_skipped() -> None:
    a = Agent(ORIGINAL, seed=6, local_replay=False)
    root = a.subs[0].tree.tables[0]
    a.act(settled())
    gains = root.actions[13] + 0.01  # inside the root's grid, nearest to action 13
    q = (root.qa.copy(), root.qb.copy())
    batch = [
        foreign(a, gains),  # mapped (the bogus hint is ignored: not our transition)
        foreign(a, np.full(4, 1000.0)),  # no table brackets these gains
        foreign(a, gains[:2]),  # wrong gain count
    ]
    assert a.pending is not None and a.pending.decisions[0].action != 13
    rep = a.learn(a.observe(settled()), batch)
    assert (rep.replayed, rep.skipped) == (1, 2) and a.status().skipped_foreign == 2
    changed = (root.qa != q[0]) | (root.qb != q[1])
    assert changed[0, 13]  # the foreign update (the online one touched the chosen action)


def test_learn_in_the_wrong_order_raises() -> None:
    a = Agent(ORIGINAL, seed=1)
    with pytest.raises(LearnerError, match="call act"):
        a.observe(settled())
    a.act(settled())
    with pytest.raises(LearnerError, match="again before learn"):
        a.act(settled())
    with pytest.raises(LearnerError, match="before observe"):
        a.learn(foreign(a, a.gains))
    tr = a.observe(settled())
    assert a.observe(settled()) is tr  # idempotent
    with pytest.raises(LearnerError, match="step 0"):
        a.learn(msgspec.structs.replace(tr, seq=5))


def test_invalid_params_raise_config_error() -> None:
    with pytest.raises(ConfigError, match="alpha"):
        Agent(params(alpha=0.0))
    with pytest.raises(ConfigError, match="state_scale"):
        Agent(ORIGINAL, n_dof=3)


def test_status_fields() -> None:
    a = Agent(params(factoring="per_dof"), seed=8)
    run(a, ToyLoop(seed=1), 40)
    st = a.status()
    assert st.step == 40 and len(st.epsilon) == len(st.depth) == len(st.last_action) == 2
    assert st.tables >= 2 and st.centroids >= 2 and st.max_depth >= max(st.depth)
    assert all(-1.0 <= r <= 1.0 for r in st.last_reward)
    assert len(st.gains) == 4 and st.skipped_foreign == 0
    assert all(0.02 <= e <= 0.32 for e in st.epsilon)
    msgspec.json.decode(msgspec.json.encode(st), type=type(st))  # a plain message


def test_given_initial_gains_centre_the_root_and_keep_every_other_stream() -> None:
    gains = (1.5, 3.0, 0.7, 2.2)
    drawn = Agent(preset("recommended"), seed=42)
    given = Agent(msgspec.structs.replace(preset("recommended"), initial_gains=gains), seed=42)
    assert given.root_gains.tolist() == list(gains) != drawn.root_gains.tolist()
    assert given.next_sample_seed() == drawn.next_sample_seed()  # the replay stream is the same


def test_start_from_is_the_same_as_giving_the_gains() -> None:
    gains = (1.5, 3.0, 0.7, 2.2)
    later = Agent(msgspec.structs.replace(preset("original"), initial_gains="autotune"), seed=9)
    later.start_from(gains)
    given = Agent(msgspec.structs.replace(preset("original"), initial_gains=gains), seed=9)
    loop_a, loop_b = ToyLoop(seed=4), ToyLoop(seed=4)
    obs_a, obs_b = loop_a.initial(), loop_b.initial()
    for _ in range(30):
        ga, gb = later.act(obs_a), given.act(obs_b)
        assert ga.tolist() == gb.tolist()
        obs_a, obs_b = loop_a.run(ga), loop_b.run(gb)
        later.learn(later.observe(obs_a))
        given.learn(given.observe(obs_b))
    with pytest.raises(LearnerError, match="after the first decision"):
        later.start_from(gains)


@pytest.mark.parametrize(("gains", "message"), [
    ((1.0, 2.0, 3.0), "initial_gains: needs 4 values"),
    ((1.0, 2.0, 3.0, 99.0), "initial_gains: values must be in \\[0, gain_max = 50\\]"),
])
def test_initial_gains_of_the_wrong_size_or_range_are_refused(
    gains: tuple[float, ...], message: str,
) -> None:
    with pytest.raises(ConfigError, match=message):
        Agent(msgspec.structs.replace(preset("original"), initial_gains=gains))
