"""Temporal memory and invariance detection.

The memory of a step is a key: (table, state, action) (`table_state_action`, the original) or
(table, action) (`table_action`). Invariance fires when the key equals the previous key for N
consecutive comparisons (N = `n_invariance`, i.e. N + 1 equal steps); the counter then restarts
at 0. Warm-up steps are recorded as "previous" but never counted, so the first counted
comparison is between the last warm-up step and the first ordinary one. Callers skip gated
steps entirely (they neither count nor become "previous").
"""

from __future__ import annotations

from dqpid.core.params import MemoryKey


class InvarianceMemory:
    """Counts consecutive equal memory keys of one learner."""

    def __init__(self, n_invariance: int, key: MemoryKey):
        if n_invariance < 1:
            raise ValueError(f"n_invariance must be >= 1, got {n_invariance}")
        self.n = n_invariance
        self.key_kind: MemoryKey = key
        self.previous: tuple[int, ...] | None = None
        self.count = 0

    def key(self, table: int, state: int, action: int) -> tuple[int, ...]:
        return (table, state, action) if self.key_kind == "table_state_action" else (table, action)

    def record(self, key: tuple[int, ...]) -> None:
        """A warm-up step: remember the key, count nothing."""
        self.previous = key
        self.count = 0

    def observe(self, key: tuple[int, ...]) -> bool:
        """An ordinary step: compare with the previous key; True when invariance fires."""
        self.count = self.count + 1 if key == self.previous else 0
        self.previous = key
        if self.count >= self.n:
            self.count = 0
            return True
        return False
