"""Realtime pacing of the plant service: tick deadlines and which gains the next tick gets.

Pure bookkeeping on the monotonic clock and the commands the service accepted, tested without
a bus: a late plant skips ahead instead of bursting, and a command gap holds the safe gains.
"""

from __future__ import annotations

import time
from collections.abc import Sequence

import numpy as np


class RealtimeClock:
    """Tick deadlines on the monotonic clock; a late plant skips ahead instead of bursting."""

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self.next = time.monotonic()

    def restart(self) -> None:
        self.next = time.monotonic() + self.period_s

    def remaining(self) -> float:
        return self.next - time.monotonic()

    def due(self) -> bool:
        now = time.monotonic()
        if now < self.next:
            return False
        # More than one period late (a stalled machine): resume the cadence from now.
        self.next = max(self.next + self.period_s, now)
        return True


class RealtimeGains:
    """Which gains the next tick gets: the newest valid command, or the safe/held gains."""

    def __init__(self, timeout_steps: int, safe_gains: Sequence[float]) -> None:
        self.timeout_steps = timeout_steps
        self.safe = np.asarray(safe_gains, dtype=np.float64) if safe_gains else None
        self.last_step = -1  # step number of the newest accepted command
        self.last_at = 0  # plant step when it arrived (the start counts as one)
        self.in_gap = False
        self._new: np.ndarray | None = None

    def offer(self, gains: np.ndarray, step: int, at_step: int) -> bool:
        """Accept a valid command; True if it ends a marked gap."""
        self._new, self.last_step, self.last_at = gains, step, at_step
        ended, self.in_gap = self.in_gap, False
        return ended

    def take(self) -> np.ndarray | None:
        """Gains to set at this tick boundary (None: keep what the loop holds)."""
        gains, self._new = self._new, None
        return gains

    def check_gap(self, at_step: int) -> bool:
        """True once when a gap starts; queues the safe gains for the next tick."""
        if self.in_gap or at_step - self.last_at < self.timeout_steps:
            return False
        self.in_gap = True
        if self.safe is not None:
            self._new = self.safe
        return True
