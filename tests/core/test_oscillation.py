"""Oscillation guard (`osc_guard`): detection of a sustained oscillation, and the damping move."""

from __future__ import annotations

from pathlib import Path

import msgspec
import numpy as np
import pytest
from msgspec.json import encode

from dqpid.core.agent import Agent
from dqpid.core.checkpoint import load_checkpoint, save_checkpoint
from dqpid.core.observation import StepObservation
from dqpid.core.oscillation import OscillationDetector
from dqpid.core.params import ORIGINAL, RECOMMENDED, AgentParams, validate

BAND = np.array([0.02, 0.02])
REF = np.array([0.07, 0.22])


def sine_steps(n: int, amp: float, period_s: float, dof: int = 0) -> list[np.ndarray]:
    """n steps of 10 ticks (0.1 s) whose error on `dof` is a sine, the other DOF settled."""
    t = np.arange(n * 10) * 0.1
    e = np.zeros((n * 10, 2))
    e[:, dof] = amp * np.sin(2 * np.pi * t / period_s)
    return [e[10 * k : 10 * (k + 1)] for k in range(n)]


def test_detector_fires_on_a_limit_cycle_and_only_on_its_dof() -> None:
    det = OscillationDetector(2, window=12, crossings=3, amp=2.0)
    fired = [det.update(e, REF, BAND) for e in sine_steps(12, 0.4, 5.0)]
    hits = [k for k, f in enumerate(fired) if f[0]]
    # crossings every 2.5 s (after the first side is seen): the third one comes at t = 7.5 s
    assert hits and hits[0] == 7
    assert not any(f[1] for f in fired)


