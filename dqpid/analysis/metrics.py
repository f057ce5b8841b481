"""Tracking metrics of a run, computed from per-tick arrays (the same code for every source).

Inputs are the control-tick samples of one run: the set point in force and a measurement per
DOF, with the DOFs' names (the scenario's `plant.dofs`, which a recording's scenario holds).
`dqpid sim` feeds them from memory, `dqpid report` from the MCAP file alone, so both give
the same numbers. Definitions (per DOF, units of the DOF):
- RMSE and mean Euclidean distance over every tick (the original prints RMSE as "mse");
- IAE = Σ|e|·T over every tick;
- segments: maximal runs of ticks with one set point; per segment IAE, RMSE, settling time
  (python-control's `step_info` convention: the time, from the set-point change, of the first
  sample after the last one with |e| ≥ band, band = max(band_rel·|ref|, band_abs); the samples
  are the error at the change, then each tick's end) and overshoot
  (largest excursion past the new set point, as a fraction of the set-point step from the
  previous segment's set point, 0 before the first). A segment starts when either DOF's set
  point changes, so a DOF whose own set point did not change there has no step (`stepped`
  false): its settling time and overshoot are None;
- whole-run settling time: mean over the segments where that DOF stepped, an unsettled one
  counting as its length; `settled_fraction` the share of those that settled;
- whole-run overshoot: mean over the segments where that DOF stepped (None if it never did);
- Mahalanobis: the original's figure, reported for comparison only (always ≤ √2);
- phases: the intervals between the plant changes (`[plant] changes`) the run reached, with
  IAE and RMSE per DOF over each. A change applies at the first tick whose start time reaches
  its t_s (within `CHANGE_DUE_EPS_S`, as the plant applies it), so a phase boundary is that
  tick's start: the phase before it ends with the tick before, the one after begins with that
  tick (t0_s = the tick's start, t1_s = the end of the phase's last tick = the next t0_s). The
  first phase starts with the run, the last ends at its end (the last tick's end). A change at
  or before the first tick's start makes no boundary (the whole run has it), nor does one no
  tick reached (at or after the run's end), and changes due at the same tick make one. Without
  a change in the run there is one phase, whose IAE and RMSE are the whole-run ones, exactly.
"""

from __future__ import annotations

from collections.abc import Sequence
from itertools import pairwise
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dqpid.schemas.plant import CHANGE_DUE_EPS_S, DEFAULT_DOFS

Array = NDArray[np.float64]
DOF_NAMES: tuple[str, ...] = DEFAULT_DOFS  # a scenario that names no DOFs tunes these


def gain_names(count: int, gain_param: str = "ki", dofs: Sequence[str] = DOF_NAMES) -> list[str]:
    """Names of a gain vector's entries, in its order: (k_p, k_i[, k_d]) per DOF of `dofs`;
    (k_p, T_i) under gain_param "ti" (the integral time)."""
    per = count // len(dofs)
    kinds = ("k_p", "T_i" if gain_param == "ti" else "k_i", "k_d")[:per]
    return [f"{k}[{d}]" for d in dofs for k in kinds]


def learner_names(count: int, dofs: Sequence[str] = DOF_NAMES) -> list[str]:
    """What each of `count` sub-learners tunes: one per DOF (its name), or one joint learner
    ("both DOFs", "every DOF"); their indices when the count is neither."""
    if count == len(dofs):
        return list(dofs)
    if count == 1:
        return ["both DOFs" if len(dofs) == 2 else "every DOF"]
    return [str(i) for i in range(count)]


def segment_bounds(ref: Array) -> list[tuple[int, int]]:
    """[start, end) tick ranges over which the set point is constant."""
    n = len(ref)
    if n == 0:
        return []
    change = np.flatnonzero(np.any(np.diff(ref, axis=0) != 0, axis=1)) + 1
    edges = [0, *change.tolist(), n]
    return list(pairwise(edges))


