"""Lockstep pacing: a plant that runs at most `pace` times real time, so a run can be watched.

Only the wall time at which a plant hands its ticks on changes: every tick is computed exactly
as unpaced (the loop never sees the clock), so a paced run's results equal `dqpid sim`'s. Tick
n of the run (autotune prefix included) goes out no earlier than n * control_dt_s / pace after
the start; the deadlines are absolute, so the time the learner takes between steps is absorbed
instead of adding up. While it waits the plant keeps beating and stops at once when asked.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

BEAT_S = 0.5  # longest wait between heartbeats (the hang watch allows several seconds)


class Pacer:
    def __init__(self, tick_s: float, pace: float, stop: threading.Event,
                 beat: Callable[[], None]) -> None:
        self.period_s = tick_s / pace
        self.stop, self.beat = stop, beat
        self.start_s = time.monotonic()

    def restart(self) -> None:
        self.start_s = time.monotonic()

    def wait_for(self, tick: int) -> bool:
        """Sleep until tick `tick` (from 0 at the start) is due; False if stopped first."""
        due = self.start_s + tick * self.period_s
        while (left := due - time.monotonic()) > 0:
            if self.stop.wait(min(left, BEAT_S)):
                return False
            self.beat()
        return not self.stop.is_set()
