"""No-harm guard (option `no_harm`): an incumbent gain vector per sub-learner that the loop
falls back to whenever what the learner explores costs more.

The reference is silent on harm: from good starting gains, ε-greedy exploration and the greedy
action of an untrained table can leave the loop worse than it found it. The guard keeps, per
sub-learner, an incumbent (a table whose centre gains are the best measured so far) and its
cost, and judges the learner by whole set-point segments, since a step's error depends on where
in a transient it falls:

- A segment starts when the sub-learner's set points change, or after `nh_eval` steps of the
  same set points. Its cost is, per DOF, the summed mean |e| of its first `nh_eval` steps
  divided by max(|e| at its start, band) (the IAE of the response per unit of step), averaged
  over the sub-learner's DOFs. So segments of different step sizes compare.
- A segment runs in one mode, chosen at its start. measure: every decision is the incumbent's
  centre action. explore: the learner decides on excited steps as usual; settled (gated) steps
  run the incumbent, so the learner explores from the incumbent between transients (the trust
  region: the moves of one transient away from it).
- Phases: `nh_measure` measure segments give the incumbent its cost. Then `nh_window` explore
  segments in which the learner decided at least once are compared with it: costlier by more
  than the factor 1 + `nh_margin` → revert (the learner returns to the incumbent, which is
  measured again, so a plant change that made it worse is noticed); cheaper than 1 − `nh_margin`
  → promote the (table, action) the learner chose most often on excited steps of the window (a
  table centred on its gains becomes the incumbent and is measured); else explore on. A
  promoted incumbent that measures costlier than the one it replaced is dropped for that one.

Decisions forced onto the incumbent are ordinary (table, state, action) decisions, so the
learner learns from them like from any other.
"""

from __future__ import annotations

from typing import Literal

import msgspec
import numpy as np
from numpy.typing import NDArray

from dqpid.core.params import AgentParams

Array = NDArray[np.float64]
Phase = Literal["measure", "explore"]
Verdict = Literal["", "measured", "revert", "promote", "restore", "explore_on"]


class Tried(msgspec.Struct, frozen=True, array_like=True):
    """One explored decision on an excited step: where it was made."""

    table: int
    state: int
    action: int


class GuardState(msgspec.Struct, kw_only=True):
    """One sub-learner's guard (mutable; saved whole in checkpoints)."""

    inc_table: int = 0  # the incumbent: this table's centre gains
    inc_cost: float | None = None  # None until first measured
    phase: Phase = "measure"
    costs: list[float] = msgspec.field(default_factory=list)  # this phase's segment costs
    tried: list[Tried] = msgspec.field(default_factory=list)  # this window's explored decisions
    prev_table: int = -1  # the incumbent a promotion replaced (−1: none pending a check)
    prev_cost: float | None = None
    seg_ref: tuple[float, ...] | None = None  # the running segment's set points
    seg_scale: tuple[float, ...] = ()  # per DOF max(|e| at its start, band)
    seg_sum: tuple[float, ...] = ()  # per DOF summed step mean |e| of its scored steps
    seg_steps: int = 0
    seg_tried: int = 0  # explored decisions in the running segment
    reverts: int = 0
    promotions: int = 0
    restores: int = 0


def starts_segment(g: GuardState, ref: Array, params: AgentParams) -> bool:
    """Whether a step run at set points `ref` begins a new segment."""
    return (g.seg_ref is None or tuple(float(r) for r in ref) != g.seg_ref
            or g.seg_steps >= params.nh_eval)


def open_segment(g: GuardState, ref: Array, e0: Array, band: Array) -> None:
    """Start a segment at set points `ref` with errors `e0`; its scale per DOF is the largest
    of the set-point change, the error at its start and the band (a set-point change is the
    steadier of the two: in a limit cycle the starting error depends on the cycle's phase)."""
    step = np.abs(ref - np.asarray(g.seg_ref)) if g.seg_ref is not None else np.zeros_like(ref)
    g.seg_ref = tuple(float(r) for r in ref)
    g.seg_scale = tuple(float(s) for s in np.maximum(np.maximum(step, np.abs(e0)), band))
    g.seg_sum = tuple(0.0 for _ in g.seg_scale)
    g.seg_steps = g.seg_tried = 0


def add_step(g: GuardState, e_ticks: Array, params: AgentParams) -> None:
    """Count one step of the running segment (its ticks' errors, shape ticks × DOF)."""
    if g.seg_steps < params.nh_eval and e_ticks.shape[0] > 0:
        mean_abs = np.mean(np.abs(e_ticks), axis=0)
        g.seg_sum = tuple(float(s + m) for s, m in zip(g.seg_sum, mean_abs, strict=True))
    g.seg_steps += 1


def forced(g: GuardState, gated: bool) -> bool:
    """Whether the coming decision must be the incumbent's centre action."""
    return gated or g.phase == "measure"


def explored(g: GuardState, d: Tried) -> None:
    g.tried.append(d)
    g.seg_tried += 1


def close_segment(g: GuardState, params: AgentParams) -> Verdict:
    """End the running segment; what to do now (see the module docstring).

    On "promote" the caller makes `most_tried(g)` the incumbent table and calls `promoted`;
    on "revert" and "restore" it returns the learner to `g.inc_table`.
    """
    if g.seg_ref is None or g.seg_steps == 0:
        return ""
    cost = float(np.mean(np.asarray(g.seg_sum) / np.asarray(g.seg_scale)))
    if g.phase == "measure":
        g.costs.append(cost)
        if len(g.costs) < params.nh_measure:
            return ""
        measured = float(np.mean(g.costs))
        g.costs, g.phase = [], "explore"
        if (g.prev_table >= 0 and g.prev_cost is not None
                and measured > g.prev_cost * (1.0 + params.nh_margin)):
            # the promoted gains cost more than those they replaced: back to those, measured anew
            g.inc_table, g.prev_table, g.prev_cost = g.prev_table, -1, None
            g.phase, g.restores = "measure", g.restores + 1
            return "restore"
        g.inc_cost, g.prev_table, g.prev_cost = measured, -1, None
        return "measured"
    if g.seg_tried == 0:  # the learner never decided: the segment ran the incumbent
        return ""
    g.costs.append(cost)
    if len(g.costs) < params.nh_window:
        return ""
    mean = float(np.mean(g.costs))
    inc = g.inc_cost if g.inc_cost is not None else mean
    g.costs = []
    if mean > inc * (1.0 + params.nh_margin):
        g.tried, g.phase, g.reverts = [], "measure", g.reverts + 1
        return "revert"
    if mean < inc * (1.0 - params.nh_margin) and g.tried:
        return "promote"
    g.tried = []
    return "explore_on"


def most_tried(g: GuardState) -> Tried:
    """The (table, action) explored most often in the window (ties: the first tried)."""
    counts: dict[tuple[int, int], int] = {}
    first: dict[tuple[int, int], Tried] = {}
    for t in g.tried:
        counts[(t.table, t.action)] = counts.get((t.table, t.action), 0) + 1
        first.setdefault((t.table, t.action), t)
    return first[max(counts, key=lambda k: counts[k])]


def promoted(g: GuardState, table: int) -> None:
    """`table` (centred on the promoted gains) is the incumbent now, to be measured."""
    g.tried = []
    if table == g.inc_table:
        return
    g.prev_table, g.prev_cost = g.inc_table, g.inc_cost
    g.inc_table, g.phase = table, "measure"
    g.promotions += 1
