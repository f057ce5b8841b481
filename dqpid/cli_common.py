"""Shared pieces of the command line: loading a scenario with overrides, printing summaries."""

from __future__ import annotations

import json
import sys
from pathlib import Path
from typing import Any

from dqpid.schemas.scenario import Scenario, load_scenario, with_overrides


def scenario_with_args(
    path: str, seed: int | None, steps: int | None, preset: str | None
) -> Scenario:
    """Load a scenario file and apply the command-line overrides (validated again)."""
    scenario = load_scenario(path)
    return with_overrides(scenario, seed=seed, steps=steps, preset=preset)


def write_json(path: Path, data: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_suffix(path.suffix + ".tmp")
    tmp.write_text(json.dumps(data, indent=2, allow_nan=False, default=_jsonable) + "\n")
    tmp.replace(path)


def _jsonable(obj: Any) -> Any:
    if hasattr(obj, "tolist"):
        return obj.tolist()
    raise TypeError(f"not JSON serialisable: {type(obj).__name__}")


def format_summary(summary: dict[str, Any]) -> str:
    """A short human-readable block: the numbers a user looks at first."""
    m, raw, agent = summary["metrics"], summary["metrics_raw"], summary.get("agent", {})
    lines = [
        f"scenario {summary['scenario']}  seed {summary['seed']}  steps {summary['steps']}  "
        f"preset {summary.get('preset')}  baseline {summary.get('baseline') or '-'}",
        f"sim time {summary['sim_time_s']:.0f} s in {summary['wall_time_s']:.2f} s wall "
        f"({summary['sim_time_s'] / max(summary['wall_time_s'], 1e-9):.0f}x real time)",
        "                    v_x [m/s]   w_z [rad/s]",
    ]
    for label, key, src in (
        ("RMSE (filtered)", "rmse", m),
        ("RMSE last 25 %", "rmse_final", m),
        ("IAE (filtered)", "iae", m),
        ("IAE (raw)", "iae", raw),
        ("settling [s]", "settling_time_s", m),
        ("overshoot [frac]", "overshoot", m),
    ):
        lines.append(f"  {label:<17} {src[key]['v_x']:>10.4f}   {src[key]['w_z']:>10.4f}")
    if agent.get("final_gains") is not None:
        gains = ", ".join(f"{g:.3f}" for g in agent["final_gains"])
        lines.append(f"  final gains       [{gains}]")
    if "max_depth" in agent and summary.get("baseline") is None:
        lines.append(
            f"  max depth {agent['max_depth']}  tables {agent.get('tables')}  "
            f"centroids {agent.get('centroids')}"
        )
    if "reward_first_quarter" in agent:
        lines.append(
            f"  mean reward first/last quarter {agent['reward_first_quarter']:.3f} / "
            f"{agent['reward_last_quarter']:.3f}"
        )
    return "\n".join(lines)


def fail(message: str, code: int = 2) -> int:
    print(f"dqpid: {message}", file=sys.stderr)
    return code
