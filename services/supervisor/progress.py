"""The supervisor's progress line: learning step and sim time, reward and table depth per agent,
restarts.

On a terminal the line is rewritten in place (carriage return, padded over the previous one)
about twice a second; otherwise (a log file, a pipe) a full line is printed every few seconds,
so a captured log stays readable. `close()` ends an open line, so whatever is printed next
(the summary, an error) starts on its own line. While the slowest agent's step stays the same
for STALL_S or longer, the line says for how long ("no progress for 6 s"), so a repeated line
never looks like a run that goes on. The sim time counts an autotune prefix too, and the line
then says where learning time starts, as `dqpid sim`'s progress and the summary do.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Mapping
from typing import TextIO

from dqpid.plants.autotune import sim_time_text
from dqpid.schemas.messages import AgentStatus

STALL_S = 2.0  # the step unchanged this long: the line says "no progress for N s"


def slowest_step(statuses: Mapping[str, AgentStatus]) -> int:
    return min((st.step for st in statuses.values()), default=0)


def progress_text(steps: int, step_s: float, statuses: Mapping[str, AgentStatus],
                  restarts: Mapping[str, int], stalled_s: float = 0.0,
                  prefix_s: float = 0.0) -> str:
    """One line: the slowest agent's step and sim time (`prefix_s`: the autotune prefix's
    simulated s before the first step; and for how long it has not moved, from STALL_S on),
    each agent's reward/depth, restarts."""
    done = slowest_step(statuses)
    stalled = f", no progress for {stalled_s:.0f} s" if stalled_s >= STALL_S else ""
    parts = [f"step {done}/{steps} ({sim_time_text(done, step_s, prefix_s)}){stalled}"]
    for aid, st in sorted(statuses.items()):
        r = f"{sum(st.reward) / len(st.reward):+.3f}" if st.reward else "  -   "
        parts.append(f"{aid} reward {r} depth {max(st.depth, default=0)}")
    again = {k: n for k, n in sorted(restarts.items()) if n}
    if again:
        parts.append("restarts " + " ".join(f"{k} {n}" for k, n in again.items()))
    return "  " + "  ".join(parts)


class ProgressLine:
    def __init__(self, steps: int, step_s: float, enabled: bool, stream: TextIO | None = None,
                 prefix_s: float = 0.0) -> None:
        self.steps, self.step_s, self.enabled = steps, step_s, enabled
        self.prefix_s = prefix_s  # simulated s of an autotune prefix before the first step
        self.stream = stream if stream is not None else sys.stdout
        self.tty = self.stream.isatty()
        self.every_s = 0.5 if self.tty else 5.0
        self._shown = time.monotonic()  # the first line after every_s, not at once
        self._open_width = 0  # characters of an unterminated (tty) line, 0: none
        self._step: int | None = None  # the slowest step seen last, and since when
        self._step_since = 0.0

    def update(self, statuses: Mapping[str, AgentStatus], restarts: Mapping[str, int],
               force: bool = False) -> None:
        if not self.enabled or not statuses:
            return
        now = time.monotonic()
        step = slowest_step(statuses)
        if step != self._step:
            self._step, self._step_since = step, now
        if not force and now - self._shown < self.every_s:
            return
        self._shown = now
        text = progress_text(self.steps, self.step_s, statuses, restarts,
                             stalled_s=now - self._step_since, prefix_s=self.prefix_s)
        if self.tty:
            self.stream.write("\r" + text.ljust(self._open_width))
            self._open_width = len(text)
        else:
            self.stream.write(text + "\n")
        self.stream.flush()

    def close(self) -> None:
        if self._open_width:
            self.stream.write("\n")
            self.stream.flush()
            self._open_width = 0