def phase_bounds(t_s: Array, dt_s: float, change_t_s: Sequence[float]) -> list[tuple[int, int]]:
    """[start, end) tick ranges between the plant changes at `change_t_s` that the run reached.

    `t_s` holds each tick's end, in order; a change at t starts a phase at the first tick whose
    start (t_s − dt_s) reaches t (see the module docstring).
    """
    n = len(t_s)
    if n == 0:
        return []
    starts = np.asarray(t_s, float) - dt_s
    cuts = {int(np.searchsorted(starts, t - CHANGE_DUE_EPS_S, side="left")) for t in change_t_s}
    edges = [0, *sorted(c for c in cuts if 0 < c < n), n]
    return list(pairwise(edges))


def _phase_metrics(
    t_s: Array, e: Array, dt_s: float, change_t_s: Sequence[float], dofs: Sequence[str]
) -> list[dict[str, Any]]:
    bounds = phase_bounds(t_s, dt_s, change_t_s)
    # Boundary times from tick starts, the last from the run's last tick end, rounded as the
    # segments' starts are, so one phase's t1_s is the next one's t0_s.
    t0 = [round(float(t_s[a]) - dt_s, 9) for a, _ in bounds]
    t1 = [*t0[1:], round(float(t_s[-1]), 9)]
    return [{"t0_s": start, "t1_s": end,
             # the whole-run expressions on a slice: one phase gives the whole-run numbers
             "iae": _per_dof(np.sum(np.abs(e[a:b]), axis=0) * dt_s, dofs),
             "rmse": _per_dof(np.sqrt(np.mean(e[a:b] ** 2, axis=0)), dofs)}
            for (a, b), start, end in zip(bounds, t0, t1, strict=True)]


def settling_time(err: Array, band: float, dt_s: float) -> float | None:
    """python-control's `step_info` settling time: the time of the first sample after the last
    one outside the band (|e| >= band), with err[0] at the step (t = 0) and err[k] at k·dt_s;
    None if the last sample is outside, 0.0 if none is."""
    outside = np.flatnonzero(np.abs(err) >= band)
    if len(outside) == 0:
        return 0.0
    settled = int(outside[-1]) + 1
    return None if settled == len(err) else settled * dt_s


STEP_EPS = 1e-9  # a set-point change smaller than this is no step


def overshoot(y: Array, ref: float, ref_before: float) -> float | None:
    """Excursion past ref in the direction of the set-point step, as a fraction of
    |ref − ref_before|; None without a step (the measurement's noise is no overshoot)."""
    step = ref - ref_before
    if abs(step) < STEP_EPS:
        return None
    past = np.max(np.sign(step) * (y - ref))
    return float(max(0.0, past) / abs(step))


def _segment_metrics(
    t_s: Array, ref: Array, y: Array, dt_s: float, band_rel: float, band_abs: float,
    dofs: Sequence[str],
) -> list[dict[str, Any]]:
    out: list[dict[str, Any]] = []
    for a, b in segment_bounds(ref):
        # t_s is each tick's end; the set point changed at the start of tick a.
        seg: dict[str, Any] = {"t_start_s": round(float(t_s[a]) - dt_s, 9),
                               "duration_s": (b - a) * dt_s}
        for d, name in enumerate(dofs):
            e = ref[a:b, d] - y[a:b, d]
            band = max(band_rel * abs(float(ref[a, d])), band_abs)
            ref0 = float(ref[a - 1, d]) if a > 0 else 0.0  # a run starts at rest
            stepped = abs(float(ref[a, d]) - ref0) >= STEP_EPS
            # The error at the step itself (the previous tick's measurement; 0 at rest), then
            # the segment's ticks: the sample times step_info expects, from t = 0.
            e_step = float(ref[a, d]) - (float(y[a - 1, d]) if a > 0 else 0.0)
            seg[name] = {
                "ref": float(ref[a, d]),
                "iae": float(np.sum(np.abs(e)) * dt_s),
                "rmse": float(np.sqrt(np.mean(e**2))),
                "stepped": stepped,
                "settling_time_s": (settling_time(np.concatenate(([e_step], e)), band, dt_s)
                                    if stepped else None),
                "overshoot": overshoot(y[a:b, d], float(ref[a, d]), ref0),
            }
        out.append(seg)
    return out


