"""The incremental discretization: tables of (state centroids × gain grid) arranged in a tree.

A `Table` holds its depth, parent, state centroids (in scaled units z = x / state_scale), state
radius ρ, gain centre, grid step, action grid and the two Q tables QA, QB (one row per centroid).
Its children are keyed by (state index, action index) of the refinement that made them, so an
identical refinement reuses the child instead of duplicating it.

Invariants:
- a state index always refers to the table it was computed in; tables and centroids are only
  ever appended (ids and indices stay valid for the life of the tree);
- covered ⇔ Euclidean distance to the nearest centroid ≤ ρ (everywhere);
- a zoom child has depth d + 1 ≤ l_max, a smaller step and a smaller radius; a *move* child
  (option `recentre`) has the parent's depth, step and radius and a shifted centre. Moves do not
  count towards l_max, so `depth` is the zoom level, not the height in the tree;
- `state_space="single"`: every table has exactly one centroid that covers every state.

Lookups are vectorised numpy over a table's centroids (no Python loop over centroids), through
a sorted-axis index for large tables (`dqpid.core.nearest`), and remembered per (table, state),
since tables only ever append centroids.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from dqpid.core.grid import build_grid, grid_bounds, nearest_action, radius_at, step_at
from dqpid.core.nearest import INDEX_MIN, SortedAxisIndex, scan
from dqpid.core.params import AgentParams

Array = NDArray[np.float64]
RefineKind = Literal["zoom", "move", "reuse", "stay", "damp"]
_MEMO_ENTRIES = 1 << 16  # remembered (table, state) -> nearest-centroid answers


@dataclass
class Table:
    """One node of the tree. Arrays beyond `n` rows are spare capacity."""

    id: int
    depth: int
    parent: int  # −1 for the root
    rho: float
    step: float
    centre: Array  # effective gain centre (G,)
    actions: Array  # (A, G)
    cent: Array  # (capacity, S) scaled centroids
    qa_buf: Array  # (capacity, A)
    qb_buf: Array  # (capacity, A)
    lo: Array  # per-gain minimum of the grid (G,)
    hi: Array  # per-gain maximum of the grid (G,)
    n: int = 0
    children: dict[tuple[int, int], int] = field(default_factory=dict)

    @property
    def n_actions(self) -> int:
        return int(self.actions.shape[0])

    @property
    def centroids(self) -> Array:
        return self.cent[: self.n]

    @property
    def qa(self) -> Array:
        return self.qa_buf[: self.n]

    @property
    def qb(self) -> Array:
        return self.qb_buf[: self.n]


@dataclass(frozen=True)
class Located:
    """Where a state lives: a table and a centroid index of that table."""

    table: int
    state: int


@dataclass(frozen=True)
class Refinement:
    """Outcome of `TableTree.refine`: the child entered (−1 for `stay`), kind, next location."""

    child: int
    kind: RefineKind
    located: Located


class TableTree:
    """All tables of one (sub-)learner, navigation between them and their refinement."""

    def __init__(self, params: AgentParams, state_dim: int, rng: np.random.Generator):
        self.params = params
        self.state_dim = state_dim
        self.single = params.state_space == "single"
        self.rng = rng  # Q initialisation stream of this learner
        self.tables: list[Table] = []
        # (table id, z bytes) -> (centroids scanned, nearest index, its squared distance), valid
        # for the list of tables it was filled from (a checkpoint restore assigns a new list).
        self._memo: dict[tuple[int, bytes], tuple[int, int, float]] = {}
        self._memo_tables: list[Table] = self.tables
        self._index: dict[int, SortedAxisIndex] = {}  # table id -> index of its large table

    # --- construction -------------------------------------------------------------------------
    def _grid(self, centre: Array, step: float, child: bool) -> tuple[Array, Array]:
        """build_grid with this tree's options: gains are laid out per DOF (kp, ki|Ti), so
        every second one is a Ti under gain_param "ti"; the root is never shrunk (as the
        authors' code)."""
        p = self.params
        ti = [p.gain_param == "ti" and j % 2 == 1 for j in range(len(centre))]
        return build_grid(centre, step, p.grid, p.gain_floor, p.gain_max,
                          shrink=child and p.grid_floor == "shrink", integral_time=ti)

    def new_table(self, depth: int, parent: int, centre: Array, step: float) -> Table:
        p = self.params
        actions, c_eff = self._grid(centre, step, child=parent >= 0)
        rho = radius_at(depth, p.rho_root, p.rho_min, p.l_max)
        cap, a = 4, actions.shape[0]
        lo, hi = grid_bounds(actions)
        t = Table(
            id=len(self.tables),
            depth=depth,
            parent=parent,
            rho=rho,
            step=step,
            centre=c_eff,
            actions=actions,
            cent=np.zeros((cap, self.state_dim)),
            qa_buf=np.zeros((cap, a)),
            qb_buf=np.zeros((cap, a)),
            lo=lo,
            hi=hi,
        )
        self.tables.append(t)
        return t

    def add_root(self, centre: Array) -> Table:
        if self.tables:
            raise ValueError(f"the tree already has {len(self.tables)} tables")
        return self.new_table(1, -1, np.asarray(centre, dtype=np.float64), self.params.k_step)

    def q_rows(self, n_actions: int) -> tuple[Array, Array]:
        """Initial QA and QB rows for a new centroid, per `q_init`."""
        if self.params.q_init == "optimistic":
            v = np.full(n_actions, 1.0 / (1.0 - self.params.gamma))
            return v, v.copy()
        # uniform in (−1, −0.5]: 1 − U lies in (0, 1]
        u = self.rng.random(2 * n_actions)
        q = -1.0 + 0.5 * (1.0 - u)
        return q[:n_actions], q[n_actions:]

    def add_centroid(self, t: Table, z: Array) -> int:
        """Append z (scaled) as a new centroid of t with fresh Q rows; return its index."""
        if self.single and t.n > 0:
            raise ValueError("state_space 'single': a table holds exactly one centroid")
        if t.n == t.cent.shape[0]:
            self._grow(t)
        qa, qb = self.q_rows(t.n_actions)
        t.cent[t.n], t.qa_buf[t.n], t.qb_buf[t.n] = z, qa, qb
        t.n += 1
        return t.n - 1

    @staticmethod
    def _grow(t: Table) -> None:
        cap = 2 * t.cent.shape[0]
        for name in ("cent", "qa_buf", "qb_buf"):
            old = getattr(t, name)
            new = np.zeros((cap, old.shape[1]))
            new[: t.n] = old[: t.n]
            setattr(t, name, new)

    # --- lookups ------------------------------------------------------------------------------
    def nearest(self, t: Table, z: Array) -> tuple[int, float]:
        """(index, distance) of the centroid of t nearest to z; single tables answer (0, 0).

        Answers are remembered per (table, z): a step asks for the same states several times
        (act, locate, descend, replay), and a table's centroids are only ever appended, so a
        remembered answer is refreshed by scanning just the centroids added since. A strictly
        smaller distance wins, so ties still go to the lowest index exactly as a full scan.
        """
        if t.n == 0:
            raise ValueError(f"table {t.id} has no centroids yet")
        if self.single:
            return 0, 0.0
        if self._memo_tables is not self.tables:  # the tables were replaced (restore)
            self._memo.clear()
            self._index.clear()
            self._memo_tables = self.tables
        z = np.asarray(z, dtype=np.float64)
        key = (t.id, z.tobytes())
        seen, best, best_d2 = self._memo.get(key, (0, -1, np.inf))
        if seen < t.n:
            if t.n - seen >= INDEX_MIN:  # many rows to look at: the index answers for all
                best, best_d2 = self._indexed(t).nearest(t.cent, z)
            else:
                i, d2 = scan(t.cent[seen : t.n], z)
                if best < 0 or d2 < best_d2:  # best < 0: the first scan (even if d2 is nan)
                    best, best_d2 = seen + i, d2
            if len(self._memo) >= _MEMO_ENTRIES:
                del self._memo[next(iter(self._memo))]  # oldest first
            self._memo[key] = (t.n, best, best_d2)
        return best, math.sqrt(best_d2)

    def _indexed(self, t: Table) -> SortedAxisIndex:
        index = self._index.setdefault(t.id, SortedAxisIndex())
        index.update(t.cent, t.n)
        return index

    def nearest_memo(self, t: Table, z: Array) -> int:
        """Same answer as `nearest(t, z)[0]` (kept for replay's callers)."""
        return self.nearest(t, z)[0]

    def covers(self, t: Table, z: Array) -> bool:
        if t.n == 0:
            return False
        return self.single or self.nearest(t, z)[1] <= t.rho

    # --- navigation ---------------------------------------------------------------------------
    def locate(self, table: int, z: Array) -> Located:
        """Where z lives, starting from `table`.

        Climb to the nearest ancestor (or table itself) that covers z, the root adding z as a
        centroid when nothing covers it; then descend from there into covering children.
        """
        t = self.tables[table]
        while not self.covers(t, z) and t.parent >= 0:
            t = self.tables[t.parent]
        if not self.covers(t, z):
            self.add_centroid(t, z)
        return self.descend(t, z)

    def descend(self, t: Table, z: Array) -> Located:
        """From t (which covers z), go into the nearest covering child, repeatedly.

        Ties between equally near children go to the newest child (the latest refinement).
        """
        while True:
            best, best_d = -1, np.inf
            for cid in sorted(t.children.values()):
                c = self.tables[cid]
                _, d = self.nearest(c, z)
                if d <= c.rho and d <= best_d:
                    best, best_d = cid, d
            if best < 0:
                return Located(t.id, self.nearest(t, z)[0])
            t = self.tables[best]

    # --- refinement ---------------------------------------------------------------------------
    def refine(self, table: int, state: int, action: int, z_next: Array) -> Refinement:
        """Refine t at (state, action) after invariance; return where z_next lives and the kind.

        kind: `reuse` (the identical child exists), `move` (recentre on an edge action: same
        depth and step, new centre), `zoom` (depth + 1, finer step), or `stay` (at l_max with
        nothing to move: the step is learned within t).
        """
        t = self.tables[table]
        if (state, action) not in t.children and not self._is_move(t, t.actions[action]):
            if t.depth >= self.params.l_max:
                return Refinement(-1, "stay", Located(t.id, self.nearest(t, z_next)[0]))
            depth = t.depth + 1
            return self._branch(t, state, action, z_next, "zoom", depth,
                                step_at(depth, self.params.k_step))
        return self._branch(t, state, action, z_next, "move", t.depth, t.step)

    def damping_action(self, table: int, damp: Array, kp_up: bool, per_dof: int) -> int:
        """The action of `table` that damps the gains flagged in `damp` (−1: nothing to damp).

        `damp` flags, per gain, the gains of an oscillating DOF (gains are laid out per DOF as
        kp, ki[, kd] with `per_dof` gains each). Damped: ki at the table's lowest ki value (a Ti
        at its highest, gain_param "ti"), kp at
        its highest value when `kp_up` (else the centre), every other gain at the centre.
        """
        t = self.tables[table]
        target = t.centre.copy()
        for j in np.flatnonzero(damp):
            role = int(j) % per_dof
            if role == 1:  # the least integral action: lowest ki, or highest Ti
                target[j] = t.hi[j] if self.params.gain_param == "ti" else t.lo[j]
            elif role == 0 and kp_up:
                target[j] = t.hi[j]
        a = nearest_action(t.actions, target)
        return -1 if np.array_equal(t.actions[a], t.centre) else a

    def damp(self, table: int, state: int, action: int, z_next: Array) -> Refinement:
        """Move t's grid (same depth and step) onto the damping `action` (oscillation guard).

        The child is keyed like a refinement at (state, action), so it is reused when it exists.
        """
        t = self.tables[table]
        return self._branch(t, state, action, z_next, "damp", t.depth, t.step)

    def move_onto(self, table: int, state: int, action: int, z_next: Array) -> Refinement:
        """Move t's grid (same depth and step) onto `action` (the no-harm guard's promotion)."""
        t = self.tables[table]
        return self._branch(t, state, action, z_next, "move", t.depth, t.step)

    def _branch(self, t: Table, state: int, action: int, z_next: Array, kind: RefineKind,
                depth: int, step: float) -> Refinement:
        """t's child at (state, action): the existing one ("reuse") or a new one of `kind`
        centred on that action's gains, seeded with t's centroid at `state`; then where z_next
        lives below it."""
        key = (state, action)
        if key in t.children:
            child, kind = self.tables[t.children[key]], "reuse"
        else:
            child = self.new_table(depth, t.id, t.actions[action], step)
            self.add_centroid(child, t.centroids[state].copy())
            t.children[key] = child.id
        if not self.covers(child, z_next):
            self.add_centroid(child, z_next)
        return Refinement(child.id, kind, self.descend(child, z_next))

    def _is_move(self, t: Table, gains: Array) -> bool:
        """An edge action (≠ centre) moves the grid, unless the moved grid would be the same."""
        if not self.params.recentre or np.array_equal(gains, t.centre):
            return False
        moved, _ = self._grid(gains, t.step, child=True)
        return not (moved.shape == t.actions.shape and np.array_equal(moved, t.actions))

    # --- mapping foreign gains ----------------------------------------------------------------
    def bracketing(self, gains: Array) -> int:
        """Id of the deepest table whose grid box contains `gains` (ties: centre nearest), or −1."""
        best, key = -1, (0, np.inf)
        for t in self.tables:
            if np.all(gains >= t.lo) and np.all(gains <= t.hi):
                k = (-t.depth, float(np.sum((t.centre - gains) ** 2)))
                if k < key:
                    best, key = t.id, k
        return best

    # --- summary ------------------------------------------------------------------------------
    def centroid_count(self) -> int:
        return sum(t.n for t in self.tables)

    def max_depth(self) -> int:
        return max((t.depth for t in self.tables), default=0)
