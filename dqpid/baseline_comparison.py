"""A run's IAE beside a baseline's: the same scenario and seed in process, gains not learned.

`dqpid run --against fixed-initial` says in numbers what the learner bought: the whole-run
IAE (filtered, per DOF) of the run next to that of the same run with its initial gains held
fixed (`dqpid sim --baseline fixed-initial`: the same plant, noise stream and initial gains).
The baseline runs in process after the run, so it costs that run's in-process time (seconds).
For a fleet the run's numbers are plant0's (the in-process runner has one plant).
"""

from __future__ import annotations

from typing import Any

from dqpid.cli_common import dof_header
from dqpid.inprocess import Baseline, run_inprocess
from dqpid.schemas.scenario import Scenario


def compare_to_baseline(summary: dict[str, Any], scenario: Scenario,
                        baseline: Baseline) -> dict[str, Any]:
    """{"baseline", "iae", "baseline_iae", "ratio"} for a run's summary (filtered IAE)."""
    other = run_inprocess(scenario, baseline=baseline).summary["metrics"]["iae"]
    ours, dofs = summary["metrics"]["iae"], scenario.dofs
    return {"baseline": baseline, "iae": {d: ours[d] for d in dofs},
            "baseline_iae": {d: other[d] for d in dofs},
            "ratio": {d: ours[d] / other[d] if other[d] > 0 else None for d in dofs}}


def comparison_lines(cmp: dict[str, Any]) -> list[str]:
    """The comparison as a block under the run's summary."""
    name, dofs = cmp["baseline"], list(cmp["iae"])

    def row(label: str, vals: dict[str, float | None], spec: str, suffix: str = "") -> str:
        cells = [f"{'—':>10}" if vals[d] is None else f"{vals[d]:>{10 - len(suffix)}{spec}}{suffix}"
                 for d in dofs]
        return f"  {label:<17} " + "   ".join(cells)

    return [
        f"against {name} (the same scenario and seed in process, gains not learned):",
        dof_header(dofs),
        row("IAE this run", cmp["iae"], ".4f"),
        row(f"IAE {name}", cmp["baseline_iae"], ".4f"),
        row("ratio", cmp["ratio"], ".2f", "x"),
    ]