def mahalanobis_mean(err: Array) -> float:
    """The original's figure: mean √(dᵀC⁻¹d) with C built from the errors themselves."""
    if len(err) < 3:
        return float("nan")
    cov = err.T @ err / (len(err) - 1)
    inv = np.linalg.pinv(cov)
    md2 = np.einsum("ij,jk,ik->i", err, inv, err)
    return float(np.mean(np.sqrt(np.maximum(md2, 0.0))))


def tracking_metrics(
    t_s: Array,
    ref: Array,
    y: Array,
    dt_s: float,
    band_rel: float = 0.05,
    band_abs: float = 0.02,
    change_t_s: Sequence[float] = (),
    dofs: Sequence[str] = DOF_NAMES,
) -> dict[str, Any]:
    """All tracking metrics of one signal against its set point (see module docstring);
    `change_t_s` are the times of the scenario's plant changes, which split it into phases;
    `dofs` names the columns of `ref` and `y`."""
    t_s, ref, y = np.asarray(t_s, float), np.asarray(ref, float), np.asarray(y, float)
    if len(t_s) == 0:
        raise ValueError("no control ticks to compute metrics on")
    if ref.shape[1:] != (len(dofs),) or y.shape != ref.shape:
        raise ValueError(f"expected one column per DOF ({', '.join(dofs)}), got set points "
                         f"{ref.shape} and measurements {y.shape}")
    e = ref - y
    n_final = max(1, len(e) // 4)
    segments = _segment_metrics(t_s, ref, y, dt_s, band_rel, band_abs, dofs)
    metrics: dict[str, Any] = {
        "rmse": _per_dof(np.sqrt(np.mean(e**2, axis=0)), dofs),
        "rmse_final": _per_dof(np.sqrt(np.mean(e[-n_final:] ** 2, axis=0)), dofs),
        "iae": _per_dof(np.sum(np.abs(e), axis=0) * dt_s, dofs),
        "iae_final": _per_dof(np.sum(np.abs(e[-n_final:]), axis=0) * dt_s, dofs),
        "mean_euclidean": float(np.mean(np.linalg.norm(e, axis=1))),
        "settling_time_s": {},
        "settled_fraction": {},
        "overshoot": {},
        "segments": segments,
        "phases": _phase_metrics(t_s, e, dt_s, change_t_s, dofs),
        "mahalanobis_original": mahalanobis_mean(e),
    }
    for name in dofs:
        steps = [s for s in segments if s[name]["stepped"]]
        times = [s[name]["settling_time_s"] for s in steps]
        filled = [t if t is not None else s["duration_s"] for t, s in zip(times, steps,
                                                                           strict=True)]
        metrics["settling_time_s"][name] = float(np.mean(filled)) if steps else None
        metrics["settled_fraction"][name] = (sum(t is not None for t in times) / len(times)
                                             if steps else None)
        stepped = [s[name]["overshoot"] for s in segments if s[name]["overshoot"] is not None]
        metrics["overshoot"][name] = float(np.mean(stepped)) if stepped else None
    return metrics


def _per_dof(values: Array, dofs: Sequence[str]) -> dict[str, float]:
    return {name: float(v) for name, v in zip(dofs, values, strict=True)}


def depth_reached_times(t_s: Array, depth: Array) -> dict[str, float]:
    """Simulated time at which each depth was first reached (keys are depths as strings)."""
    out: dict[str, float] = {}
    for d in range(1, int(np.max(depth)) + 1 if len(depth) else 1):
        hit = np.flatnonzero(depth >= d)
        if len(hit):
            out[str(d)] = float(t_s[hit[0]])
    return out
