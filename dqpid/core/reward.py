"""Rewards of one learning step, computed from the step's tracking errors.

Kinds (e = ref − filtered measurement, per DOF; every kind lies in [−1, 1], r_max = 1):

- `joint`:   −1 + 2·exp(−‖e‖² / 2σ²), one σ for the whole error vector (the original);
- `per_dof`: −1 + (2/D)·Σ_d exp(−e_d² / 2σ_d²), a width per DOF (units differ);
- `iae`:     1 − 2·min(1, |e|_w / Δref), Δref = the error magnitude at the start of the current
  set-point segment (see `SetPointTracker`), floored at the settling band;
- `rel`:     1 − 2·min(1, |e|_w / max(|e_start|, band)), the step's error relative to its start.

Window (`reward_window`): `end` reads the error after the step's last tick; `mean` averages
the per-tick reward (Gaussian kinds) or the per-tick |e| (iae, rel) over the step's ticks.
Settling band per DOF = max(band_rel·|ref|, band_abs).

Per sub-learner: factoring `joint` gives one value (iae/rel averaged over DOFs); `per_dof`
gives D values, DOF d scored on its own error alone (both Gaussian kinds then use σ_d).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dqpid.core.params import Factoring, RewardKind, RewardWindow

Array = NDArray[np.float64]


def settling_band(ref: ArrayLike, band_rel: float, band_abs: float) -> Array:
    """Per-DOF settling band max(band_rel·|ref|, band_abs)."""
    return np.maximum(band_rel * np.abs(np.asarray(ref, dtype=np.float64)), band_abs)


def gaussian_joint(e: Array, sigma: float) -> Array:
    """−1 + 2·exp(−‖e‖²/2σ²) over the last axis (one value per tick)."""
    sq: Array = np.sum(e * e, axis=-1)
    return -1.0 + 2.0 * np.exp(-sq / (2.0 * sigma * sigma))


def gaussian_per_dof(e: Array, sigmas: Array) -> Array:
    """−1 + 2·exp(−e_d²/2σ_d²) elementwise: shape of `e` (ticks, D)."""
    return -1.0 + 2.0 * np.exp(-(e * e) / (2.0 * sigmas * sigmas))


def window(values: Array, how: RewardWindow) -> Array:
    """Reduce per-tick values (ticks, ...) to the step's value: last tick or mean over ticks."""
    if values.shape[0] == 0:
        raise ValueError("a step reward needs at least one tick of errors, got 0")
    return np.asarray(values[-1] if how == "end" else values.mean(axis=0), dtype=np.float64)


def ratio_reward(err: Array, scale: Array) -> Array:
    """1 − 2·min(1, err/scale), elementwise (iae and rel)."""
    return 1.0 - 2.0 * np.minimum(1.0, err / scale)


def step_rewards(
    *,
    kind: RewardKind,
    factoring: Factoring,
    how: RewardWindow,
    e_ticks: ArrayLike,
    e_start: ArrayLike,
    ref_step: ArrayLike,
    delta_ref: ArrayLike,
    sigma: float,
    sigma_dof: Sequence[float],
    band_rel: float,
    band_abs: float,
) -> tuple[float, ...]:
    """One reward per sub-learner (1 for joint factoring, D for per_dof)."""
    e = np.atleast_2d(np.asarray(e_ticks, dtype=np.float64))
    n_dof = e.shape[1]
    sig = np.asarray(sigma_dof, dtype=np.float64)
    band = settling_band(ref_step, band_rel, band_abs)
    if kind in ("iae", "rel"):
        err = window(np.abs(e), how)  # (D,)
        if kind == "iae":
            scale = np.maximum(np.abs(np.asarray(delta_ref, dtype=np.float64)), band)
        else:
            scale = np.maximum(np.abs(np.asarray(e_start, dtype=np.float64)), band)
        r = ratio_reward(err, scale)
        return (float(r.mean()),) if factoring == "joint" else tuple(float(v) for v in r)
    if factoring == "per_dof":
        return tuple(float(v) for v in window(gaussian_per_dof(e, sig), how))
    if kind == "joint":
        return (float(window(gaussian_joint(e, sigma), how)),)
    per_tick = -1.0 + (2.0 / n_dof) * np.sum(np.exp(-(e * e) / (2.0 * sig * sig)), axis=1)
    return (float(window(per_tick, how)),)


class SetPointTracker:
    """Remembers, per DOF, the error magnitude at the start of the current set-point segment.

    A segment starts on the first step and whenever a DOF's set point differs from the previous
    step's. Its Δref is |e_start| of that first step: the set-point jump plus whatever error was
    left from the previous segment, which is the error the controller must remove (robust when
    the previous segment had not settled, and defined for the very first step). Callers floor it
    at the settling band.
    """

    def __init__(self, n_dof: int):
        self.ref = np.full(n_dof, np.nan)
        self.delta = np.zeros(n_dof)

    def update(self, ref_step: ArrayLike, e_start: ArrayLike) -> Array:
        """Account for one step; return the Δref in force for it."""
        ref = np.asarray(ref_step, dtype=np.float64)
        changed = ~(ref == self.ref)  # NaN (no segment yet) compares unequal
        self.delta = np.where(changed, np.abs(np.asarray(e_start, dtype=np.float64)), self.delta)
        self.ref = ref.copy()
        return self.delta.copy()
