"""Which control ticks of a plant a recording holds, and which it misses, in numbers.

A run's ticks are numbered 0, 1, ... by the plant (PlantState.tick): the autotune prefix first
(if the run began with one), then `ticks_per_step` per learning step. How far the plant got is
attested by the recording itself: its StepResult k says k learning steps of ticks were run,
its agent's AgentStatus k that StepResult k arrived, a recorded tick that the plant reached it
(and so completed the learning steps before it, not the one it belongs to: a realtime plant
publishes each tick as it runs, so a stop in the middle of a step leaves that step's first
ticks recorded and the rest never run; those are `cut` ticks, not missing ones).
The supervisor, which heard the agents itself, may add how far they reported (`steps_done`),
so a logger that died before the end cannot make the end of the run look like its planned end.

Invariants:
- `missing` lists inclusive [first, last] tick ranges, ascending and disjoint, whose lengths add
  up to `expected - recorded`; `recorded` counts distinct tick numbers.
- `cut` counts the ticks past the last complete learning step up to the last tick recorded:
  run (those recorded are in `recorded`), but of a step that never ended, so no StepResult,
  no learning and no metrics came of them. Ticks the plant never ran are never `missing`.
- A tick recorded twice (a PlantState sent twice, or a forged copy) counts once, in
  `duplicates`; the trace keeps the first one recorded, so no step is dropped for it.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

from dqpid.schemas.messages import AgentStatus, PlantState, StepResult

Range = tuple[int, int]


def tick_ranges(ticks: Iterable[int]) -> list[Range]:
    """Contiguous runs of the given tick numbers as inclusive (first, last) ranges."""
    out: list[Range] = []
    for t in sorted(set(ticks)):
        if out and t == out[-1][1] + 1:
            out[-1] = (out[-1][0], t)
        else:
            out.append((t, t))
    return out


def missing_ranges(present: Iterable[int], expected: int) -> list[Range]:
    """The ranges of 0..expected-1 not in `present` (ticks beyond `expected` are ignored)."""
    out: list[Range] = []
    nxt = 0
    for first, last in tick_ranges(t for t in present if 0 <= t < expected):
        if first > nxt:
            out.append((nxt, first - 1))
        nxt = last + 1
    if nxt < expected:
        out.append((nxt, expected - 1))
    return out


def ranges_text(ranges: Sequence[Range], limit: int = 4) -> str:
    """"ticks 940–2009, 2500" (the first `limit` ranges, then how many more)."""
    shown = [f"{a}–{b}" if a != b else f"{a}" for a, b in ranges[:limit]]
    more = f" and {len(ranges) - limit} more ranges" if len(ranges) > limit else ""
    return ("tick " if len(ranges) == 1 and ranges[0][0] == ranges[0][1] else "ticks ") \
        + ", ".join(shown) + more


@dataclass(frozen=True)
class TickCoverage:
    """What a recording holds of one plant's ticks."""

    expected: int  # ticks the plant ran, as far as anything attests
    recorded: int  # distinct tick numbers recorded (within `expected`)
    missing: tuple[Range, ...]
    duplicates: int  # PlantStates whose tick number was recorded already
    steps_reached: int  # learning steps the plant ran, as attested
    cut: int = 0  # ticks run of a learning step the stop cut off (after `steps_reached`)

    def as_dict(self) -> dict[str, Any]:
        """The summary's `recording` keys for this plant."""
        return {"ticks_expected": self.expected, "ticks_recorded": self.recorded,
                "missing_ticks": [list(r) for r in self.missing],
                "duplicate_ticks": self.duplicates, "cut_step_ticks": self.cut}

    def text(self) -> str:
        return coverage_text(self.as_dict())


def coverage_text(cov: Mapping[str, Any]) -> str:
    """"recording: N of M ticks missing (ticks a–b, …)", or "recording: all M ticks recorded",
    of a summary's `recording` keys; then what a step cut off by the stop ran, if any."""
    expected, missing = int(cov["ticks_expected"]), [tuple(r) for r in cov["missing_ticks"]]
    dup = cov.get("duplicate_ticks", 0)
    dup_text = f"; {dup} recorded twice, counted once" if dup else ""
    cut = int(cov.get("cut_step_ticks", 0))
    cut_text = (f"; the last {cut} ran in a step cut off before its end (none lost: "
                f"the rest never ran; not in the metrics)" if cut else "")
    if not missing:
        return f"recording: all {expected} ticks recorded{dup_text}{cut_text}"
    lost = expected - int(cov["ticks_recorded"])
    return (f"recording: {lost} of {expected} ticks missing ({ranges_text(missing)}{dup_text})"
            f"{cut_text}")


def steps_attested(states: Sequence[PlantState], results: Iterable[StepResult],
                   statuses: Iterable[AgentStatus], prefix_ticks: int, ticks_per_step: int,
                   steps_done: int = 0) -> int:
    """Learning steps the plant ran, by the best evidence of the recording (and `steps_done`)."""
    best = steps_done
    for r in results:
        best = max(best, r.step)
    for s in statuses:
        best = max(best, s.step)
    last_tick = max((s.tick for s in states), default=-1)
    if last_tick >= prefix_ticks:  # the steps it completed; the one it is in may have been cut
        best = max(best, (last_tick - prefix_ticks + 1) // ticks_per_step)
    return best


def tick_coverage(states: Sequence[PlantState], results: Iterable[StepResult],
                  statuses: Iterable[AgentStatus], *, prefix_ticks: int, ticks_per_step: int,
                  steps_done: int = 0) -> TickCoverage:
    """The coverage of one plant's ticks (its PlantStates, StepResults and its agent's
    statuses); `steps_done`: how far the run got by another account (the supervisor's)."""
    steps = steps_attested(states, results, statuses, prefix_ticks, ticks_per_step, steps_done)
    last_tick = max((s.tick for s in states), default=-1)
    complete = prefix_ticks + steps * ticks_per_step
    # It ran what it recorded: a prefix cut short, or the first ticks of a step cut off.
    expected = max(complete, last_tick + 1)
    ticks = [s.tick for s in states]
    distinct = set(ticks)
    return TickCoverage(expected=expected, recorded=len(distinct),
                        missing=tuple(missing_ranges(distinct, expected)),
                        duplicates=len(ticks) - len(distinct), steps_reached=steps,
                        cut=max(0, last_tick + 1 - complete))


def first_per_tick(states: Iterable[PlantState]) -> list[PlantState]:
    """One PlantState per tick number, the first recorded, in tick order."""
    seen: dict[int, PlantState] = {}
    for s in states:
        seen.setdefault(s.tick, s)
    return [seen[t] for t in sorted(seen)]
