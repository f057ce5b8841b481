"""Small summaries of timing samples (percentiles, rates), shared by the bench sections."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from dqpid.bench.procs import BenchError


def percentile(samples: Sequence[float], q: float) -> float:
    """The q-th percentile (linear interpolation); BenchError when there are no samples."""
    if len(samples) == 0:
        raise BenchError(f"no samples for the {q}th percentile")
    return float(np.percentile(np.asarray(samples, dtype=np.float64), q))


def rate(count: int, seconds: float) -> float:
    """count / seconds; BenchError for a non-positive interval (a clock that did not move)."""
    if seconds <= 0.0:
        raise BenchError(f"cannot form a rate over {seconds} s")
    return count / seconds


def ratio(a: float, b: float) -> float:
    if b <= 0.0:
        raise BenchError(f"cannot divide {a} by {b}")
    return a / b
