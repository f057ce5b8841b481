"""Experience replay: a bounded FIFO of transitions and its deterministic minibatch draw.

Determinism contract (a separate replay service reproduces it): with the stored transitions in
insertion order (oldest first, after FIFO eviction) and `count` of them,
`sample_indices(count, n, seed, cer)` is

    []                                                 if count <= n   (replay starts above n)
    idx = np.random.default_rng(seed).choice(count, size=n, replace=False)
    if cer and (count - 1) not in idx: idx[-1] = count - 1

i.e. uniform without replacement over everything stored (the newest included), and with
`cer` the newest transition replaces the last draw unless it was drawn already, so it is never
in a batch twice. `sample` returns the transitions at those positions, in draw order. It is a
pure function of the stored sequence and `seed`.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Generic, TypeVar

import numpy as np

T = TypeVar("T")


def sample_indices(count: int, n: int, seed: int, cer: bool) -> list[int]:
    """Positions (oldest = 0) of one minibatch; see the module docstring."""
    if count <= n or n <= 0:
        return []
    idx = np.random.default_rng(seed).choice(count, size=n, replace=False)
    if cer and not np.any(idx == count - 1):
        idx[-1] = count - 1
    return [int(i) for i in idx]


class ReplayBuffer(Generic[T]):
    """Ring buffer of at most `capacity` items; the oldest is evicted first."""

    def __init__(self, capacity: int):
        if capacity < 1:
            raise ValueError(f"capacity must be >= 1, got {capacity}")
        self.capacity = capacity
        self._items: list[T] = []
        self._start = 0  # position of the oldest item once the ring is full

    def __len__(self) -> int:
        return len(self._items)

    def __getitem__(self, i: int) -> T:
        if not 0 <= i < len(self._items):
            raise IndexError(f"replay position {i} out of range [0, {len(self._items)})")
        return self._items[(self._start + i) % self.capacity]

    def __iter__(self) -> Iterator[T]:
        return (self[i] for i in range(len(self._items)))

    def append(self, item: T) -> None:
        if len(self._items) < self.capacity:
            self._items.append(item)
        else:
            self._items[self._start] = item
            self._start = (self._start + 1) % self.capacity

    def sample(self, n: int, seed: int, cer: bool) -> list[T]:
        """One minibatch per the determinism contract."""
        return [self[i] for i in sample_indices(len(self._items), n, seed, cer)]
