"""The replay store: per-source FIFOs equal the core ReplayBuffer, scope "all", global bound."""

from __future__ import annotations

from pathlib import Path
from types import SimpleNamespace
from typing import Any

import msgspec.structs as ms
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dqpid.bus import RejectCounter
from dqpid.core.replay import ReplayBuffer
from dqpid.schemas.examples import example_transition
from dqpid.schemas.messages import Transition, encode_message
from dqpid.services.replay.segments import SegmentLog
from dqpid.services.replay.service import ReplayServer
from dqpid.services.replay.store import ReplayStore, Scope

SOURCES = ("a", "b", "c")


def fill(store: ReplayStore, arrivals: str) -> list[Transition]:
    """Insert one transition per letter (its source), seq counting per source; the inserts."""
    seqs: dict[str, int] = {}
    made = []
    for key, source in enumerate(arrivals):
        seqs[source] = seqs.get(source, -1) + 1
        t = example_transition(seq=seqs[source], source=source)
        assert store.add(t, key) is None
        made.append(t)
    return made


def names(batch: list[Transition]) -> list[str]:
    return [f"{t.source}{t.seq}" for t in batch]


@settings(max_examples=150, deadline=None)
@given(
    arrivals=st.lists(st.sampled_from(SOURCES), max_size=60).map("".join),
    capacity=st.integers(1, 12), n=st.integers(0, 14), seed=st.integers(0, 2**63 - 1),
    cer=st.booleans(),
)
def test_own_scope_equals_a_local_buffer_per_source(
    arrivals: str, capacity: int, n: int, seed: int, cer: bool
) -> None:
    store = ReplayStore(per_source_capacity=capacity, capacity=10_000)
    made = fill(store, arrivals)
    for source in SOURCES:
        local: ReplayBuffer[Transition] = ReplayBuffer(capacity)
        for t in made:
            if t.source == source:
                local.append(t)
        assert store.count(source) == len(local)
        assert store.sample(source, n, seed, "own", cer) == local.sample(n, seed, cer)


def test_per_source_fifo_evicts_each_sources_oldest() -> None:
    store = ReplayStore(per_source_capacity=2, capacity=100)
    fill(store, "abaab")  # a0 b0 a1 a2 b1: a0 is evicted by a2
    assert len(store) == 4
    assert store.per_source() == {"a": 2, "b": 2}
    assert store.oldest_key() == 1  # b0 (key 1) is now the oldest overall
    # n = count - 1 draws every position but one, in the rng's order.
    assert names(store.sample("a", 1, 5, "own", False)) == \
        [["a1", "a2"][int(np.random.default_rng(5).choice(2, size=1, replace=False)[0])]]


def test_scope_all_draws_over_the_merged_arrival_order() -> None:
    store = ReplayStore(per_source_capacity=2, capacity=100)
    fill(store, "abaab")
    merged = ["b0", "a1", "a2", "b1"]  # arrival order after a0's eviction
    idx = np.random.default_rng(11).choice(4, size=3, replace=False)
    assert names(store.sample("a", 3, 11, "all", False)) == [merged[i] for i in idx]
    assert store.sample("a", 4, 11, "all", False) == []  # replay starts above n


def test_scope_all_with_cer_includes_the_learners_newest() -> None:
    store = ReplayStore(per_source_capacity=50, capacity=100)
    fill(store, "ab" * 20 + "b")  # b's newest is the last arrival, a's newest (a19) is not
    for seed in range(30):
        batch = names(store.sample("a", 5, seed, "all", True))
        plain = names(store.sample("a", 5, seed, "all", False))
        assert "a19" in batch and len(set(batch)) == 5
        if "a19" in plain:
            assert batch == plain
        else:
            assert batch[:-1] == plain[:-1] and batch[-1] == "a19"


def test_a_learner_without_transitions_gets_nothing_of_its_own() -> None:
    store = ReplayStore(per_source_capacity=5, capacity=100)
    fill(store, "aaaa")
    assert store.sample("z", 2, 1, "own", True) == []
    assert len(store.sample("z", 2, 1, "all", True)) == 2  # cer has nothing of z's to add


def test_the_global_bound_evicts_the_oldest_overall() -> None:
    store = ReplayStore(per_source_capacity=10, capacity=3)
    fill(store, "abab")  # a0 b0 a1 b1: a0 goes
    assert store.per_source() == {"a": 1, "b": 2} and store.global_evictions == 1
    store.add(example_transition(seq=2, source="a"), 4)  # b0 goes
    assert names(store.sample("a", 2, 3, "all", False)) != []
    assert store.per_source() == {"a": 2, "b": 1} and store.oldest_key() == 2


