"""Per-tick and per-step arrays of one run, and the summary computed from them.

A `RunTrace` is what every analysis needs: the in-process runner fills it from memory, the
report fills it from an MCAP file. `summarize` turns it into the `summary.json` dictionary, so
`dqpid sim`, `dqpid run` and `dqpid report` compute their metrics with the same code.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from dqpid.analysis.metrics import (
    DOF_NAMES,
    depth_reached_times,
    gain_names,
    tracking_metrics,
)
from dqpid.schemas.scenario import Scenario

Array = NDArray[np.float64]

TICK_FIELDS = ("t_s", "ref", "y_raw", "y_filt", "u", "pose", "gains", "depth")
STEP_FIELDS = ("step_t_s", "reward", "epsilon", "max_depth", "tables", "centroids")


@dataclass
class RunTrace:
    """Column arrays of a run; append with `add_ticks`/`add_step`, then `freeze`."""

    ticks: dict[str, list[Array]] = field(default_factory=lambda: {k: [] for k in TICK_FIELDS})
    steps: dict[str, list[Any]] = field(default_factory=lambda: {k: [] for k in STEP_FIELDS})

    def add_ticks(self, **cols: Array) -> None:
        for key in TICK_FIELDS:
            self.ticks[key].append(np.asarray(cols[key], dtype=np.float64))

    def add_step(self, **vals: Any) -> None:
        for key in STEP_FIELDS:
            self.steps[key].append(vals[key])

    def arrays(self) -> dict[str, Array]:
        out: dict[str, Array] = {}
        for key, chunks in self.ticks.items():
            out[key] = np.concatenate(chunks) if chunks else np.zeros((0,))
        for key, vals in self.steps.items():
            out[key] = np.asarray(vals, dtype=np.float64)
        return out

    def save(self, path: Path) -> None:
        np.savez_compressed(path, allow_pickle=False, **self.arrays())


def summarize(
    arrays: dict[str, Array],
    *,
    dt_s: float,
    band_rel: float,
    band_abs: float,
    header: dict[str, Any],
    agent: dict[str, Any] | None = None,
    autotune: dict[str, Any] | None = None,
    change_t_s: Sequence[float] = (),
    dofs: Sequence[str] = DOF_NAMES,
    gain_param: str = "ki",
) -> dict[str, Any]:
    """The summary dictionary: run header, metrics per DOF (`dofs`, the columns of the per-DOF
    arrays) on filtered and raw signal (split into phases at the plant changes `change_t_s`, in
    simulated time), agent facts (the gains named for `gain_param`).

    `autotune` (`{t1_s, ticks, gains}`: the run began with that many ticks of relay
    autotune): said in the summary; the metrics count those ticks, and the initial gains are
    those of the first tick after them.
    """
    t_s, ref = arrays["t_s"], arrays["ref"]
    summary: dict[str, Any] = dict(header)
    summary["sim_time_s"] = float(len(t_s) * dt_s)
    for key, y in (("metrics", arrays["y_filt"]), ("metrics_raw", arrays["y_raw"])):
        summary[key] = tracking_metrics(t_s, ref, y, dt_s, band_rel, band_abs, change_t_s, dofs)
    gains = arrays["gains"]
    depth = arrays["depth"]
    info: dict[str, Any] = dict(agent or {})
    first = int(autotune["ticks"]) if autotune is not None else 0
    if autotune is not None:
        summary["autotune"] = dict(autotune)
    if len(gains) > first:
        info.setdefault("initial_gains", gains[first].tolist())
        info.setdefault("final_gains", gains[-1].tolist())
        info["gain_travel"] = (gains[-1] - gains[first]).tolist()
        # the order of the three lists above
        info["gain_names"] = gain_names(gains.shape[1], gain_param, dofs)
    if len(depth):
        info.setdefault("max_depth", int(np.max(depth)))
        info["depth_reached_s"] = depth_reached_times(t_s, depth)
    reward = arrays.get("reward")
    if reward is not None and len(reward):
        r = reward.reshape(len(reward), -1).mean(axis=1)
        q = max(1, len(r) // 4)
        info["reward_first_quarter"] = float(np.mean(r[:q]))
        info["reward_last_quarter"] = float(np.mean(r[-q:]))
    summary["agent"] = info
    return summary


def summarize_run(
    scenario: Scenario,
    arrays: dict[str, Array],
    *,
    baseline: str | None,
    wall_time_s: float,
    version: str,
    agent: dict[str, Any] | None = None,
    autotune: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """`summarize` with the run header and the scenario's tick period, settling band and plant
    changes."""
    header = {
        "scenario": scenario.name,
        "seed": scenario.seed,
        "steps": scenario.steps,
        "preset": scenario.preset,
        "baseline": baseline,
        "wall_time_s": wall_time_s,
        "version": version,
    }
    return summarize(
        arrays,
        dt_s=scenario.timing.control_dt_s,
        band_rel=scenario.agent.band_rel,
        band_abs=scenario.agent.band_abs,
        header=header,
        agent=agent,
        autotune=autotune,
        # Learning time, which the changes' t_s count in, starts after an autotune prefix.
        change_t_s=[c.t_s + (autotune["t1_s"] if autotune else 0.0)
                    for c in scenario.plant.changes],
        dofs=scenario.dofs,
        gain_param=scenario.agent.gain_param,
    )


def no_harm_info(reverts: Sequence[int], promotions: Sequence[int], restores: Sequence[int],
                 changes: Sequence[int], incumbent: Sequence[float]) -> dict[str, list[Any]]:
    """The summary's `agent.no_harm`: the guard's counts per sub-learner and its incumbent
    gains (the same from `dqpid sim` and from a recording's last AgentStatus)."""
    return {"reverts": list(reverts), "promotions": list(promotions),
            "restores": list(restores), "changes": list(changes),
            "incumbent": [float(g) for g in incumbent]}
