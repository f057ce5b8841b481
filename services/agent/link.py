"""When an agent's plant goes quiet and when it is heard again (a lost network link).

Pure bookkeeping on times the caller passes in (monotonic seconds), so it is tested without a
network: `heard(now)` for every valid StepResult, `check(now)` while waiting. A loss starts
once the plant has been silent for longer than `stale_s` after the run started, and ends at the
next StepResult; each start and end is reported exactly once, with the silence's length.
"""

from __future__ import annotations

import argparse
from dataclasses import dataclass

from dqpid.schemas.scenario import Scenario


@dataclass
class LinkWatch:
    stale_s: float  # silence longer than this is a lost link
    last_heard: float | None = None  # None until the run started (nothing to miss before)
    lost_at: float | None = None  # when the current loss was reported

    def started(self, now: float) -> None:
        """The run started: from now on the plant's StepResults are expected."""
        if self.last_heard is None:
            self.last_heard = now

    def check(self, now: float) -> float | None:
        """The silence so far (s) if a loss starts now, else None (reported once per loss)."""
        if self.last_heard is None or self.lost_at is not None:
            return None
        silence = now - self.last_heard
        if silence <= self.stale_s:
            return None
        self.lost_at = now
        return silence

    def heard(self, now: float) -> float | None:
        """A StepResult arrived: the whole silence (s) if it ends a reported loss, else None."""
        before, self.last_heard = self.last_heard, now
        if self.lost_at is None:
            return None
        self.lost_at = None
        return now - before if before is not None else None

    @property
    def lost(self) -> bool:
        return self.lost_at is not None


def stale_s(args: argparse.Namespace, scenario: Scenario) -> float:
    """How long the plant may be silent before the agent reports it lost."""
    if args.stale_s is not None:
        return float(args.stale_s)
    if scenario.mode == "realtime":
        return 3 * scenario.step_s / scenario.timing.time_scale
    return 2 * float(args.resend_s)
