"""Save and load a whole `Agent` as one `.npz` file: arrays plus a msgspec-JSON header.

Layout: `header` (uint8, the JSON bytes of `Header`: format "dqpid-checkpoint", version 1,
params, tree structure, RNG bit-generator states, counters, replay buffer contents, pending
decision), one array group per table (`s{i}.t{j}.cent|qa|qb|actions`), the set-point tracker
arrays, and `checksum` (SHA-256 over the header and every array's name, dtype, shape and
bytes). Never pickled: it is written with `np.savez` and read with `allow_pickle=False`.

Invariants: a loaded agent continues bit-identically to the one that was saved (same gains and
Q values for the same observations); the file is replaced atomically (temp file + rename), so a
crash never leaves a half-written checkpoint under the final name; a corrupt, truncated or
foreign file raises `CheckpointError` saying what is wrong.
"""

from __future__ import annotations

import hashlib
import io
import os
import zipfile
from pathlib import Path
from typing import Any

import msgspec
import numpy as np
from numpy.typing import NDArray

from dqpid.core.agent import Agent, Pending
from dqpid.core.guard import GuardState
from dqpid.core.learner import Decision, Move, SubLearner
from dqpid.core.observation import Transition
from dqpid.core.params import AgentParams
from dqpid.core.tables import Located, Table
from dqpid.errors import CheckpointError

FORMAT = "dqpid-checkpoint"
VERSION = 1


class RngRecord(msgspec.Struct, frozen=True):
    bit_generator: str
    state: int
    inc: int
    has_uint32: int
    uinteger: int


class TableRecord(msgspec.Struct, frozen=True):
    depth: int
    parent: int
    rho: float
    step: float
    centre: tuple[float, ...]
    n: int
    children: tuple[tuple[int, int, int], ...]  # (state, action, child id)


class SubRecord(msgspec.Struct, frozen=True):
    tables: tuple[TableRecord, ...]
    current: int
    refinements: int
    skipped_foreign: int
    last_reward: float | None  # None stands for NaN (JSON has no NaN)
    last_action: int
    memory_previous: tuple[int, ...] | None
    memory_count: int
    eps_count: int
    eps_table_counts: tuple[tuple[int, int], ...]
    explore_rng: RngRecord
    q_rng: RngRecord
    hold: int = 0  # oscillation guard: decisions still holding the damped centre
    damps: int = 0  # oscillation guard: moves so far
    guard: GuardState | None = None  # no-harm guard (option no_harm)


class DecisionRecord(msgspec.Struct, frozen=True):
    table: int
    state: int
    action: int
    use_a: bool
    gated: bool
    epsilon: float


class MoveRecord(msgspec.Struct, frozen=True):
    table: int
    state: int
    invariance: bool
    refinement: str


class PendingRecord(msgspec.Struct, frozen=True):
    seq: int
    y: tuple[float, ...]
    ref: tuple[float, ...]
    gains: tuple[float, ...]
    decisions: tuple[DecisionRecord, ...]
    moves: tuple[MoveRecord, ...] | None  # set once observe() ran
    transition: Transition | None


class OscRecord(msgspec.Struct, frozen=True):
    """The oscillation detector (option `osc_guard`); NaN set points are stored as None."""

    step: int
    ref: tuple[float | None, ...]
    side: tuple[int, ...]
    times: tuple[tuple[int, ...], ...]


class Header(msgspec.Struct, frozen=True):
    format: str
    version: int
    params: AgentParams
    n_dof: int
    learner_id: str
    local_replay: bool
    step: int
    root_gains: tuple[float, ...]
    gains: tuple[float, ...]
    replay_rng: RngRecord
    subs: tuple[SubRecord, ...]
    pending: PendingRecord | None
    buffer: tuple[Transition, ...]  # oldest first
    osc: OscRecord | None = None  # absent in checkpoints written before the guard existed


# --- saving ------------------------------------------------------------------------------------
def save_checkpoint(agent: Agent, path: str | os.PathLike[str]) -> None:
    """Write `agent` to `path` atomically (the directory must exist)."""
    header, arrays = _header(agent), _arrays(agent)
    header_bytes = msgspec.json.encode(header)
    arrays["header"] = np.frombuffer(header_bytes, dtype=np.uint8)
    arrays["checksum"] = np.frombuffer(_checksum(arrays), dtype=np.uint8)
    target = Path(path)
    tmp = target.with_name(f".{target.name}.{os.getpid()}.tmp")
    try:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)  # type: ignore[arg-type]
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, target)
    finally:
        tmp.unlink(missing_ok=True)


def _rng(g: np.random.Generator) -> RngRecord:
    st = g.bit_generator.state
    if st["bit_generator"] != "PCG64":
        raise CheckpointError(f"only PCG64 generators can be saved, got {st['bit_generator']}")
    return RngRecord(
        "PCG64", st["state"]["state"], st["state"]["inc"], st["has_uint32"], st["uinteger"]
    )


