"""Incremental (velocity-form) PID for several degrees of freedom, and the measurement filter.

Velocity form: u_k = u_{k-1} + k1·e_k + k2·e_{k-1} + k3·e_{k-2} with
k1 = kp + ki·T + kd/T, k2 = −kp − 2·kd/T, k3 = kd/T. The clamped output becomes u_{k-1}, which
is clamping anti-windup for free. The error/output history is never reset when gains change, so
switching gains is bumpless: with e ≈ 0 the output does not move whatever the new gains are.

With `gain_param = "ti"` a DOF's gains are (Kp, Ti), Ti the integral time in s, and the law is
the authors' PI: Δu = Kp·(e_k − e_{k−1}) + (Kp·T/Ti)·e_{k−1}, i.e. k1 = Kp,
k2 = −Kp + Kp·T/Ti, k3 = 0 (the integral acts on the previous error). Ti must be > 0.
`to_gain_param` turns parallel (kp, ki) gains, what the relay and the fixed-gain tuners give,
into that form: Ti = kp/ki, within (0, gain_max] (ki = 0 → Ti = gain_max, the least integral
action the grids allow).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from dqpid.core.params import GainForm, GainParam

Array = NDArray[np.float64]


def gains_per_dof(gain_form: GainForm) -> int:
    """Number of gains one DOF carries: (kp, ki) or (kp, ki, kd)."""
    return 2 if gain_form == "pi" else 3


def pid_coefficients(kp: Array, ki: Array, kd: Array, dt_s: float) -> tuple[Array, Array, Array]:
    """Velocity-form coefficients (k1, k2, k3) from parallel gains, elementwise per DOF."""
    k1 = kp + ki * dt_s + kd / dt_s
    k2 = -kp - 2.0 * kd / dt_s
    k3 = kd / dt_s
    return k1, k2, k3


def ti_coefficients(kp: Array, ti: Array, dt_s: float) -> tuple[Array, Array, Array]:
    """Velocity-form coefficients (k1, k2, k3) of the authors' PI from (Kp, Ti), per DOF."""
    return kp.copy(), -kp + kp * dt_s / ti, np.zeros_like(kp)


def coefficients(gains: ArrayLike, n_dof: int, gain_form: GainForm, gain_param: GainParam,
                 dt_s: float) -> tuple[Array, Array, Array]:
    """(k1, k2, k3) of a flat gain vector in its form and parametrization."""
    kp, second, kd = split_gains(gains, n_dof, gain_form)
    if gain_param == "ti":
        return ti_coefficients(kp, second, dt_s)
    return pid_coefficients(kp, second, kd, dt_s)


def gain_problem(gains: Array, gain_param: GainParam) -> str:
    """Why a flat gain vector (already finite and >= 0) cannot be applied, or "" if it can."""
    if gain_param == "ti" and np.any(gains[1::2] <= 0):
        return f"every Ti (gain_param 'ti') must be > 0, got {gains.tolist()}"
    return ""


def to_gain_param(gains: ArrayLike, gain_param: GainParam, gain_max: float) -> Array:
    """Parallel PI gains [kp, ki, ...] in `gain_param`'s form, each within [0, gain_max] (a Ti
    within (0, gain_max]; ki's own ceiling does not apply to a Ti: kp/ki with the given ki)."""
    arr = np.asarray(gains, dtype=np.float64)
    if gain_param == "ki":
        clipped: Array = np.clip(arr, 0.0, gain_max)
        return clipped
    out = arr.copy()
    kp, ki = np.clip(arr[0::2], 0.0, gain_max), arr[1::2]
    usable = (ki > 0) & (kp > 0)
    ti = np.where(usable, kp / np.where(usable, ki, 1.0), gain_max)
    out[0::2], out[1::2] = kp, np.minimum(ti, gain_max)
    return out


def from_gain_param(gains: ArrayLike, gain_param: GainParam) -> Array:
    """`gain_param`'s gains back as parallel PI gains [kp, ki, ...] (ki = Kp/Ti)."""
    arr = np.asarray(gains, dtype=np.float64).copy()
    if gain_param == "ti":
        arr[1::2] = arr[0::2] / arr[1::2]
    return arr