def test_detector_ignores_noise_decaying_transients_and_set_point_jumps() -> None:
    det = OscillationDetector(2, window=12, crossings=3, amp=2.0)
    rng = np.random.default_rng(3)
    for _ in range(30):  # noise well inside 2 bands around zero
        assert not det.update(0.008 * rng.standard_normal((10, 2)), REF, BAND).any()
    # one overshoot after a set-point change: at most two crossings, no oscillation
    t = np.arange(100) * 0.1
    e = 0.5 * np.exp(-t / 1.0) * np.cos(2 * np.pi * t / 4.0)
    for k in range(10):
        e_k = np.stack([e[10 * k : 10 * k + 10], np.zeros(10)], axis=1)
        assert not det.update(e_k, np.array([0.5, 0.22]), BAND).any()
    # the same sine, but the set point changes every 3 steps: each segment starts afresh
    for k, e_k in enumerate(sine_steps(24, 0.4, 5.0)):
        ref = np.array([0.1 * (1 + (k // 3) % 2), 0.22])
        assert not det.update(e_k, ref, BAND).any()


def test_detector_forgets_old_crossings_and_rearms_after_firing() -> None:
    det = OscillationDetector(1, window=4, crossings=3, amp=1.0)
    band, ref = np.array([0.1]), np.array([0.0])
    pos, neg = np.full((10, 1), 0.5), np.full((10, 1), -0.5)
    assert not det.update(pos, ref, band)[0]  # first side seen: no crossing yet
    assert not det.update(neg, ref, band)[0]  # crossing 1 (step 1)
    assert not det.update(pos, ref, band)[0]  # crossing 2 (step 2)
    assert det.update(neg, ref, band)[0]  # crossing 3: fires and forgets
    assert not det.update(pos, ref, band)[0]
    assert not det.update(neg, ref, band)[0]
    for _ in range(3):  # settled: the two recent crossings age out of the 4-step window
        assert not det.update(np.zeros((10, 1)), ref, band)[0]
    assert not det.update(pos, ref, band)[0]  # one new crossing only


def feed(agent: Agent, errors: list[np.ndarray]) -> list[str]:
    """Drive the agent with given tick errors (y = ref − e); the refinement kinds of DOF 0."""
    obs = StepObservation.initial(REF.copy(), REF.copy())
    kinds = []
    for e in errors:
        agent.act(obs)
        obs = StepObservation(y=REF - e[-1], ref=REF, ref_step=REF, e_start=REF - obs.y, e_ticks=e)
        kinds.append(agent.learn(agent.observe(obs)).refinement[0])
    return kinds


# recommended without the guard, and with the guard's plain form (ki down only, no hold)
UNGUARDED = msgspec.structs.replace(RECOMMENDED, osc_guard=False, osc_kp_up=False, osc_hold=0)


def guarded(**kw: object) -> AgentParams:
    return msgspec.structs.replace(UNGUARDED, osc_guard=True, **kw)


def test_guard_moves_the_grid_to_the_lowest_ki_and_keeps_kp() -> None:
    agent = Agent(guarded(), seed=4)
    sub = agent.subs[0]
    root = sub.tree.tables[0]
    kinds = feed(agent, sine_steps(40, 0.4, 5.0))
    assert "damp" in kinds
    first = sub.tree.tables[root.children[next(iter(root.children))]]
    assert first.centre[1] == pytest.approx(root.lo[1])  # ki: the root grid's lowest value
    assert first.depth == root.depth and first.step == root.step  # a move, not a zoom
    damped = [sub.tree.tables[i] for i in range(1, len(sub.tree.tables))]
    assert min(t.centre[1] for t in damped) < root.centre[1]
    assert sub.damps >= 1
    assert agent.subs[1].damps == 0  # the settled DOF is left alone


def test_guard_with_kp_up_raises_kp_and_hold_keeps_the_centre() -> None:
    agent = Agent(guarded(osc_kp_up=True, osc_hold=3), seed=4)
    sub = agent.subs[0]
    obs = StepObservation.initial(REF.copy(), REF.copy())
    held = 0
    for e in sine_steps(30, 0.4, 5.0):
        holding = sub.hold > 0
        g = agent.act(obs)
        assert agent.pending is not None
        t = sub.tree.tables[agent.pending.decisions[0].table]
        if holding:  # the decision after a guard move is the damped table's centre
            np.testing.assert_array_equal(g[:2], t.centre)
            held += 1
        obs = StepObservation(y=REF - e[-1], ref=REF, ref_step=REF, e_start=REF - obs.y, e_ticks=e)
        rep = agent.learn(agent.observe(obs))
        if rep.refinement[0] == "damp":
            parent, child = t, sub.tree.tables[rep.table[0]]
            assert child.centre[0] == pytest.approx(parent.hi[0])  # kp: the highest value
            assert child.centre[1] == pytest.approx(parent.lo[1])  # ki: the lowest value
            assert sub.hold == 3
    assert sub.damps >= 1 and held >= 3


def test_guard_off_is_the_default_and_changes_nothing() -> None:
    assert ORIGINAL.osc_guard is False and AgentParams().osc_guard is False
    errors = sine_steps(60, 0.4, 5.0)
    a, b = Agent(UNGUARDED, seed=9), Agent(guarded(osc_window=1, osc_crossings=1000), seed=9)
    assert feed(a, errors) == feed(b, errors)  # a guard that never fires is the same learner
    assert encode(a.status()) == encode(b.status())  # (NaN rewards of a gated DOF encode alike)
    assert "damp" not in feed(Agent(UNGUARDED, seed=9), errors)
    assert "damp" in feed(Agent(guarded(), seed=9), errors)


def test_guard_state_survives_a_checkpoint(tmp_path: Path) -> None:
    errors = sine_steps(50, 0.4, 5.0)
    a = Agent(guarded(osc_hold=2), seed=5)
    feed(a, errors[:17])
    save_checkpoint(a, tmp_path / "a.npz")
    b = load_checkpoint(tmp_path / "a.npz")
    assert b.osc.times == a.osc.times and b.osc.step == a.osc.step
    assert [s.hold for s in b.subs] == [s.hold for s in a.subs]
    assert feed(a, errors[17:]) == feed(b, errors[17:])
    assert encode(a.status()) == encode(b.status())


def test_guard_options_are_validated() -> None:
    bad = AgentParams(osc_window=0, osc_crossings=0, osc_amp=0.0, osc_hold=-1)
    fields = {p.split(":")[0] for p in validate(bad, 2)}
    assert {"osc_window", "osc_crossings", "osc_amp", "osc_hold"} <= fields


class OscLoop:
    """A 2-DOF loop that limit-cycles like the quadrotor's forward speed, in pure numpy.

    Plant per DOF: an integrator behind a first-order actuator lag (τ = 0.5 s), under the
    spec's loop (incremental PI clamped at ±0.8, filter 0.9/0.1, 10 ticks per step), fixed set
    point. PI gains with a large ki/kp (e.g. kp 1, ki 1) limit-cycle with |e| ≈ 0.5; ki/kp ≲ 0.2
    settles.
    """

    def __init__(self, seed: int) -> None:
        from dqpid.core.pid import IncrementalPid, MeasurementFilter

        self.rng = np.random.default_rng(seed)
        self.pid, self.filter = IncrementalPid(2, 0.1, 0.8, "pi"), MeasurementFilter(2, 0.1)
        self.a, self.v = np.zeros(2), np.zeros(2)

    def initial(self) -> StepObservation:
        return StepObservation.initial(self.filter.y.copy(), REF.copy())

    def run(self, gains: np.ndarray) -> StepObservation:
        self.pid.set_gains(gains)
        e_start, e_ticks = REF - self.filter.y, np.zeros((10, 2))
        for k in range(10):
            u = self.pid.update(REF - self.filter.y)
            for _ in range(10):  # 0.01 s Euler sub-steps
                self.a += 0.01 * (u - self.a) / 0.5
                self.v += 0.01 * self.a
            meas = self.v + 0.002 * self.rng.standard_normal(2)
            e_ticks[k] = REF - self.filter.update(meas)
        return StepObservation(self.filter.y.copy(), REF.copy(), REF.copy(), e_start, e_ticks)


def whole_run_error(params: AgentParams, seed: int, steps: int = 300) -> float:
    agent, loop = Agent(params, seed=seed), OscLoop(seed)
    obs, total = loop.initial(), 0.0
    for _ in range(steps):
        obs = loop.run(agent.act(obs))
        agent.learn(agent.observe(obs))
        total += float(np.abs(obs.e_ticks[:, 0]).mean())
    return total


def test_guard_escapes_limit_cycles_that_the_unguarded_learner_stays_in() -> None:
    # Measured when written (seeds 1..6, 300 steps): guarded 196.7 vs unguarded 284.1 (0.69),
    # better on 5 of 6 seeds; seed 3 (root kp 1.08, ki 0.76) 19.3 vs 38.1.
    seeds = range(1, 7)
    off = [whole_run_error(UNGUARDED, s) for s in seeds]
    on = [whole_run_error(guarded(osc_kp_up=True, osc_hold=5), s) for s in seeds]
    assert sum(on) < 0.8 * sum(off), f"guarded {sum(on):.1f} vs unguarded {sum(off):.1f}"
    assert sum(a < b for a, b in zip(on, off, strict=True)) >= 5
