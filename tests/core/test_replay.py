"""Replay buffer: FIFO eviction and the deterministic minibatch contract (incl. cer)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dqpid.core.replay import ReplayBuffer, sample_indices


def test_fifo_eviction_keeps_insertion_order() -> None:
    buf: ReplayBuffer[int] = ReplayBuffer(3)
    for i in range(5):
        buf.append(i)
    assert list(buf) == [2, 3, 4] and len(buf) == 3 and buf[0] == 2
    with pytest.raises(IndexError):
        buf[3]


def test_no_replay_until_more_than_n_are_stored() -> None:
    buf: ReplayBuffer[int] = ReplayBuffer(100)
    for i in range(32):
        buf.append(i)
    assert buf.sample(32, seed=1, cer=False) == []
    buf.append(32)
    batch = buf.sample(32, seed=1, cer=False)
    assert len(batch) == 32 and len(set(batch)) == 32


def test_contract_matches_default_rng_choice() -> None:
    idx = sample_indices(100, 10, seed=42, cer=False)
    expected = np.random.default_rng(42).choice(100, size=10, replace=False)
    assert idx == expected.tolist()


def test_sample_is_a_pure_function_of_contents_and_seed() -> None:
    a: ReplayBuffer[int] = ReplayBuffer(50)
    b: ReplayBuffer[int] = ReplayBuffer(80)
    for i in range(120):
        a.append(i)
    for i in range(70, 120):  # same 50 stored items, reached another way
        b.append(i)
    assert a.sample(8, 7, True) == b.sample(8, 7, True)
    assert a.sample(8, 7, False) != a.sample(8, 8, False)


def test_cer_puts_the_newest_in_exactly_once() -> None:
    found_drawn = False
    for seed in range(200):
        plain = sample_indices(40, 32, seed, cer=False)
        idx = sample_indices(40, 32, seed, cer=True)
        assert idx.count(39) == 1 and len(set(idx)) == 32
        if 39 in plain:
            found_drawn = True
            assert idx == plain  # already drawn: the batch is left as it is
        else:
            assert idx[:-1] == plain[:-1]  # the newest replaced the last draw
    assert found_drawn


@settings(max_examples=50, deadline=None)
@given(
    count=st.integers(0, 300),
    n=st.integers(0, 40),
    seed=st.integers(0, 2**63 - 1),
    cer=st.booleans(),
)
def test_batches_never_repeat_an_item(count: int, n: int, seed: int, cer: bool) -> None:
    idx = sample_indices(count, n, seed, cer)
    assert len(idx) == (n if count > n > 0 else 0)
    assert len(set(idx)) == len(idx) and all(0 <= i < count for i in idx)
