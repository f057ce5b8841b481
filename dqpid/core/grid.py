"""Gain grids of the tables, and the depth schedules of the grid step and the state radius.

A table's action set is the product of three values per gain around a centre c, with the first
gain varying fastest (action = i_0 + 3·i_1 + 9·i_2 + …, i = 0 low, 1 centre, 2 high):

- additive:       {c − s, c, c + s}; at c = 0 the values are {0, s, 2s} (the original's rule, so a
  gain clipped to 0 can still grow);
- multiplicative: {c/f, c, c·f} with f = 1 + s; a centre below `gain_floor` is lifted to it, so
  a zero gain can travel by factors too;
- hybrid: {c − max(s, c·(1 − 1/f)), c, c + max(s, c·(f − 1))} with f = 1 + s: additive steps for
  small gains, multiplicative ones for large gains, so a gain travels fast from any start (a
  tiny ki grows by s per move instead of doubling from almost nothing; a large one halves
  quickly when the loop oscillates). At c = 0 it is {0, s, 2s} as additive.

Options of `original`'s family (as the authors' code does it):
- `grid_floor = "shrink"`: in a child table (not the root), a gain whose low value c − s would
  be < 0 (c > 0) gets its own step s·0.9ⁿ, the smallest n with a low value ≥ 0, so the grid
  stays three distinct values around c instead of clipping to 0;
- `gain_param = "ti"`: an integral time Ti ≤ 0 (which the PI cannot take) becomes that gain's
  step, as the authors set it.

Every value is clipped to [0, gain_max]; clipping can make two actions equal, so duplicate gain
vectors are removed after clipping, keeping the first occurrence (a table may have < 3^G
actions). Invariants: every action is finite and within [0, gain_max]; no two rows are equal;
row order is the product order above with the duplicates left out.

Schedules (d = depth, root d = 1): s(1) = k_step, s(d) = k_step / (0.75·d²) for d ≥ 2;
ρ(1) = rho_root, ρ(d) = rho_root + (rho_min − rho_root)·d / l_max for d ≥ 2. Both are
non-increasing in d when rho_min ≤ rho_root.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dqpid.core.params import GridKind

Array = NDArray[np.float64]

# The original's "correction factor" for the step of depths >= 2.
STEP_CORRECTION = 0.75


def step_at(depth: int, k_step: float) -> float:
    """Grid step s(d) of a table at `depth` (root = 1)."""
    if depth < 1:
        raise ValueError(f"depth must be >= 1, got {depth}")
    if depth == 1:
        return k_step
    return k_step / (STEP_CORRECTION * depth * depth)


def radius_at(depth: int, rho_root: float, rho_min: float, l_max: int) -> float:
    """State radius ρ(d) of a table at `depth` (root = 1); reaches rho_min at d = l_max."""
    if depth < 1:
        raise ValueError(f"depth must be >= 1, got {depth}")
    if depth == 1:
        return rho_root
    return rho_root + (rho_min - rho_root) * depth / l_max


def effective_centre(centre: ArrayLike, kind: GridKind, gain_floor: float) -> Array:
    """The centre a grid is really built around (multiplicative grids lift it to the floor)."""
    c = np.asarray(centre, dtype=np.float64).copy()
    if kind == "multiplicative":
        c = np.maximum(c, gain_floor)
    return c


SHRINK_FACTOR = 0.9  # the authors' per-gain step factor when a child's low value is < 0


def gain_values(c: float, step: float, kind: GridKind, gain_max: float, *,
                shrink: bool = False, integral_time: bool = False) -> Array:
    """The three candidate values of one gain around its (effective) centre, clipped.

    shrink: the step is first multiplied by SHRINK_FACTOR until no value is < 0 (c > 0);
    integral_time: the gain is a Ti, and a value <= 0 after clipping becomes the step.
    """
    vals = _raw_values(c, step, kind)
    if shrink and c > 0.0:
        while vals[0] < 0.0:
            step *= SHRINK_FACTOR
            vals = _raw_values(c, step, kind)
    clipped: Array = np.clip(vals, 0.0, gain_max)
    if integral_time:
        clipped[clipped <= 0.0] = min(step, gain_max)
    return clipped


def _raw_values(c: float, step: float, kind: GridKind) -> Array:
    if kind == "additive" or (kind == "hybrid" and c == 0.0):
        vals = np.array([0.0, step, 2.0 * step]) if c == 0.0 else np.array([c - step, c, c + step])
    elif kind == "hybrid":
        f = 1.0 + step
        vals = np.array([c - max(step, c * (1.0 - 1.0 / f)), c, c + max(step, c * (f - 1.0))])
    else:
        f = 1.0 + step
        vals = np.array([c / f, c, c * f])
    return vals


def build_grid(
    centre: ArrayLike, step: float, kind: GridKind, gain_floor: float, gain_max: float, *,
    shrink: bool = False, integral_time: Sequence[bool] = (),
) -> tuple[Array, Array]:
    """(actions, effective centre): the deduplicated action grid, shape (A, G), A ≤ 3^G.

    shrink and integral_time (per gain; empty: none is a Ti): see `gain_values`.
    """
    c = effective_centre(centre, kind, gain_floor)
    if c.ndim != 1 or c.size == 0 or not np.all(np.isfinite(c)):
        raise ValueError(f"centre must be a non-empty finite vector, got {c.tolist()}")
    is_ti = list(integral_time) or [False] * c.size
    per_gain = [gain_values(float(ci), step, kind, gain_max, shrink=shrink, integral_time=ti)
                for ci, ti in zip(c, is_ti, strict=True)]
    # itertools.product varies the LAST factor fastest; reverse twice so the first gain is fastest.
    rows = [combo[::-1] for combo in itertools.product(*per_gain[::-1])]
    grid = np.array(rows, dtype=np.float64)
    _, first = np.unique(grid, axis=0, return_index=True)
    return grid[np.sort(first)], c


def grid_bounds(actions: Array) -> tuple[Array, Array]:
    """Per-gain (low, high) of a grid: the box a gain vector must lie in to be 'bracketed'."""
    return actions.min(axis=0), actions.max(axis=0)


def nearest_action(actions: Array, gains: Array) -> int:
    """Index of the grid row nearest to `gains` (Euclidean; ties go to the lower index)."""
    d2 = np.sum((actions - gains) ** 2, axis=1)
    return int(np.argmin(d2))