def _sub_record(sub: SubLearner) -> SubRecord:
    tables = tuple(
        TableRecord(
            t.depth,
            t.parent,
            t.rho,
            t.step,
            _f(t.centre),
            t.n,
            tuple((s, a, c) for (s, a), c in t.children.items()),
        )
        for t in sub.tree.tables
    )
    prev = sub.memory.previous
    return SubRecord(
        tables=tables,
        current=sub.current,
        refinements=sub.refinements,
        skipped_foreign=sub.skipped_foreign,
        last_reward=None if np.isnan(sub.last_reward) else sub.last_reward,
        last_action=sub.last_action,
        memory_previous=prev,
        memory_count=sub.memory.count,
        eps_count=sub.explorer.count,
        eps_table_counts=tuple(sorted(sub.explorer.table_counts.items())),
        explore_rng=_rng(sub.rng),
        q_rng=_rng(sub.tree.rng),
        hold=sub.hold,
        damps=sub.damps,
        guard=None if sub.guard is None else msgspec.structs.replace(
            sub.guard, costs=list(sub.guard.costs), tried=list(sub.guard.tried)),
    )


def _header(agent: Agent) -> Header:
    p = agent.pending
    pending = None
    if p is not None:
        decisions = tuple(
            DecisionRecord(d.table, d.state, d.action, d.use_a, d.gated, d.epsilon)
            for d in p.decisions
        )
        moves = None
        if p.moves is not None:
            moves = tuple(
                MoveRecord(m.located.table, m.located.state, m.invariance, m.refinement)
                for m in p.moves
            )
        pending = PendingRecord(
            p.seq, _f(p.y), _f(p.ref), _f(p.gains), decisions, moves, p.transition
        )
    osc = agent.osc
    return Header(
        format=FORMAT,
        version=VERSION,
        params=agent.params,
        n_dof=agent.n_dof,
        learner_id=agent.learner_id,
        local_replay=agent.local_replay,
        step=agent.step,
        root_gains=_f(agent.root_gains),
        gains=_f(agent.gains),
        replay_rng=_rng(agent.replay_rng),
        subs=tuple(_sub_record(s) for s in agent.subs),
        pending=pending,
        buffer=tuple(agent.buffer),
        osc=OscRecord(
            step=osc.step,
            ref=tuple(None if np.isnan(r) else float(r) for r in osc.ref),
            side=tuple(int(v) for v in osc.side),
            times=tuple(tuple(t) for t in osc.times),
        ),
    )


def _arrays(agent: Agent) -> dict[str, NDArray[Any]]:
    out: dict[str, NDArray[Any]] = {
        "tracker_ref": agent.tracker.ref.copy(),
        "tracker_delta": agent.tracker.delta.copy(),
    }
    for i, sub in enumerate(agent.subs):
        for t in sub.tree.tables:
            k = f"s{i}.t{t.id}"
            out[k + ".cent"], out[k + ".actions"] = t.centroids.copy(), t.actions.copy()
            out[k + ".qa"], out[k + ".qb"] = t.qa.copy(), t.qb.copy()
    return out


def _checksum(arrays: dict[str, NDArray[Any]]) -> bytes:
    h = hashlib.sha256()
    for name in sorted(k for k in arrays if k != "checksum"):
        a = np.ascontiguousarray(arrays[name])
        h.update(f"{name}|{a.dtype.str}|{a.shape}|".encode())
        h.update(a.tobytes())
    return h.digest()


def _f(a: Any) -> tuple[float, ...]:
    return tuple(float(v) for v in np.asarray(a, dtype=np.float64))


# --- loading -----------------------------------------------------------------------------------
def load_checkpoint(path: str | os.PathLike[str]) -> Agent:
    """The agent saved at `path`; CheckpointError if the file is not a sound checkpoint."""
    arrays = _read_arrays(Path(path))
    for name in ("header", "checksum"):
        if name not in arrays:
            raise CheckpointError(f"{path}: not a {FORMAT} file (no {name!r} entry)")
    if arrays["checksum"].tobytes() != _checksum(arrays):
        raise CheckpointError(f"{path}: checksum mismatch (the file is corrupt or was edited)")
    try:
        header = msgspec.json.decode(arrays["header"].tobytes(), type=Header)
    except (msgspec.DecodeError, msgspec.ValidationError) as exc:
        raise CheckpointError(f"{path}: unreadable header: {exc}") from None
    if header.format != FORMAT or header.version != VERSION:
        raise CheckpointError(
            f"{path}: expected format {FORMAT!r} version {VERSION}, "
            f"got {header.format!r} version {header.version}"
        )
    try:
        return _rebuild(header, arrays)
    except (KeyError, ValueError, IndexError) as exc:
        raise CheckpointError(f"{path}: inconsistent checkpoint: {exc}") from None


