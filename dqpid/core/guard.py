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
  measured again); cheaper than 1 − `nh_margin` → promote the (table, action) the learner chose
  most often on excited steps of the window (a table centred on its gains becomes the incumbent
  and is measured); else explore on. One explored segment costlier than `nh_change` × the
  incumbent's cost reverts at once. New gains (promoted or detuned) that measure costlier than
  those they replaced are dropped for those (restore), with their newly measured cost.
- Plant changes: an incumbent re-measured at more than `nh_change` × its own earlier cost means
  the plant changed under the same gains. Most changes that make a tuned loop that much worse
  take its stability margin (a delay on the link, more plant gain), so the guard backs off:
  every gain of the incumbent × `nh_detune`, measured again, up to `nh_detunes` times while
  the cost stays above `nh_change` × the cost before the change. If backing off costs more,
  the gains before it are restored, and the learner is judged against their new cost.
  Options: `nh_detune_ki` backs the integral gains off by their own factor (a longer integral
  time, as model-based rules answer a delay), `nh_change_measure` judges a back-off after
  fewer segments than `nh_measure`, `nh_descend` lets a chain go on while each back-off
  measures cheaper than the last by `nh_margin` (a line search: the gains before a change
  need not be a good reference after it).
- Probe (option `nh_probe`): a first measure costing more than `nh_probe` (IAE per unit step,
  in steps: a well-damped step costs about 0.5) starts a chain as a change does, without
  counting one: gains from a one-step experiment can be too hot for a schedule.
- Trust region (option `nh_trust`, in dqpid.core.agent): an explored decision whose gains lie
  beyond a factor `nh_trust` of the incumbent's runs the incumbent's centre instead.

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
Verdict = Literal["", "measured", "revert", "promote", "restore", "explore_on", "detune"]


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
    base_cost: float | None = None  # a detuning chain: the incumbent's cost before the change
    detunes: int = 0  # detunings in the running chain
    reverts: int = 0
    promotions: int = 0
    restores: int = 0
    changes: int = 0  # plant changes seen: the same gains measured far costlier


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
        if len(g.costs) < _measure_segments(g, params):
            return ""
        measured = float(np.mean(g.costs))
        g.costs, g.phase = [], "explore"
        return _measured(g, params, measured)
    if g.seg_tried == 0:  # the learner never decided: the segment ran the incumbent
        return ""
    g.costs.append(cost)
    inc = g.inc_cost if g.inc_cost is not None else cost
    # one segment this much costlier ends the window at once (the plant may have changed)
    alarm = cost > inc * params.nh_change
    if len(g.costs) < params.nh_window and not alarm:
        return ""
    mean = float(np.mean(g.costs))
    g.costs = []
    if alarm or mean > inc * (1.0 + params.nh_margin):
        g.tried, g.phase, g.reverts = [], "measure", g.reverts + 1
        return "revert"
    if mean < inc * (1.0 - params.nh_margin) and g.tried:
        return "promote"
    g.tried = []
    return "explore_on"


def _measure_segments(g: GuardState, params: AgentParams) -> int:
    """How many segments measure the incumbent: fewer for a back-off when nh_change_measure
    is set (a back-off follows a change that is costing a lot while it is measured)."""
    if g.base_cost is not None and params.nh_change_measure > 0:
        return params.nh_change_measure
    return params.nh_measure


def _measured(g: GuardState, params: AgentParams, measured: float) -> Verdict:
    """An incumbent's measure is complete: keep it, drop it, or detune it."""
    if g.prev_table >= 0 and g.prev_cost is not None:  # new gains against those they replaced
        if measured > g.prev_cost * (1.0 + params.nh_margin):
            g.inc_table, g.inc_cost = g.prev_table, g.prev_cost
            g.prev_table, g.prev_cost, g.base_cost = -1, None, None
            g.restores += 1
            return "restore"
        cheaper = measured < g.prev_cost * (1.0 - params.nh_margin)
        g.prev_table, g.prev_cost = -1, None
        if g.base_cost is not None and (
                (measured > g.base_cost * params.nh_change and g.detunes < params.nh_detunes)
                or (cheaper and params.nh_descend > 0
                    and g.detunes < params.nh_detunes + params.nh_descend)):
            return _detune(g, measured)
        g.inc_cost, g.base_cost = measured, None
        return "measured"
    if g.inc_cost is not None and measured > g.inc_cost * params.nh_change:
        # the same gains cost far more than when last measured: the plant changed, and the
        # loop has lost its margin; back off every gain (then measured against the old ones)
        g.base_cost, g.detunes, g.changes = g.inc_cost, 0, g.changes + 1
        return _detune(g, measured)
    if g.inc_cost is None and 0 < params.nh_probe < measured:
        # the first measure: try backing off (gains tuned by a one-step experiment are often
        # too hot for a schedule); kept only while cheaper, as a chain's back-offs are
        g.base_cost, g.detunes = measured, 0
        return _detune(g, measured)
    g.inc_cost = measured
    return "measured"


def _detune(g: GuardState, measured: float) -> Verdict:
    """The caller makes a table centred on the incumbent × nh_detune the incumbent."""
    g.prev_table, g.prev_cost = g.inc_table, measured
    g.phase, g.detunes, g.tried = "measure", g.detunes + 1, []
    return "detune"


def detuned(g: GuardState, table: int) -> None:
    g.inc_table = table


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
