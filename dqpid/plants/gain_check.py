"""Whether a gain vector may reach the actuators: the plant's last check on what it is sent.

The reasons are the counters a service adds a refusal to (`gains_invalid`, `gains_wrong_length`,
`gains_non_finite`, `gains_negative`, `gains_above_max`); the message says what is wrong in one
line. The learner's own grids never produce such gains; a plant still checks, because the
command comes over the bus from another process.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dqpid.core.params import GainForm, GainParam
from dqpid.core.pid import coefficients, gain_problem, gains_per_dof

Array = NDArray[np.float64]


def vet_gains(gains: ArrayLike, n_dof: int, form: GainForm, param: GainParam, dt_s: float,
              gain_max: float = math.inf) -> tuple[Array | None, str, str]:
    """(gains, "", "") if they may reach the actuators, else (None, reason, message)."""
    n_gains = n_dof * gains_per_dof(form)
    try:
        arr = np.asarray(gains, dtype=np.float64)
    except (TypeError, ValueError):
        return None, "gains_invalid", f"gains must be {n_gains} numbers, got {gains!r}"
    if arr.shape != (n_gains,):
        return None, "gains_wrong_length", (f"expected {n_gains} gains ({n_dof} DOF, "
                                            f"{form}), got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        return None, "gains_non_finite", f"gains must be finite, got {arr.tolist()}"
    if np.any(arr < 0):
        return None, "gains_negative", f"gains must be >= 0, got {arr.tolist()}"
    if np.any(arr > gain_max):
        return None, "gains_above_max", f"gains must be <= {gain_max}, got {arr.tolist()}"
    problem = gain_problem(arr, param)
    if problem:
        return None, "gains_invalid", problem
    with np.errstate(over="ignore"):
        coefs = coefficients(arr, n_dof, form, param, dt_s)
    if not all(np.all(np.isfinite(c)) for c in coefs):
        return None, "gains_invalid", (f"gains {arr.tolist()} overflow the PID coefficients "
                                       "(kd/T etc.)")
    return arr, "", ""
