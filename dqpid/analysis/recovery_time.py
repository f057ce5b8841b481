"""Recovery after a plant change: how long a run's rolling IAE takes to come back near the
per-phase oracle's.

Inputs are per-sample IAE increments, one sample per learning step (`step_iae`), in learning
time: sample k covers (k·step_s, (k+1)·step_s] after the start of learning, so a run with an
autotune prefix and one without line up on the set-point schedule and the plant changes, which
both count in learning time. The rolling IAE at sample k is the trailing sum over the
`WINDOW_S` up to its end (fewer samples at the run's start).

Recovery time of one DOF after a change at t_c, in the phase (t_c, t_end]: the run *leaves* at
the first sample ending after t_c whose rolling IAE exceeds `RATIO` × the oracle's at the same
sample, and *recovers* at the first later sample back within it; the recovery time is that
sample's end − t_c. A run that never leaves recovered at once (0: the change did not set it
back past the bound, though the window is still partly before the change); one that leaves and
is not back by t_end never recovered in the phase (None). The resolution is one learning step.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
WINDOW_S = 20.0  # trailing window of the rolling IAE
RATIO = 1.2  # back within this factor of the oracle's rolling IAE = recovered
_EPS_S = 1e-9


def step_iae(ref: Array, y: Array, dt_s: float, ticks_per_step: int,
             skip_ticks: int = 0) -> Array:
    """(steps, DOFs) IAE of |ref − y| per learning step, after the first `skip_ticks` ticks
    (an autotune prefix, which takes whole steps)."""
    e = np.abs(np.asarray(ref, float)[skip_ticks:] - np.asarray(y, float)[skip_ticks:]) * dt_s
    steps, rest = divmod(len(e), ticks_per_step)
    if rest:
        raise ValueError(f"expected whole steps of {ticks_per_step} ticks, got {len(e)} ticks")
    return e.reshape(steps, ticks_per_step, -1).sum(axis=1)


def rolling_sum(samples: Array, window: int) -> Array:
    """Trailing sums over `window` samples along axis 0 (over fewer at the start)."""
    x = np.asarray(samples, float)
    c = np.concatenate([np.zeros((1, *x.shape[1:])), np.cumsum(x, axis=0)])
    k = np.arange(1, len(x) + 1)
    return c[k] - c[np.maximum(0, k - window)]


def recovery_time(run_rolling: Array, oracle_rolling: Array, sample_end_s: Array,
                  change_s: float, end_s: float, ratio: float = RATIO) -> float | None:
    """Seconds from the change to recovery (see the module docstring), one DOF; None: not
    recovered by `end_s`."""
    t = np.asarray(sample_end_s, float)
    idx = np.flatnonzero((t > change_s + _EPS_S) & (t <= end_s + _EPS_S))
    out = np.asarray(run_rolling, float)[idx] > ratio * np.asarray(oracle_rolling, float)[idx]
    left = np.flatnonzero(out)
    if len(left) == 0:
        return 0.0
    back = np.flatnonzero(~out[left[0]:])
    if len(back) == 0:
        return None
    return float(t[idx[left[0] + back[0]]] - change_s)


def recovery_times(run_steps: Array, oracle_steps: Array, step_s: float,
                   phases: Sequence[tuple[float, float]], window_s: float = WINDOW_S,
                   ratio: float = RATIO) -> list[list[float | None]]:
    """Per change (phases: its (t_change, t_end), learning time) and DOF, the recovery time of
    a run against the oracle, from their `step_iae` samples (same shape)."""
    run, oracle = np.asarray(run_steps, float), np.asarray(oracle_steps, float)
    if run.shape != oracle.shape:
        raise ValueError(f"run and oracle samples differ in shape: {run.shape} vs {oracle.shape}")
    window = round(window_s / step_s)
    if window < 1 or abs(window * step_s - window_s) > _EPS_S:
        raise ValueError(f"window {window_s} s is not a whole number of {step_s} s steps")
    r_run, r_oracle = rolling_sum(run, window), rolling_sum(oracle, window)
    t = (np.arange(len(run), dtype=np.float64) + 1.0) * step_s
    return [[recovery_time(r_run[:, d], r_oracle[:, d], t, t_c, t_end, ratio)
             for d in range(run.shape[1])] for t_c, t_end in phases]


@dataclass(frozen=True)
class RecoveryStat:
    """Recovery times of one change and DOF over seeds."""

    mean_s: float  # seed mean, a seed that never recovered counted as the phase length
    never: int  # seeds not recovered within the phase
    seeds: int
    phase_s: float

    @property
    def text(self) -> str:
        """'12 s'; '≥ 150 s (3/10 never)' (a lower bound); '> 420 s' (no seed recovered)."""
        if self.never == self.seeds:
            return f"> {self.phase_s:.0f} s"
        if self.never:
            return f"≥ {self.mean_s:.0f} s ({self.never}/{self.seeds} never)"
        return f"{self.mean_s:.0f} s"


def summarise(per_seed: Sequence[float | None], phase_s: float) -> RecoveryStat:
    """The seed mean of recovery times (None: not recovered in a phase of `phase_s`)."""
    if not per_seed:
        raise ValueError("no seeds to summarise")
    filled = [phase_s if v is None else v for v in per_seed]
    return RecoveryStat(mean_s=float(np.mean(filled)), never=sum(v is None for v in per_seed),
                        seeds=len(per_seed), phase_s=phase_s)
