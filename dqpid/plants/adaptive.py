"""A model-based adaptive PI tuner: recursive least squares per DOF, gains by the SIMC rule.

This is the baseline a flight stack would ship (PX4's attitude autotune identifies a low-order
model online and designs its gains from it): no learning, only identification and a published
design rule. It sees only what the loop records each tick, per DOF: the filtered measurement y
(what the PID closes its loop on) and the PID output u. It knows nothing of the simulator.

Model, per DOF, from the PID output to the filtered measurement (first order, one extra input
lag, an offset for gravity, friction and the set point's operating point):

    y[k+1] = a·y[k] + b1·u[k] + b2·u[k-1] + c

identified by RLS with forgetting factor λ. As a first-order-plus-delay model K·e^(-θs)/(τs + 1):
τ = −T/ln a, K = (b1 + b2)/(1 − a), and θ = T/2 (the zero-order hold) + T·b2/(b1 + b2) (the
mean lag of the input's two taps, a first-moment match). τ/K = T·(1 − a)/(−ln a)/(b1 + b2)
stays finite as a → 1, so the integrating case (K/τ the slope) needs no special branch.

Design: SIMC PI (S. Skogestad, "Simple analytic rules for model reduction and PID controller
tuning", J. Process Control 13 (2003) 291–309, eq. (13)–(14)), in the loop's parallel form
u = kp·e + ki·∫e:

    kp = (1/K)·τ/(τc + θ),  τI = min(τ, 4·(τc + θ)),  ki = kp/τI,   with τc = max(θ, τc_min)

(τc = θ is SIMC's "tight control" choice; the floor keeps a near-zero θ estimate from asking
for a near-infinite gain).

Safeguards, checked at every learning-step boundary (the only time gains change, as for the
learner): the last `window_ticks` must excite the loop (std of u ≥ a fraction of u_max) and the
model must predict them (fit = 1 − rms(one-step error)/std(y) ≥ `min_fit`); the estimate must
lie in bounds (0 < a ≤ a_max, b1 + b2 > 0, since a PI with gains ≥ 0 assumes a positive plant
gain). Otherwise the gains are kept. A new design becomes the target only when it differs from
the current target by more than `retune_rel` (the model moved); the held gains approach the
target by at most `rate` of their value (or `min_step`) per learning step, and stay in
[0, gain_max]. RLS covariance windup (no excitation with forgetting) is bounded by skipping the
forgetting while trace(P) exceeds `p_trace_max`. With the "pid" gain form kd is held at its
initial value (the design is a PI).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

Array = NDArray[np.float64]
N_PARAMS = 4  # a, b1, b2, c


@dataclass(frozen=True)
class AdaptiveSettings:
    """Knobs of the adaptive tuner (one line each; times in seconds, rates per learning step)."""

    forgetting: float = 0.995  # RLS forgetting factor per tick (memory ≈ 1/(1 − λ) ticks)
    p0: float = 100.0  # initial RLS covariance, times the identity
    p_trace_max: float = 1e4  # above this trace(P) the forgetting is skipped (no windup)
    window_ticks: int = 50  # ticks over which excitation and fit are judged
    min_u_std: float = 0.01  # excitation: std of u over the window ≥ this × u_max
    min_fit: float = 0.6  # quality: 1 − rms(prediction error) / std(y) over the window
    a_max: float = 1.02  # bound on the identified pole (slightly unstable allowed: integrators)
    theta_max_s: float = 2.0  # bound on the effective delay θ
    tau_c_min_s: float = 0.1  # floor of the SIMC closed-loop time constant τc
    retune_rel: float = 0.1  # a design this far (relative, any gain) from the target retargets
    rate: float = 0.2  # per learning step a gain moves at most this fraction of itself ...
    min_step: float = 0.05  # ... or this absolute amount, whichever is larger
    warmup_ticks: int = 100  # no design before this many ticks of data


@dataclass(frozen=True)
class FirstOrderModel:
    """K·e^(−θs)/(τs + 1) of one DOF; tau_over_k is τ/K (finite also for an integrator)."""

    gain: float  # K, measurement units per command unit (inf for an integrator)
    tau_s: float  # τ (inf for an integrator)
    theta_s: float  # θ, effective delay
    tau_over_k: float  # τ/K, command units × s per measurement unit


class Rls:
    """Recursive least squares with exponential forgetting for y = φ·θ + noise."""

    def __init__(self, n: int, forgetting: float, p0: float, p_trace_max: float) -> None:
        if not 0.0 < forgetting <= 1.0:
            raise ValueError(f"forgetting must be in (0, 1], got {forgetting}")
        self.forgetting = forgetting
        self.p_trace_max = p_trace_max
        self.theta = np.zeros(n)
        self.p = np.eye(n) * p0

    def update(self, phi: Array, y: float) -> float:
        """One sample in; returns the a-priori prediction error y − φ·θ."""
        p_phi = self.p @ phi
        error = float(y - phi @ self.theta)
        lam = self.forgetting if np.trace(self.p) < self.p_trace_max else 1.0
        gain = p_phi / (lam + phi @ p_phi)
        self.theta = self.theta + gain * error
        self.p = (self.p - np.outer(gain, p_phi)) / lam
        self.p = 0.5 * (self.p + self.p.T)  # keep it symmetric against round-off
        return error


def first_order_model(theta: ArrayLike, dt_s: float, theta_max_s: float = math.inf
                      ) -> FirstOrderModel:
    """The FOPDT reading of (a, b1, b2, c); the caller checks a > 0 and b1 + b2 > 0."""
    a, b1, b2 = (float(v) for v in np.asarray(theta, dtype=np.float64)[:3])
    b = b1 + b2
    ratio = 1.0 if abs(a - 1.0) < 1e-9 else (1.0 - a) / -math.log(a)  # → 1 as a → 1
    tau = -dt_s / math.log(a) if a < 1.0 else math.inf
    gain = b / (1.0 - a) if a < 1.0 else math.inf
    delay = min(max(0.5 * dt_s + dt_s * b2 / b, 0.5 * dt_s), theta_max_s)
    return FirstOrderModel(gain=gain, tau_s=tau, theta_s=delay, tau_over_k=dt_s * ratio / b)


def simc_pi(model: FirstOrderModel, tau_c_s: float) -> tuple[float, float]:
    """(kp, ki) of the SIMC PI rule (Skogestad 2003) for the model and closed-loop τc."""
    total = tau_c_s + model.theta_s
    kp = model.tau_over_k / total
    tau_i = min(model.tau_s, 4.0 * total)
    return kp, kp / tau_i


class AdaptivePiTuner:
    """Per-DOF RLS model and SIMC design; `observe` each learning step's ticks, then `retune`.

    gains: flat per DOF (kp, ki[, kd]) as the loop takes them; the initial ones (e.g. the
    relay autotune's) are held until a trustworthy model says otherwise.
    """

    def __init__(self, initial_gains: ArrayLike, *, n_dof: int, dt_s: float, u_max: ArrayLike,
                 gain_max: float, settings: AdaptiveSettings | None = None) -> None:
        self.settings = settings or AdaptiveSettings()
        self.n_dof, self.dt_s, self.gain_max = n_dof, dt_s, gain_max
        self.u_max = np.broadcast_to(np.asarray(u_max, dtype=np.float64), (n_dof,)).copy()
        self.gains = np.clip(np.asarray(initial_gains, dtype=np.float64), 0.0, gain_max)
        self.per_dof = len(self.gains) // n_dof
        if self.per_dof not in (2, 3) or len(self.gains) != n_dof * self.per_dof:
            raise ValueError(f"expected {n_dof} × (kp, ki[, kd]) gains, got {self.gains.shape}")
        self.target = self.gains.copy()
        s = self.settings
        self.rls = [Rls(N_PARAMS, s.forgetting, s.p0, s.p_trace_max) for _ in range(n_dof)]
        self.models: list[FirstOrderModel | None] = [None] * n_dof
        self.retunes = np.zeros(n_dof, dtype=np.int64)  # times a new target was set, per DOF
        self.ticks = 0
        self._y = np.zeros(n_dof)
        self._u_prev = np.zeros(n_dof)
        self._window: list[tuple[Array, Array, Array]] = []  # (y, u, prediction error) per tick

    def start(self, y0: ArrayLike) -> None:
        """The filtered measurement before the first tick (the loop's reset observation)."""
        self._y = np.asarray(y0, dtype=np.float64).copy()

    def observe(self, y_filt: ArrayLike, u: ArrayLike) -> None:
        """One learning step's ticks: u[k] the PID output of tick k, y_filt[k] the filtered
        measurement after it (rows are ticks, columns DOFs)."""
        ys, us = np.atleast_2d(np.asarray(y_filt, float)), np.atleast_2d(np.asarray(u, float))
        for y_next, u_k in zip(ys, us, strict=True):
            err = np.array([rls.update(np.array([self._y[d], u_k[d], self._u_prev[d], 1.0]),
                                       float(y_next[d])) for d, rls in enumerate(self.rls)])
            self._window.append((y_next, u_k, err))
            self._y, self._u_prev = y_next.copy(), u_k.copy()
            self.ticks += 1
        del self._window[:-self.settings.window_ticks]

    def retune(self) -> Array:
        """The gains for the next learning step (the current ones when nothing is trusted)."""
        for d in range(self.n_dof):
            design = self._design(d)
            if design is not None:
                sl = slice(d * self.per_dof, d * self.per_dof + 2)
                if np.any(np.abs(design - self.target[sl])
                          > self.settings.retune_rel * np.maximum(self.target[sl], 1e-9)):
                    self.target[sl] = design
                    self.retunes[d] += 1
        s = self.settings
        step = np.maximum(s.rate * self.gains, s.min_step)
        self.gains = np.clip(np.clip(self.target, self.gains - step, self.gains + step),
                             0.0, self.gain_max)
        return self.gains.copy()

    def excitation(self) -> tuple[Array, Array]:
        """(std of u / u_max, fit) per DOF over the window."""
        ys, us, errs = (np.array([w[i] for w in self._window]) for i in range(3))
        y_std = np.maximum(ys.std(axis=0), 1e-12)
        fit = 1.0 - np.sqrt(np.mean(errs**2, axis=0)) / y_std
        return us.std(axis=0) / self.u_max, fit

    def _design(self, d: int) -> Array | None:
        """SIMC (kp, ki) of DOF d from its current estimate, or None if it is not trusted."""
        s = self.settings
        if self.ticks < s.warmup_ticks or len(self._window) < s.window_ticks:
            return None
        u_std, fit = self.excitation()
        a, b1, b2, _ = self.rls[d].theta
        if u_std[d] < s.min_u_std or fit[d] < s.min_fit or not 0.0 < a <= s.a_max or b1 + b2 <= 0:
            return None
        model = first_order_model(self.rls[d].theta, self.dt_s, s.theta_max_s)
        self.models[d] = model
        kp, ki = simc_pi(model, max(model.theta_s, s.tau_c_min_s))
        design = np.array([kp, ki])
        return design if np.all(np.isfinite(design)) else None
