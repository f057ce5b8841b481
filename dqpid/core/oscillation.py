"""Oscillation guard: detects a sustained oscillation of a DOF's error (option `osc_guard`).

Why: on the quadrotor, random PI gains with a large ki/kp limit-cycle on the forward speed. In
a limit cycle the step reward depends on the phase the step starts in, not on the gains, and a
damping gain vector must be held for several steps before the cycle dies out, so the learner
almost never discovers it. The guard detects the cycle and lets the learner move its grid to
damping gains (see `SubLearner.navigate`).

Detection, per DOF, within one set-point segment: the error is "beyond" when
|e| > osc_amp·band (band = the settling band of the step's set point); a *crossing* is a tick
where the error is beyond on the side opposite to the last side it was beyond on (hysteresis,
so noise around zero never counts). The guard fires for a DOF when `osc_crossings` crossings
happened within the last `osc_window` learning steps; its crossings are then forgotten, so it
can fire again only after as many new crossings. A set-point change of the DOF starts a new
segment (side and crossings are forgotten): the jump itself is not an oscillation.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]


class OscillationDetector:
    """Counts hysteresis zero crossings of each DOF's error over recent learning steps."""

    def __init__(self, n_dof: int, window: int, crossings: int, amp: float):
        if window < 1 or crossings < 1 or amp <= 0:
            raise ValueError("need window >= 1, crossings >= 1 and amp > 0")
        self.window, self.crossings, self.amp = window, crossings, amp
        self.step = 0  # learning steps seen
        self.ref = np.full(n_dof, np.nan)  # set point of the previous step, per DOF
        self.side = np.zeros(n_dof, dtype=np.int64)  # last side beyond the threshold (+1/−1/0)
        self.times: list[list[int]] = [[] for _ in range(n_dof)]  # steps with a crossing

    def update(self, e_ticks: ArrayLike, ref_step: ArrayLike, band: ArrayLike) -> NDArray[np.bool_]:
        """Account for one learning step's tick errors; True per DOF where the guard fires."""
        e = np.atleast_2d(np.asarray(e_ticks, dtype=np.float64))
        ref = np.asarray(ref_step, dtype=np.float64)
        thr = self.amp * np.asarray(band, dtype=np.float64)
        step, self.step = self.step, self.step + 1
        fired = np.zeros(len(self.side), dtype=bool)
        for d in range(len(self.side)):
            if ref[d] != self.ref[d]:  # new segment (NaN compares unequal: the first step)
                self.side[d], self.times[d] = 0, []
            self.ref[d] = ref[d]
            for v in e[:, d]:
                s = 1 if v > thr[d] else -1 if v < -thr[d] else 0
                if s != 0 and s != self.side[d]:
                    if self.side[d] != 0:
                        self.times[d].append(step)
                    self.side[d] = s
            self.times[d] = [t for t in self.times[d] if step - t < self.window]
            if len(self.times[d]) >= self.crossings:
                fired[d] = True
                self.times[d] = []
        return fired