def split_gains(gains: ArrayLike, n_dof: int, gain_form: GainForm) -> tuple[Array, Array, Array]:
    """Split a flat gain vector laid out per DOF ([kp_0, ki_0, (kd_0), kp_1, ...]) into kp/ki/kd."""
    g = gains_per_dof(gain_form)
    arr = np.asarray(gains, dtype=np.float64)
    if arr.shape != (n_dof * g,):
        raise ValueError(
            f"expected {n_dof * g} gains for {n_dof} DOF ({gain_form}), got {arr.shape}"
        )
    per = arr.reshape(n_dof, g)
    kd = per[:, 2].copy() if g == 3 else np.zeros(n_dof)
    return per[:, 0].copy(), per[:, 1].copy(), kd


class IncrementalPid:
    """One incremental PID per DOF, vectorised; holds its gains until told otherwise."""

    def __init__(self, n_dof: int, dt_s: float, u_max: ArrayLike, gain_form: GainForm = "pi",
                 gain_param: GainParam = "ki"):
        if dt_s <= 0:
            raise ValueError(f"dt_s must be > 0, got {dt_s}")
        if gain_param == "ti" and gain_form != "pi":
            raise ValueError(f"gain_param 'ti' needs gain_form 'pi', got {gain_form!r}")
        self.n_dof = n_dof
        self.dt_s = dt_s
        self.gain_form: GainForm = gain_form
        self.gain_param: GainParam = gain_param
        self.u_max = np.broadcast_to(np.asarray(u_max, dtype=np.float64), (n_dof,)).copy()
        if np.any(self.u_max <= 0):
            raise ValueError(f"u_max must be > 0, got {self.u_max}")
        zero = np.zeros(n_dof)
        self._k1, self._k2, self._k3 = zero.copy(), zero.copy(), zero.copy()
        self.gains = np.zeros(n_dof * gains_per_dof(gain_form))
        self.reset()

    def reset(self) -> None:
        """Zero the error and output history (the original starts from rest)."""
        self.e1 = np.zeros(self.n_dof)
        self.e2 = np.zeros(self.n_dof)
        self.u = np.zeros(self.n_dof)

    def set_gains(self, gains: ArrayLike) -> None:
        """Switch gains without touching the history (bumpless)."""
        kp, ki, kd = split_gains(gains, self.n_dof, self.gain_form)
        stacked = np.concatenate([kp, ki, kd])
        if not np.all(np.isfinite(stacked)) or np.any(stacked < 0):
            raise ValueError(f"gains must be finite and >= 0, got {np.asarray(gains).tolist()}")
        arr = np.asarray(gains, dtype=np.float64)
        problem = gain_problem(arr, self.gain_param)
        if problem:
            raise ValueError(problem)
        if self.gain_param == "ti":
            self._k1, self._k2, self._k3 = ti_coefficients(kp, ki, self.dt_s)
        else:
            self._k1, self._k2, self._k3 = pid_coefficients(kp, ki, kd, self.dt_s)
        self.gains = arr.copy()

    def update(self, error: ArrayLike) -> Array:
        """One control tick: new error in, clamped command out."""
        e = np.asarray(error, dtype=np.float64)
        u = self.u + self._k1 * e + self._k2 * self.e1 + self._k3 * self.e2
        u = np.clip(u, -self.u_max, self.u_max)
        self.e2, self.e1, self.u = self.e1, e.copy(), u
        return u.copy()


class MeasurementFilter:
    """First-order low-pass per DOF: y ← (1 − α)·y + α·measurement, once per tick."""

    def __init__(self, n_dof: int, alpha: float = 0.1):
        if not 0 < alpha <= 1:
            raise ValueError(f"filter alpha must be in (0, 1], got {alpha}")
        self.alpha = alpha
        self.y = np.zeros(n_dof)

    def reset(self, value: ArrayLike | None = None) -> None:
        self.y = np.zeros_like(self.y) if value is None else np.asarray(value, float).copy()

    def update(self, measurement: ArrayLike) -> Array:
        meas = np.asarray(measurement, dtype=np.float64)
        self.y = (1.0 - self.alpha) * self.y + self.alpha * meas
        return self.y.copy()