def test_a_source_emptied_by_the_global_bound_keeps_filling() -> None:
    store = ReplayStore(per_source_capacity=10, capacity=1)
    fill(store, "aaa")
    assert store.per_source() == {"a": 1} and len(store) == 1
    assert names(store.sample("a", 0, 0, "own", False)) == []
    store.add(example_transition(seq=0, source="b"), 3)
    assert store.per_source() == {"a": 0, "b": 1}
    assert store.add(example_transition(seq=3, source="a"), 4) is None
    assert store.per_source() == {"a": 1, "b": 0}


def test_duplicates_and_too_many_sources_are_refused() -> None:
    store = ReplayStore(per_source_capacity=1, capacity=10, max_sources=2)
    fill(store, "ab")
    assert store.add(example_transition(seq=0, source="a"), 5) == "duplicate"
    store.add(example_transition(seq=1, source="a"), 6)  # evicts a0 ...
    assert store.add(example_transition(seq=0, source="a"), 7) == "duplicate"  # ... still refused
    assert store.add(example_transition(seq=0, source="c"), 8) == "too_many_sources"
    assert store.newest_seq("a") == 1 and store.newest_seq("c") == -1


def test_keys_must_increase() -> None:
    store = ReplayStore(per_source_capacity=3, capacity=10)
    store.add(example_transition(seq=0), 4)
    with pytest.raises(ValueError, match="keys must increase: 4 after 4"):
        store.add(example_transition(seq=1), 4)
    with pytest.raises(ValueError, match="capacities must be >= 1"):
        ReplayStore(per_source_capacity=0, capacity=10)


@settings(max_examples=60, deadline=None)
@given(arrivals=st.lists(st.sampled_from(SOURCES), max_size=40).map("".join),
       n=st.integers(0, 10), seed=st.integers(0, 2**63 - 1), scope=st.sampled_from(["own", "all"]),
       cer=st.booleans())
def test_encoded_draws_are_the_wire_bytes_of_the_same_draws(
    arrivals: str, n: int, seed: int, scope: Scope, cer: bool
) -> None:
    store = ReplayStore(per_source_capacity=8, capacity=20)
    fill(store, arrivals)
    encoded = store.sample_encoded("a", n, seed, scope, cer)
    assert [bytes(raw) for raw in encoded] == \
        [encode_message(t) for t in store.sample("a", n, seed, scope, cer)]


def test_given_bytes_are_what_is_stored_and_sent() -> None:
    store = ReplayStore(per_source_capacity=4, capacity=10)
    t = example_transition(seq=0, source="a")
    marked = encode_message(ms.replace(t, reward=(0.5,)))  # differs from encode_message(t)
    assert store.add(t, 0, marked) is None
    for seq in (1, 2):
        assert store.add(example_transition(seq=seq, source="a"), seq) is None
    drawn = [bytes(raw) for seed in range(20) for raw in store.sample_encoded("a", 2, seed,
                                                                           "own", False)]
    assert marked in drawn
    assert encode_message(t) not in drawn


def test_a_seq_beyond_the_runs_steps_or_far_past_the_newest_is_refused() -> None:
    store = ReplayStore(10, 100, max_seq=400, max_ahead=50)
    assert store.add(example_transition(seq=0, source="a"), 0) is None
    assert store.add(example_transition(seq=10**12, source="a"), 1) == "beyond_steps"
    assert store.add(example_transition(seq=51, source="a"), 2) == "seq_ahead"
    assert store.add(example_transition(seq=50, source="a"), 3) is None  # a real jump
    # The forgeries moved nothing: the next real step is still taken.
    assert store.newest_seq("a") == 50
    assert store.add(example_transition(seq=51, source="a"), 4) is None
    # A learner's first transition may start anywhere up to the run's steps (a resumed one).
    assert store.add(example_transition(seq=300, source="b"), 5) is None


def test_a_forged_seq_is_neither_stored_nor_persisted(tmp_path: Path) -> None:
    segments = SegmentLog(tmp_path, "r1")
    segments.recover()  # nothing yet; the log appends only after it
    ctx: Any = SimpleNamespace(rejects=RejectCounter())
    stats: Any = None  # insert publishes nothing
    server = ReplayServer(ctx, ReplayStore(10, 100, max_seq=400), segments, stats)
    server.insert("agent0", (example_transition(seq=0, source="agent0"),
                             example_transition(seq=10**12, source="agent0"),
                             example_transition(seq=1, source="agent0")))
    segments.close()
    assert ctx.rejects.snapshot() == {"beyond_steps": 1}
    assert [t.seq for _, t in SegmentLog(tmp_path, "r1").recover().records] == [0, 1]
