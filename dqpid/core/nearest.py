"""Nearest-centroid search: a linear scan, and a sorted-axis index for large tables.

Both give the answer of a full scan, bit for bit: squared distances by one formula (`sq_dist`),
the smallest wins and ties go to the lowest row index. The index keeps the rows ordered by
their first coordinate and searches outward from the query's place in that order; it stops
once the first-axis gap alone, squared, exceeds the best squared distance found on both sides.
That bound is exact in floating point: `sq_dist` squares the first-axis difference first and
adds non-negative terms to it, rounding is monotonic, and the difference grows with the gap,
so every row beyond the stop has a squared distance strictly above the best (a tie cannot be
left out). A search over a table of N uniformly spread centroids visits about sqrt(N) rows.

Invariants:
- Rows are only ever appended (a table's centroids), so the index is brought up to date by
  inserting the rows added since; it is used only while every indexed coordinate is finite,
  and any non-finite distance falls back to the scan (whose NaN rule it then reproduces).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

Array = NDArray[np.float64]
INDEX_MIN = 2048  # rows from which the index beats one vectorised scan
_WINDOW = 32  # rows on each side of the query's place in the first search


def sq_dist(cent: Array, z: Array) -> Array:
    """Squared distances of z to each row of cent, summed one state axis at a time.

    The first axis squared, then each further axis squared and added, in axis order: every
    lookup uses this formula, so scans of any subset of rows agree bit for bit; in-place
    operations keep it to two temporaries however many rows there are.
    """
    d2: Array = cent[:, 0] - z[0]
    d2 *= d2
    for k in range(1, cent.shape[1]):
        diff = cent[:, k] - z[k]
        diff *= diff
        d2 += diff
    return d2


def scan(cent: Array, z: Array) -> tuple[int, float]:
    """(row, squared distance) of the row nearest z: numpy's argmin, the first minimum."""
    d2 = sq_dist(cent, z)
    i = int(np.argmin(d2))
    return i, float(d2[i])


class SortedAxisIndex:
    """The rows [0, count) of a growing array, ordered by their first coordinate."""

    def __init__(self) -> None:
        self.keys: Array = np.empty(0)
        self.order: NDArray[np.int64] = np.empty(0, dtype=np.int64)
        self.count = 0
        self.usable = True  # False once a non-finite coordinate was indexed

    def update(self, cent: Array, n: int) -> None:
        """Index rows count..n-1 of cent (rows below count must not have changed)."""
        if n <= self.count:
            return
        new = cent[self.count : n]
        self.usable = self.usable and bool(np.isfinite(new).all())
        if n - self.count > max(64, self.count // 8):  # many new rows: sort them all again
            self.order = np.argsort(cent[:n, 0], kind="stable").astype(np.int64)
            self.keys = cent[self.order, 0].copy()
        else:
            rank = np.argsort(new[:, 0], kind="stable")
            keys = new[rank, 0]
            at = np.searchsorted(self.keys, keys)  # non-decreasing, since keys is sorted
            self.keys = np.insert(self.keys, at, keys)
            self.order = np.insert(self.order, at, self.count + rank)
        self.count = n

    def nearest(self, cent: Array, z: Array) -> tuple[int, float]:
        """What `scan(cent[:count], z)` returns, visiting only the rows near z's first axis."""
        n, z0 = self.count, float(z[0])
        if not self.usable or n == 0:
            return scan(cent[:n], z)
        place = int(np.searchsorted(self.keys, z0))
        width = _WINDOW
        while True:
            lo, hi = max(0, place - width), min(n, place + width)
            rows = self.order[lo:hi]
            d2 = sq_dist(cent[rows], z)
            best_d2 = float(d2.min())
            if not np.isfinite(best_d2):
                return scan(cent[:n], z)
            if (lo == 0 or _gap2(self.keys[lo - 1], z0) > best_d2) and (
                hi == n or _gap2(self.keys[hi], z0) > best_d2
            ):
                return int(rows[d2 == best_d2].min()), best_d2
            width *= 4


def _gap2(key: float, z0: float) -> float:
    """The first-axis term of `sq_dist` for a row whose first coordinate is `key`."""
    d = float(key) - z0
    return d * d
