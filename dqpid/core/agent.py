"""The Double Q-PID agent: gains for each learning step, learned online from the steps' errors.

Use it as a loop (one learning step = one gain vector held for the step's ticks):

    agent = Agent(preset("original"), n_dof=2, seed=1234)
    obs = StepObservation.initial(y0, ref0)
    for _ in range(steps):
        gains = agent.act(obs)             # flat per DOF [kp_0, ki_0, (kd_0), kp_1, ...]
        obs = run_step(gains)              # the runner's plant + PID, returns a StepObservation
        transition = agent.observe(obs)    # complete: rewards, excitation, hints (next tables)
        report = agent.learn(transition)   # online update + replay of the local buffer

Seeding: one `SeedSequence` spawns independent streams: root gains, replay seeds, and per
sub-learner an exploration stream (ε, random actions, A/B) and a Q-initialisation stream.
The root gain centre is drawn for all gains at once, so `joint` and `per_dof` start from the
same gains for the same seed.

Learning gate (`learn_gate`): a sub-learner whose DOF(s) start the step inside the settling
band takes its greedy action, does not tick ε, is not updated online and does not count
invariance; a transition is stored only if some sub-learner's DOF was excited (`stores`),
and replayed transitions are used only by sub-learners whose DOF(s) were excited. Replay
still runs every step (the stored excited transitions do carry information).

Replay: with `local_replay`, `learn()` appends the transition to the agent's buffer and then
draws one seed from `next_sample_seed()` for the minibatch (the newest transition included).
A replay service reproduces this exactly if, per step, it stores the transition returned by
`observe()` when `stores(transition)` is true, then samples with a seed from
`next_sample_seed()` (see `dqpid.core.replay`), and the batch is passed to
`learn(transition, batch)` of an agent built with `local_replay=False`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import msgspec
import numpy as np
from numpy.typing import NDArray

from dqpid.core import guard
from dqpid.core.learner import Decision, Move, ReplayItem, SubLearner
from dqpid.core.observation import Hint, StepObservation, Transition
from dqpid.core.oscillation import OscillationDetector
from dqpid.core.params import AgentParams, validate
from dqpid.core.pid import gains_per_dof
from dqpid.core.replay import ReplayBuffer
from dqpid.core.reward import SetPointTracker, settling_band, step_rewards
from dqpid.errors import ConfigError, LearnerError

Array = NDArray[np.float64]
SEED_MAX = 2**63  # replay seeds are drawn in [0, SEED_MAX)


class AgentStatus(msgspec.Struct, frozen=True):
    """A snapshot of the agent for logs and dashboards (tuples are per sub-learner)."""

    step: int  # learning steps completed
    epsilon: tuple[float, ...]  # ε the current table would use now
    depth: tuple[int, ...]  # depth of the current table
    max_depth: int  # deepest table of any sub-learner
    tables: int  # tables, all sub-learners
    centroids: int  # state centroids, all tables
    last_reward: tuple[float, ...]  # reward of the last step learned from (nan before)
    refinements: int  # zoom + move + reuse events so far
    last_action: tuple[int, ...]  # action index of the last decision
    gains: tuple[float, ...]  # gains of the last decision (the root centre before any)
    skipped_foreign: int  # replayed transitions that could not be mapped
    # no-harm guard, per sub-learner (empty when off): reverts, promotions, restores; and the
    # incumbent gains, flat in the order of the gain vector
    reverts: tuple[int, ...] = ()
    promotions: tuple[int, ...] = ()
    restores: tuple[int, ...] = ()
    changes: tuple[int, ...] = ()
    incumbent: tuple[float, ...] = ()


class LearnReport(msgspec.Struct, frozen=True):
    """What one `learn()` did (tuples are per sub-learner)."""

    seq: int  # the learned step's number
    transition: Transition  # the transition learned from (as returned by observe())
    warmup: bool
    gated: tuple[bool, ...]
    invariance: tuple[bool, ...]  # invariance fired on this step
    refinement: tuple[str, ...]  # "" | zoom | move | reuse | stay
    table: tuple[int, ...]  # table of the next decision
    depth: tuple[int, ...]  # its depth
    td_error: tuple[float, ...]  # online TD error (0 when gated)
    stored: bool  # appended to the local replay buffer
    replayed: int  # replayed updates applied, all sub-learners
    skipped: int  # replayed items that could not be mapped


@dataclass
class Pending:
    """The decision in force for the running step, until it is learned from."""

    seq: int
    y: Array
    ref: Array
    gains: Array
    decisions: list[Decision]
    moves: list[Move] | None = None  # set by observe()
    transition: Transition | None = None  # set by observe()


class Agent:
    """Double Q-PID over `n_dof` incremental PIDs (see the module docstring for the loop)."""

    def __init__(
        self,
        params: AgentParams,
        n_dof: int = 2,
        seed: int | np.random.SeedSequence = 1234,
        learner_id: str = "agent0",
        local_replay: bool = True,
    ):
        problems = validate(params, n_dof)
        if problems:
            raise ConfigError("invalid agent parameters: " + "; ".join(problems))
        self.params, self.n_dof, self.learner_id = params, n_dof, learner_id
        self.local_replay = local_replay
        self.gains_per_dof = gains_per_dof(params.gain_form)
        ss = seed if isinstance(seed, np.random.SeedSequence) else np.random.SeedSequence(seed)
        root_ss, replay_ss, self._learners_ss = ss.spawn(3)
        n_gains = n_dof * self.gains_per_dof
        if isinstance(params.initial_gains, tuple):
            self.root_gains = np.asarray(params.initial_gains, dtype=np.float64)
        else:  # "autotune" starts here too, until start_from() gives the relay's gains
            self.root_gains = _draw_root(params, root_ss, n_gains)
        self.replay_rng = np.random.default_rng(replay_ss)
        self.subs = self._make_sub_learners(_fresh(self._learners_ss))
        self.buffer: ReplayBuffer[Transition] = ReplayBuffer(params.replay_capacity)
        self.tracker = SetPointTracker(n_dof)
        self.osc = OscillationDetector(
            n_dof, params.osc_window, params.osc_crossings, params.osc_amp
        )
        self.step = 0
        self.gains = self.root_gains.copy()
        self.pending: Pending | None = None

    def _make_sub_learners(self, ss: np.random.SeedSequence) -> list[SubLearner]:
        g = self.gains_per_dof
        if self.params.factoring == "joint":
            layout = [(tuple(range(self.n_dof)), slice(0, self.n_dof * g))]
        else:
            layout = [((d,), slice(d * g, (d + 1) * g)) for d in range(self.n_dof)]
        subs = []
        for (dofs, gs), child in zip(layout, ss.spawn(len(layout)), strict=True):
            explore_ss, q_ss = child.spawn(2)
            subs.append(
                SubLearner(
                    self.params,
                    dofs,
                    gs,
                    self.root_gains[gs],
                    np.random.default_rng(explore_ss),
                    np.random.default_rng(q_ss),
                )
            )
        return subs

    def start_from(self, gains: Sequence[float] | Array) -> None:
        """Centre the root grids on `gains` (e.g. a relay autotune's) before the first decision.

        The sub-learners are rebuilt from the same seeds, so the run is what it would have been
        with these gains given as `initial_gains`.
        """
        arr = np.asarray(gains, dtype=np.float64)
        if self.step != 0 or self.pending is not None:
            raise LearnerError(f"start_from() after the first decision (step {self.step})")
        if arr.shape != self.root_gains.shape or not np.all(np.isfinite(arr)):
            raise LearnerError(f"start_from() needs {self.root_gains.size} finite gains, "
                               f"got {arr.tolist()}")
        self.root_gains = np.clip(arr, 0.0, self.params.gain_max)
        if self.params.gain_param == "ti" and np.any(self.root_gains[1::2] <= 0):
            raise LearnerError(f"start_from(): every Ti must be > 0, got {arr.tolist()}")
        self.gains = self.root_gains.copy()
        self.subs = self._make_sub_learners(_fresh(self._learners_ss))

    # --- state --------------------------------------------------------------------------------
    def state_of(self, y: Sequence[float] | Array, ref: Sequence[float] | Array) -> Array:
        """The learner's state x: the filtered measurement, or the error ref − y."""
        y_arr = np.asarray(y, dtype=np.float64)
        if self.params.state == "velocity":
            return y_arr.copy()
        return np.asarray(ref, dtype=np.float64) - y_arr

    def _band(self, ref: Sequence[float] | Array) -> Array:
        return settling_band(ref, self.params.band_rel, self.params.band_abs)

    # --- acting -------------------------------------------------------------------------------
    def act(self, obs: StepObservation) -> Array:
        """Gains for the coming step; remembers the decision until `learn()`."""
        if self.pending is not None:
            raise LearnerError(f"act() called again before learn() of step {self.pending.seq}")
        x = self.state_of(obs.y, obs.ref)
        # The coming step's first error is ref − y: the same value the runner reports as e_start.
        excited = np.abs(np.asarray(obs.ref) - np.asarray(obs.y)) > self._band(obs.ref)
        decisions = []
        for sub in self.subs:
            gated = self.params.learn_gate and not bool(np.any(excited[list(sub.dofs)]))
            g = sub.guard
            if g is None:
                decisions.append(sub.decide(sub.scaled(x), gated))
                continue
            if g.seg_ref is None:  # the run's first segment
                self._open_segment(sub, obs)
            if guard.forced(g, gated):
                decisions.append(sub.decide_incumbent(sub.scaled(x), gated))
                continue
            d = sub.decide(sub.scaled(x), gated)
            if self._trusted(sub, d):
                guard.explored(g, guard.Tried(d.table, d.state, d.action))
            else:  # beyond the trust region: the incumbent instead
                d = sub.decide_incumbent(sub.scaled(x), gated)
            decisions.append(d)
        gains = np.concatenate([s.gains_of(d) for s, d in zip(self.subs, decisions, strict=True)])
        y, ref = np.asarray(obs.y, float).copy(), np.asarray(obs.ref, float).copy()
        self.pending = Pending(self.step, y, ref, gains, decisions)
        self.gains = gains
        return gains.copy()

    def observe(self, obs_next: StepObservation) -> Transition:
        """The complete transition of the pending decision; finds where x' lives.

        Computes the rewards and excitation, then lets every sub-learner compare its memory and
        refine or navigate, so the hints name the next tables. Idempotent until `learn()`.
        """
        p = self._require_pending()
        if p.transition is not None:  # the tracker, memory and tree must move only once
            return p.transition
        excited = np.abs(np.asarray(obs_next.e_start)) > self._band(obs_next.ref_step)
        x_next = self.state_of(obs_next.y, obs_next.ref)
        warmup = p.seq < self.params.warmup_steps
        oscillating = self._oscillating(obs_next)
        p.moves = [
            sub.navigate(d, sub.scaled(x_next), warmup, self._damp_mask(sub, oscillating))
            for sub, d in zip(self.subs, p.decisions, strict=True)
        ]
        for sub in self.subs:
            if sub.guard is not None:
                self._guard_step(sub, obs_next, sub.scaled(x_next))
        p.transition = Transition(
            source=self.learner_id,
            seq=p.seq,
            y=_floats(p.y),
            ref=_floats(p.ref),
            gains=_floats(p.gains),
            reward=self._rewards(obs_next),
            y_next=_floats(obs_next.y),
            ref_next=_floats(obs_next.ref),
            excited=tuple(bool(e) for e in excited),
            hints=tuple(
                Hint(d.table, d.action, m.located.table, d.use_a)
                for d, m in zip(p.decisions, p.moves, strict=True)
            ),
        )
        return p.transition

    def _guard_step(self, sub: SubLearner, obs: StepObservation, z_next: Array) -> None:
        """No-harm guard: count the step just run; at a segment's end, act on the verdict."""
        g = sub.guard
        assert g is not None
        dofs = list(sub.dofs)
        guard.add_step(g, np.asarray(obs.e_ticks, dtype=np.float64)[:, dofs], self.params)
        if not guard.starts_segment(g, np.asarray(obs.ref)[dofs], self.params):
            return
        verdict = guard.close_segment(g, self.params)
        if verdict == "promote":
            guard.promoted(g, sub.promote(guard.most_tried(g), z_next))
        if verdict == "detune":
            guard.detuned(g, sub.detune(g.inc_table, self._detune_factor(sub), z_next))
        if verdict in ("revert", "restore", "promote", "detune"):
            sub.current, sub.hold = g.inc_table, 0
        self._open_segment(sub, obs)

    def _trusted(self, sub: SubLearner, d: Decision) -> bool:
        """Whether a learner's decision lies in the guard's trust region: every gain within a
        factor nh_trust of the incumbent's (0: no bound; a zero incumbent gain bounds only
        from below, since no factor moves it)."""
        f = self.params.nh_trust
        if f <= 0 or sub.guard is None:
            return True
        inc = sub.tree.tables[sub.guard.inc_table].centre
        gains = sub.gains_of(d)
        high = np.where(inc > 0, inc * f, np.inf)
        return bool(np.all((gains <= high * (1 + 1e-12)) & (gains >= inc / f * (1 - 1e-12))))

    def _detune_factor(self, sub: SubLearner) -> Array:
        """Per gain of `sub`, the back-off factor: nh_detune, nh_detune_ki for the ki's."""
        p = self.params
        per_dof = np.full(self.gains_per_dof, p.nh_detune)
        if p.nh_detune_ki > 0:
            per_dof[1] = p.nh_detune_ki  # gains per DOF: kp, ki[, kd]
        return np.tile(per_dof, len(sub.dofs))

    def _open_segment(self, sub: SubLearner, obs: StepObservation) -> None:
        assert sub.guard is not None
        dofs = list(sub.dofs)
        ref = np.asarray(obs.ref, dtype=np.float64)
        guard.open_segment(sub.guard, ref[dofs], (ref - np.asarray(obs.y))[dofs],
                           self._band(ref)[dofs])

    def _oscillating(self, obs_next: StepObservation) -> NDArray[np.bool_] | None:
        """Per DOF, whether the oscillation guard fires on this step (None: guard off)."""
        if not self.params.osc_guard:
            return None
        return self.osc.update(obs_next.e_ticks, obs_next.ref_step, self._band(obs_next.ref_step))

    def _damp_mask(self, sub: SubLearner, oscillating: NDArray[np.bool_] | None) -> Array | None:
        """Per gain of `sub`, whether its DOF oscillates (None: nothing to damp)."""
        if oscillating is None or not np.any(oscillating[list(sub.dofs)]):
            return None
        return np.repeat(oscillating[list(sub.dofs)], self.gains_per_dof)

    def _rewards(self, obs_next: StepObservation) -> tuple[float, ...]:
        prm = self.params
        return step_rewards(
            kind=prm.reward,
            factoring=prm.factoring,
            how=prm.reward_window,
            e_ticks=obs_next.e_ticks,
            e_start=obs_next.e_start,
            ref_step=obs_next.ref_step,
            delta_ref=self.tracker.update(obs_next.ref_step, obs_next.e_start),
            sigma=prm.sigma,
            sigma_dof=prm.sigma_dof,
            band_rel=prm.band_rel,
            band_abs=prm.band_abs,
        )

    # --- learning -----------------------------------------------------------------------------
    def learn(
        self, transition: Transition, batch: Sequence[Transition] | None = None
    ) -> LearnReport:
        """Online update of every sub-learner, then replay (own buffer, or the given batch)."""
        p = self._require_pending()
        if p.moves is None or p.transition is None:
            raise LearnerError(f"learn() of step {p.seq} before observe()")
        if transition.source != self.learner_id or transition.seq != p.seq:
            raise LearnerError(
                f"learn() expects this agent's step {p.seq} ({self.learner_id!r}), "
                f"got step {transition.seq} from {transition.source!r}"
            )
        if len(transition.reward) != len(self.subs):
            raise LearnerError(f"expected {len(self.subs)} rewards, got {len(transition.reward)}")
        td = [
            sub.learn_online(d, m, float(r))
            for sub, d, m, r in zip(self.subs, p.decisions, p.moves, transition.reward, strict=True)
        ]
        stored = self.local_replay and self.stores(transition)
        if stored:
            self.buffer.append(transition)
        if batch is None and self.local_replay:
            seed = self.next_sample_seed()
            batch = self.buffer.sample(self.params.minibatch, seed, self.params.cer)
        replayed, skipped = self._replay(batch or ())
        self.step += 1
        self.pending = None
        return LearnReport(
            seq=p.seq,
            transition=transition,
            warmup=p.seq < self.params.warmup_steps,
            gated=tuple(d.gated for d in p.decisions),
            invariance=tuple(m.invariance for m in p.moves),
            refinement=tuple(m.refinement for m in p.moves),
            table=tuple(s.current for s in self.subs),
            depth=tuple(s.depth() for s in self.subs),
            td_error=tuple(td),
            stored=stored,
            replayed=replayed,
            skipped=skipped,
        )

    def stores(self, transition: Transition) -> bool:
        """Whether a transition belongs in replay: some sub-learner can learn from it.

        Decided from the transition alone (its `excited` flags), so a replay service applies
        the same rule as the local buffer.
        """
        if not self.params.learn_gate:
            return True
        return any(any(transition.excited[d] for d in sub.dofs) for sub in self.subs)

    def next_sample_seed(self) -> int:
        """The seed of the next replay minibatch (from the agent's own replay stream)."""
        return int(self.replay_rng.integers(0, SEED_MAX))

    def _replay(self, batch: Sequence[Transition]) -> tuple[int, int]:
        """Replay `batch` into every sub-learner; (updates applied, items skipped as unmappable)."""
        fits = [self._fits(tr) for tr in batch]
        applied = skipped = 0
        for i, sub in enumerate(self.subs):
            sub.skipped_foreign += fits.count(False)
            skipped += fits.count(False)
            items = [
                it
                for tr, ok in zip(batch, fits, strict=True)
                if ok and (it := self._replay_item(tr, i)) is not None
            ]
            a, s = sub.replay(items)
            applied, skipped = applied + a, skipped + s
        return applied, skipped

    def _fits(self, tr: Transition) -> bool:
        """The transition has this agent's DOF, gain and sub-learner counts."""
        return (
            len(tr.y) == len(tr.ref) == len(tr.y_next) == len(tr.ref_next) == self.n_dof
            and len(tr.excited) == self.n_dof
            and len(tr.gains) == self.n_dof * self.gains_per_dof
            and len(tr.reward) == len(self.subs)
        )

    def _replay_item(self, tr: Transition, i: int) -> ReplayItem | None:
        """Sub-learner i's view of a fitting transition (None: gated out for it)."""
        sub = self.subs[i]
        if self.params.learn_gate and not any(tr.excited[d] for d in sub.dofs):
            return None
        own = tr.source == self.learner_id and len(tr.hints) == len(self.subs)
        hint = tr.hints[i] if own and tr.hints[i].next_table >= 0 else None
        if hint is not None:
            use_a = hint.use_a
        else:  # foreign: any fair bit independent of this learner will do; keep it deterministic
            use_a = tr.hints[min(i, len(tr.hints) - 1)].use_a if tr.hints else tr.seq % 2 == 0
        return ReplayItem(
            z=sub.scaled(self.state_of(tr.y, tr.ref)),
            z_next=sub.scaled(self.state_of(tr.y_next, tr.ref_next)),
            gains=np.asarray(tr.gains, dtype=np.float64)[sub.gain_slice],
            reward=float(tr.reward[i]),
            hint=hint,
            use_a=bool(use_a),
        )

    # --- inspection ---------------------------------------------------------------------------
    def status(self) -> AgentStatus:
        trees = [s.tree for s in self.subs]
        guards = [s.guard for s in self.subs if s.guard is not None]
        return AgentStatus(
            step=self.step,
            epsilon=tuple(s.epsilon() for s in self.subs),
            depth=tuple(s.depth() for s in self.subs),
            max_depth=max(t.max_depth() for t in trees),
            tables=sum(len(t.tables) for t in trees),
            centroids=sum(t.centroid_count() for t in trees),
            last_reward=tuple(s.last_reward for s in self.subs),
            refinements=sum(s.refinements for s in self.subs),
            last_action=tuple(s.last_action for s in self.subs),
            gains=_floats(self.gains),
            skipped_foreign=sum(s.skipped_foreign for s in self.subs),
            reverts=tuple(g.reverts for g in guards),
            promotions=tuple(g.promotions for g in guards),
            restores=tuple(g.restores for g in guards),
            changes=tuple(g.changes for g in guards),
            incumbent=_floats(np.concatenate(
                [s.tree.tables[s.guard.inc_table].centre for s in self.subs if s.guard]))
            if guards else (),
        )

    def _require_pending(self) -> Pending:
        if self.pending is None:
            raise LearnerError(f"no pending decision at step {self.step}: call act() first")
        return self.pending


def _draw_root(params: AgentParams, ss: np.random.SeedSequence, n_gains: int) -> Array:
    """Random root centre: U[k_min, k_max] per gain, raised to `initial_floor` (the authors'
    max(2U, 0.31)); under gain_param "ti" a Ti of 0 (which the PI cannot take) becomes k_step."""
    gains = np.random.default_rng(ss).uniform(params.k_min, params.k_max, size=n_gains)
    if params.initial_floor > 0:
        gains = np.maximum(gains, params.initial_floor)
    if params.gain_param == "ti":
        ti = gains[1::2]
        ti[ti <= 0] = min(params.k_step, params.gain_max)
    return gains


def _fresh(ss: np.random.SeedSequence) -> np.random.SeedSequence:
    """The same seed sequence with nothing spawned from it yet (spawning advances it)."""
    return np.random.SeedSequence(ss.entropy, spawn_key=ss.spawn_key, pool_size=ss.pool_size)


def _floats(a: Sequence[float] | Array) -> tuple[float, ...]:
    return tuple(float(v) for v in np.asarray(a, dtype=np.float64))
