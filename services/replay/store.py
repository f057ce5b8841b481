"""What the replay service holds: one FIFO per source, a global bound, deterministic draws.

Pure (no Zenoh, no files), so it is tested against `dqpid.core.replay.ReplayBuffer` directly.

Invariants:
- Each source (learner id) keeps its transitions in arrival order, at most `per_source_capacity`
  of them, the oldest evicted first: exactly a core `ReplayBuffer(per_source_capacity)` fed that
  source's inserts. Scope "own" therefore draws `sample_indices(count_own, n, seed, cer)` over
  it and returns what the agent's local buffer would (the determinism contract).
- Scope "all" draws `sample_indices(count_all, n, seed, cer=False)` over the merged sequence of
  every stored transition in arrival order; with `cer` the requesting learner's newest
  transition then replaces the last draw unless it was drawn already (the contract's rule, with
  "newest" read as the learner's own newest, which is what CER means for that learner).
- The global bound `capacity` evicts the oldest stored transition overall. Once it binds, a
  source may hold fewer than its local buffer would, and "own" draws stop matching it
  (`global_evictions` counts how often, so the service can say so).
- A source's `seq` strictly increases: a transition whose seq is not above the source's newest
  is refused as "duplicate" (a resent or replayed insert is never stored twice).
- A seq is a learning step's number, so one past `max_seq` (the run's steps) is refused as
  "beyond_steps", and one more than `max_ahead` past the source's newest as "seq_ahead": a
  forged far-ahead seq would otherwise make every real one after it a "duplicate". A real
  learner jumps only over the steps it missed (a restart, a realtime outage), far fewer.
- Every stored transition carries a caller-given key (the segment log's record ordinal), strictly
  increasing in arrival order; `oldest_key()` tells the log which files nothing refers to.
- What is stored is each transition's wire bytes (`encode_message`), not the decoded Struct: a
  reply is assembled from them without encoding anything (`sample_encoded`), and they take a
  fraction of the Struct's memory. `sample` decodes them again for callers that want Structs.
"""

from __future__ import annotations

import bisect
from collections import deque
from typing import Literal

import msgspec

from dqpid.core.replay import sample_indices
from dqpid.schemas.messages import Transition, decode_message, encode_message

Scope = Literal["own", "all"]
MAX_SOURCES = 256  # ReplayStats.per_source holds at most this many entries
# How far past a source's newest seq a transition may be: a learner that missed more steps
# than this (1000 learning steps) would have failed its run first (services.step_timeout_s).
MAX_SEQ_AHEAD = 1000


class ReplayStore:
    """Per-source FIFOs of wire transitions with a global bound; see the module docstring."""

    def __init__(self, per_source_capacity: int, capacity: int,
                 max_sources: int = MAX_SOURCES, max_seq: int | None = None,
                 max_ahead: int = MAX_SEQ_AHEAD) -> None:
        if per_source_capacity < 1 or capacity < 1:
            raise ValueError(f"capacities must be >= 1, got per source {per_source_capacity}, "
                             f"global {capacity}")
        self.per_source_capacity = per_source_capacity
        self.capacity = capacity
        self.max_sources = max_sources
        self.max_seq, self.max_ahead = max_seq, max_ahead
        self.global_evictions = 0
        self._order: list[int] = []  # keys of everything stored, ascending = arrival order
        self._items: dict[int, tuple[str, msgspec.Raw]] = {}  # key -> (source, wire bytes)
        self._sources: dict[str, deque[int]] = {}  # source -> its keys, oldest first
        self._newest_seq: dict[str, int] = {}  # survives eviction: duplicates stay refused
        self._last_key = -1

    def __len__(self) -> int:
        return len(self._order)

    def count(self, source: str) -> int:
        return len(self._sources.get(source, ()))

    def per_source(self) -> dict[str, int]:
        return {s: len(keys) for s, keys in self._sources.items()}

    def newest_seq(self, source: str) -> int:
        """The highest seq ever accepted from `source` (-1: none)."""
        return self._newest_seq.get(source, -1)

    def oldest_key(self) -> int | None:
        return self._order[0] if self._order else None

    def add(self, t: Transition, key: int, encoded: bytes | None = None) -> str | None:
        """Store `t` under `key`; None if stored, else the reason it was refused.

        `encoded`: `encode_message(t)` if the caller has it already (the segment log needs the
        same bytes), else it is made here.
        """
        if key <= self._last_key:
            raise ValueError(f"keys must increase: {key} after {self._last_key}")
        newest = self.newest_seq(t.source)
        if t.seq <= newest:
            return "duplicate"
        if self.max_seq is not None and t.seq > self.max_seq:
            return "beyond_steps"
        if newest >= 0 and t.seq > newest + self.max_ahead:
            return "seq_ahead"
        if t.source not in self._sources and len(self._sources) >= self.max_sources:
            return "too_many_sources"
        keys = self._sources.setdefault(t.source, deque())
        if len(keys) >= self.per_source_capacity:
            self._evict(keys.popleft())
        elif len(self._order) >= self.capacity:
            self._evict_oldest()
        self._last_key = key
        self._newest_seq[t.source] = t.seq
        keys.append(key)
        self._order.append(key)
        self._items[key] = (t.source, msgspec.Raw(encode_message(t) if encoded is None
                                                   else encoded))
        return None

    def _evict(self, key: int) -> None:
        # The key is the oldest of its source, not necessarily of all: find it in the order.
        i = bisect.bisect_left(self._order, key)
        del self._order[i]
        del self._items[key]

    def _evict_oldest(self) -> None:
        key = self._order.pop(0)
        source, _ = self._items.pop(key)
        # The oldest overall is the oldest of its source. An emptied source keeps its entry
        # (count 0), so a caller holding its deque keeps appending to the live one.
        self._sources[source].popleft()
        self.global_evictions += 1

    def sample(self, learner: str, n: int, seed: int, scope: Scope, cer: bool) -> list[Transition]:
        """One minibatch for `learner` (draw order); see the module docstring for the rules."""
        return [decode_message(raw, Transition)
                for raw in self.sample_encoded(learner, n, seed, scope, cer)]

    def sample_encoded(self, learner: str, n: int, seed: int, scope: Scope,
                       cer: bool) -> list[msgspec.Raw]:
        """The same minibatch as `sample`, as the transitions' stored wire bytes."""
        items = self._items
        if scope == "own":
            own = self._sources.get(learner, deque())
            return [items[own[i]][1] for i in sample_indices(len(own), n, seed, cer)]
        positions = sample_indices(len(self._order), n, seed, False)
        mine = self._sources.get(learner)
        if cer and positions and mine:
            newest = bisect.bisect_left(self._order, mine[-1])
            if newest not in positions:
                positions[-1] = newest
        return [items[self._order[i]][1] for i in positions]
