"""One sub-learner: a table tree over some gains, with its memory, exploration and streams.

Factoring `joint` has one sub-learner over all gains and the whole state; `per_dof` has one per
DOF over that DOF's gains and its own state component. A sub-learner knows nothing about
observations: it is given scaled states z = x / state_scale, its reward and its decision.

One online step is `navigate` then `learn_online`. Navigation: warm-up steps only grow the
root; otherwise the memory key is compared, and if invariance fires while x' is covered by the
table, the table is refined (zoom, move, reuse, or stay at l_max); every other step is variant
and x' is located by climbing/descending the tree. The update is one Double-Q step on the drawn
table, bootstrapping from the next table.
Replayed items re-find their state indices by nearest centroid; items without usable hints
(foreign) are mapped onto the deepest table whose grid brackets their gains.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from dqpid.core.exploration import Explorer
from dqpid.core.grid import nearest_action
from dqpid.core.guard import GuardState, Tried
from dqpid.core.memory import InvarianceMemory
from dqpid.core.observation import Hint
from dqpid.core.params import AgentParams
from dqpid.core.qlearning import greedy_action, update
from dqpid.core.tables import Located, TableTree

Array = NDArray[np.float64]


@dataclass(frozen=True)
class Decision:
    """What a sub-learner chose for the coming step (indices belong to `table`)."""

    table: int
    state: int
    action: int
    use_a: bool  # A/B draw
    gated: bool  # the step starts settled: greedy, and nothing will be learned from it
    epsilon: float


@dataclass(frozen=True)
class Move:
    """Where a decision led: the next table and state, and whether invariance fired."""

    located: Located
    invariance: bool
    refinement: str  # "" | zoom | move | reuse | stay | damp


@dataclass(frozen=True)
class ReplayItem:
    """One transition as this sub-learner sees it (hint None: map it as foreign)."""

    z: Array
    z_next: Array
    gains: Array
    reward: float
    hint: Hint | None
    use_a: bool


class SubLearner:
    """A tree of tables over `gain_slice` of the gains, fed the state components `dofs`."""

    def __init__(
        self,
        params: AgentParams,
        dofs: tuple[int, ...],
        gain_slice: slice,
        root_gains: Array,
        explore_rng: np.random.Generator,
        q_rng: np.random.Generator,
    ):
        self.params = params
        self.dofs = dofs
        self.gain_slice = gain_slice
        self.scale = np.asarray(params.state_scale, dtype=np.float64)[list(dofs)]
        self.tree = TableTree(params, state_dim=len(dofs), rng=q_rng)
        self.tree.add_root(root_gains)
        self.rng = explore_rng  # ε draws, random actions, A/B draws
        self.memory = InvarianceMemory(params.n_invariance, params.memory_key)
        self.explorer = Explorer(
            params.epsilon_reset, params.epsilon0, params.epsilon1, params.epsilon_tau
        )
        self.current = 0  # table the next decision is made in
        self.refinements = 0
        self.skipped_foreign = 0
        self.last_reward = float("nan")
        self.last_action = -1
        self.hold = 0  # decisions still to hold the centre after a guard move (osc_hold)
        self.damps = 0  # guard moves so far
        self.guard = GuardState() if params.no_harm else None  # the no-harm guard's incumbent

    def scaled(self, x: Array) -> Array:
        return np.asarray(x, dtype=np.float64)[list(self.dofs)] / self.scale

    # --- acting -------------------------------------------------------------------------------
    def decide(self, z: Array, gated: bool) -> Decision:
        """ε-greedy at the centroid of the current table nearest z (gated: greedy, no tick)."""
        self._first_centroid(z)
        t = self.tree.tables[self.current]
        s, _ = self.tree.nearest(t, z)
        greedy = greedy_action(t, s, self.params.rule)
        if self.hold > 0:  # after a guard move: keep the damped centre while the cycle decays
            self.hold -= 1
            greedy = nearest_action(t.actions, t.centre)
            if not gated:
                self.explorer.tick(t.id)
                use_a = bool(self.rng.random() < 0.5)
                self.last_action = greedy
                return Decision(t.id, s, greedy, use_a, False, self.explorer.epsilon(t.id))
        if gated:
            self.last_action = greedy
            return Decision(t.id, s, greedy, True, True, self.explorer.epsilon(t.id))
        eps = self.explorer.tick(t.id)
        a = Explorer.choose(self.rng, eps, greedy, t.n_actions)
        use_a = bool(self.rng.random() < 0.5)
        self.last_action = a
        return Decision(t.id, s, a, use_a, False, eps)

    def decide_incumbent(self, z: Array, gated: bool) -> Decision:
        """The no-harm guard's incumbent: the centre action of its table (no ε tick)."""
        assert self.guard is not None
        self._first_centroid(z)
        self.current = self.guard.inc_table
        t = self.tree.tables[self.current]
        s, _ = self.tree.nearest(t, z)
        a = nearest_action(t.actions, t.centre)
        use_a = True if gated else bool(self.rng.random() < 0.5)
        self.last_action = a
        return Decision(t.id, s, a, use_a, gated, self.explorer.epsilon(t.id))

    def promote(self, tried: Tried, z_next: Array) -> int:
        """A table centred on the gains of `tried` (its own table when they are its centre)."""
        t = self.tree.tables[tried.table]
        if np.array_equal(t.actions[tried.action], t.centre):
            return t.id
        return self.tree.move_onto(tried.table, tried.state, tried.action, z_next).child

    def detune(self, table: int, factor: Array, z: Array) -> int:
        """A new table like `table`, centred on its centre gains × `factor` (per gain)."""
        t = self.tree.tables[table]
        child = self.tree.new_table(t.depth, t.id, t.centre * factor, t.step)
        self.tree.add_centroid(child, z)
        return child.id

    def _first_centroid(self, z: Array) -> None:
        root = self.tree.tables[0]
        if root.n == 0:  # step 1: the root's first centroid is the first observed state
            self.tree.add_centroid(root, z)

    def gains_of(self, d: Decision) -> Array:
        row: Array = self.tree.tables[d.table].actions[d.action]
        return row.copy()

    # --- online learning ----------------------------------------------------------------------
    def navigate(self, d: Decision, z_next: Array, warmup: bool, damp: Array | None = None) -> Move:
        """Memory, then refinement or navigation: where the next decision will be made.

        `damp` (oscillation guard): per gain of this learner, the gains of DOFs that oscillate;
        outside warm-up the grid then moves onto the damping action (see `TableTree.damp`).
        """
        if damp is not None and np.any(damp) and not warmup:
            moved = self._damp(d, z_next, damp)
            if moved is not None:
                return moved
        if d.gated:  # nothing learned: the learner stays where it is
            return Move(Located(d.table, d.state), False, "")
        tree, t = self.tree, self.tree.tables[d.table]
        key = self.memory.key(d.table, d.state, d.action)
        fired, kind = False, ""
        if warmup:
            self.memory.record(key)
            nxt = self._grow_root(z_next)
        else:
            fired = self.memory.observe(key)
            if fired and tree.covers(t, z_next):
                ref = tree.refine(d.table, d.state, d.action, z_next)
                nxt, kind = ref.located, ref.kind
                if ref.kind != "stay":
                    self.refinements += 1
                    self.explorer.on_refine(ref.child, created=ref.kind in ("zoom", "move"))
            else:  # variant step (also: invariance with x' outside T)
                nxt = tree.locate(d.table, z_next)
        self.current = nxt.table
        return Move(nxt, fired, kind)

    def _damp(self, d: Decision, z_next: Array, damp: Array) -> Move | None:
        p = self.params
        per_dof = len(damp) // len(self.dofs)
        a = self.tree.damping_action(d.table, damp, p.osc_kp_up, per_dof)
        if a < 0:  # the gains are already as damped as this grid allows
            return None
        ref = self.tree.damp(d.table, d.state, a, z_next)
        self.damps += 1
        self.hold = p.osc_hold
        self.current = ref.located.table
        return Move(ref.located, False, ref.kind)

    def learn_online(self, d: Decision, move: Move, reward: float) -> float:
        """The online Double-Q update of a decision; returns the TD error (0 when gated)."""
        if d.gated:
            return 0.0
        self.last_reward = reward
        return self._update(d.table, d.state, d.action, reward, move.located, d.use_a)

    def _grow_root(self, z: Array) -> Located:
        root = self.tree.tables[0]
        s, dist = self.tree.nearest(root, z)
        if not (self.tree.single or dist <= root.rho):
            s = self.tree.add_centroid(root, z)
        return Located(0, s)

    def _update(
        self, table: int, state: int, action: int, reward: float, nxt: Located, use_a: bool
    ) -> float:
        p, tables = self.params, self.tree.tables
        return update(
            tables[table],
            state,
            action,
            reward,
            tables[nxt.table],
            nxt.state,
            alpha=p.alpha,
            gamma=p.gamma,
            rule=p.rule,
            use_a=use_a,
        )

    # --- replay -------------------------------------------------------------------------------
    def replay(self, items: list[ReplayItem]) -> tuple[int, int]:
        """Apply replayed updates in order; return (applied, skipped as unmappable)."""
        cells: list[tuple[int, int, int, int]] = []  # table, action, next table, item index
        for k, it in enumerate(items):
            cell = self._own_cell(it) if it.hint is not None else None
            cell = cell if cell is not None else self._foreign_cell(it)
            if cell is None:
                self.skipped_foreign += 1
                continue
            cells.append((*cell, k))
        states = self._nearest_states(
            [(c[0], items[c[3]].z) for c in cells] + [(c[2], items[c[3]].z_next) for c in cells]
        )
        n = len(cells)
        for j, (table, action, next_table, k) in enumerate(cells):
            it = items[k]
            nxt = Located(next_table, states[n + j])
            self._update(table, states[j], action, it.reward, nxt, it.use_a)
        return n, len(items) - n

    def _own_cell(self, it: ReplayItem) -> tuple[int, int, int] | None:
        """Cell named by the item's own hint, if the hint fits this tree and its gains."""
        h, tables = it.hint, self.tree.tables
        assert h is not None
        if not (0 <= h.table < len(tables) and 0 <= h.next_table < len(tables)):
            return None
        t = tables[h.table]
        if not 0 <= h.action < t.n_actions or not np.array_equal(t.actions[h.action], it.gains):
            return None
        return h.table, h.action, h.next_table

    def _foreign_cell(self, it: ReplayItem) -> tuple[int, int, int] | None:
        """Deepest table bracketing the gains, its nearest action; next state in the same table."""
        tid = self.tree.bracketing(it.gains)
        if tid < 0:
            return None
        return tid, nearest_action(self.tree.tables[tid].actions, it.gains), tid

    def _nearest_states(self, lookups: list[tuple[int, Array]]) -> list[int]:
        """Nearest-centroid index for each (table, z), remembered across replays."""
        tables = self.tree.tables
        return [self.tree.nearest_memo(tables[tid], z) for tid, z in lookups]

    # --- summary ------------------------------------------------------------------------------
    def epsilon(self) -> float:
        return self.explorer.epsilon(self.current)

    def depth(self) -> int:
        return self.tree.tables[self.current].depth
