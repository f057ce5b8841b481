"""The relay experiment (Åström–Hägglund) as a controller stepped one tick at a time.

Per DOF, u = bias ± h on the sign of the filtered error, with the bias re-centred on the mean
command of every completed period, so the oscillation is symmetric. From the last `periods`
periods: the amplitude a (half peak-to-peak of the filtered signal) and the ultimate period
Pu (mean time between upward switches), then Ku = 4h/(π·a) (describing function) and the
Ziegler–Nichols gains. The offline baseline (`tuning.relay_autotune`) and the online autotune
at the start of a run (`ControlLoop.start_autotune`) both step this class, so they are one
procedure.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dqpid.errors import PlantError

Array = NDArray[np.float64]


@dataclass(frozen=True)
class RelayResult:
    ku: tuple[float, ...]  # ultimate gain per DOF
    pu_s: tuple[float, ...]  # ultimate period per DOF, s
    amplitude: tuple[float, ...]  # half peak-to-peak of the filtered signal per DOF
    gains: tuple[float, ...]  # Ziegler–Nichols gains, flat per DOF


def ziegler_nichols(ku: float, pu_s: float, gain_form: str) -> tuple[float, ...]:
    """ZN gains from the ultimate gain and period: PI (kp, ki) or PID (kp, ki, kd)."""
    if gain_form == "pid":
        return (0.6 * ku, 1.2 * ku / pu_s, 0.075 * ku * pu_s)
    return (0.45 * ku, 0.54 * ku / pu_s)


class Relay:
    """A relay on `ticks` ticks at most; `command(y)` before each tick, `measured(y)` after."""

    def __init__(self, ref: ArrayLike, h: ArrayLike, *, u_max: ArrayLike, ticks: int,
                 y: ArrayLike, bias: ArrayLike | None = None) -> None:
        self.ref = np.asarray(ref, dtype=np.float64)
        n = len(self.ref)
        self.h = np.asarray(h, dtype=np.float64)
        self.u_max = np.asarray(u_max, dtype=np.float64)
        self.bias = np.zeros(n) if bias is None else np.array(bias, dtype=np.float64)
        self.sign = np.where(self.ref - np.asarray(y, dtype=np.float64) >= 0.0, 1.0, -1.0)
        self.ys, self.us = np.empty((ticks, n)), np.empty((ticks, n))
        self.ups: list[list[int]] = [[] for _ in range(n)]
        self.k = 0

    @property
    def done(self) -> bool:
        return self.k >= len(self.us)

    def command(self, y: Array) -> Array:
        """The relay's command for the coming tick, given the filtered measurement now."""
        k = self.k
        new_sign = np.where(self.ref - y >= 0.0, 1.0, -1.0)
        for d in np.flatnonzero((new_sign > 0) & (self.sign < 0)).tolist():
            if self.ups[d]:  # a full period ended: centre the relay on its mean command
                self.bias[d] = self.us[self.ups[d][-1]:k, d].mean()
            self.ups[d].append(k)
        self.sign = new_sign
        self.us[k] = np.clip(self.bias + self.sign * self.h, -self.u_max, self.u_max)
        return self.us[k]

    def measured(self, y: Array) -> None:
        """The filtered measurement at the end of the tick just run."""
        self.ys[self.k] = y
        self.k += 1

    def oscillation(self, dt_s: float, periods: int = 3) -> tuple[Array, Array]:
        """(amplitude, period in s) per DOF over the last `periods` periods; PlantError when a
        DOF did not oscillate."""
        n = len(self.ref)
        amp, period = np.empty(n), np.empty(n)
        for d, marks in enumerate(self.ups):
            if len(marks) < periods + 2:
                raise PlantError(f"relay gave no sustained oscillation on DOF {d}: {len(marks)} "
                                 f"upward switches in {self.k} ticks (need {periods + 2})")
            window = self.ys[marks[-periods - 1]:marks[-1], d]
            amp[d] = 0.5 * (window.max() - window.min())
            period[d] = (marks[-1] - marks[-periods - 1]) * dt_s / periods
        return amp, period

    def result(self, dt_s: float, gain_form: str) -> RelayResult:
        """Ku, Pu and the Ziegler–Nichols gains of every DOF."""
        amp, pu = self.oscillation(dt_s)
        ku = 4.0 * self.h / (math.pi * amp)
        gains = tuple(g for d in range(len(self.ref))
                      for g in ziegler_nichols(float(ku[d]), float(pu[d]), gain_form))
        return RelayResult(ku=tuple(ku.tolist()), pu_s=tuple(pu.tolist()),
                           amplitude=tuple(amp.tolist()), gains=gains)