def _read_arrays(path: Path) -> dict[str, NDArray[Any]]:
    try:
        data = path.read_bytes()
    except OSError as exc:
        raise CheckpointError(f"{path}: cannot read checkpoint: {exc}") from None
    try:
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            return {k: npz[k] for k in npz.files}
    except (zipfile.BadZipFile, ValueError, OSError, EOFError, KeyError) as exc:
        raise CheckpointError(f"{path}: not a readable .npz checkpoint ({exc})") from None


def _set_rng(g: np.random.Generator, r: RngRecord) -> None:
    g.bit_generator.state = {
        "bit_generator": r.bit_generator,
        "state": {"state": r.state, "inc": r.inc},
        "has_uint32": r.has_uint32,
        "uinteger": r.uinteger,
    }


def _rebuild(h: Header, arrays: dict[str, NDArray[Any]]) -> Agent:
    agent = Agent(
        h.params, n_dof=h.n_dof, seed=0, learner_id=h.learner_id, local_replay=h.local_replay
    )
    if len(h.subs) != len(agent.subs):
        raise ValueError(f"expected {len(agent.subs)} sub-learners, got {len(h.subs)}")
    agent.step = h.step
    agent.root_gains = np.array(h.root_gains)
    agent.gains = np.array(h.gains)
    _set_rng(agent.replay_rng, h.replay_rng)
    agent.tracker.ref = arrays["tracker_ref"].astype(np.float64)
    agent.tracker.delta = arrays["tracker_delta"].astype(np.float64)
    for i, (sub, rec) in enumerate(zip(agent.subs, h.subs, strict=True)):
        _restore_sub(sub, rec, arrays, i)
    for tr in h.buffer:
        agent.buffer.append(tr)
    if h.osc is not None:
        if not len(h.osc.ref) == len(h.osc.side) == len(h.osc.times) == h.n_dof:
            raise ValueError(f"oscillation detector: expected {h.n_dof} DOFs")
        agent.osc.step = h.osc.step
        agent.osc.ref = np.array([np.nan if r is None else r for r in h.osc.ref])
        agent.osc.side = np.array(h.osc.side, dtype=np.int64)
        agent.osc.times = [list(t) for t in h.osc.times]
    if h.pending is not None:
        agent.pending = _restore_pending(h.pending)
    return agent


def _restore_pending(p: PendingRecord) -> Pending:
    decisions = [
        Decision(d.table, d.state, d.action, d.use_a, d.gated, d.epsilon) for d in p.decisions
    ]
    moves = None
    if p.moves is not None:
        moves = [Move(Located(m.table, m.state), m.invariance, m.refinement) for m in p.moves]
    y, ref, gains = np.array(p.y), np.array(p.ref), np.array(p.gains)
    return Pending(p.seq, y, ref, gains, decisions, moves, p.transition)


def _restore_sub(sub: SubLearner, rec: SubRecord, arrays: dict[str, NDArray[Any]], i: int) -> None:
    sub.tree.tables = [
        _restore_table(j, tr, arrays, f"s{i}.t{j}") for j, tr in enumerate(rec.tables)
    ]
    sub.current, sub.refinements = rec.current, rec.refinements
    sub.skipped_foreign, sub.last_action = rec.skipped_foreign, rec.last_action
    sub.last_reward = float("nan") if rec.last_reward is None else rec.last_reward
    sub.memory.previous, sub.memory.count = rec.memory_previous, rec.memory_count
    sub.explorer.count = rec.eps_count
    sub.explorer.table_counts = dict(rec.eps_table_counts)
    _set_rng(sub.rng, rec.explore_rng)
    _set_rng(sub.tree.rng, rec.q_rng)
    sub.hold, sub.damps = rec.hold, rec.damps
    if (rec.guard is None) != (sub.guard is None):
        raise CheckpointError("checkpoint and params disagree on the no-harm guard (no_harm)")
    if rec.guard is not None:
        sub.guard = msgspec.structs.replace(rec.guard, costs=list(rec.guard.costs),
                                            tried=list(rec.guard.tried))


def _restore_table(j: int, rec: TableRecord, arrays: dict[str, NDArray[Any]], key: str) -> Table:
    cent, actions = arrays[key + ".cent"], arrays[key + ".actions"]
    qa, qb = arrays[key + ".qa"], arrays[key + ".qb"]
    if not (len(cent) == len(qa) == len(qb) == rec.n) or qa.shape[1:] != (len(actions),):
        raise ValueError(f"table {key}: arrays do not match its {rec.n} centroids")
    cap = max(4, rec.n)

    def buf(a: NDArray[Any]) -> NDArray[np.float64]:
        out = np.zeros((cap, a.shape[1]))
        out[: rec.n] = a
        return out

    return Table(
        id=j,
        depth=rec.depth,
        parent=rec.parent,
        rho=rec.rho,
        step=rec.step,
        centre=np.array(rec.centre),
        actions=actions.astype(np.float64),
        cent=buf(cent),
        qa_buf=buf(qa),
        qb_buf=buf(qb),
        lo=actions.min(axis=0),
        hi=actions.max(axis=0),
        n=rec.n,
        children={(s, a): c for s, a, c in rec.children},
    )
