"""What the Dask sweep tests share: the sweep, the local reference and the comparison.

A sweep's figures must not depend on where its runs ran: compare.json of a cluster sweep
equals the local one's except each run's own wall time.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from dqpid.cli import main as dqpid_main
from dqpid.schemas.scenario import load_scenario

REPO = Path(__file__).resolve().parents[2]
SCENARIO = REPO / "scenarios" / "husky.toml"
# Six runs: a learner and a fixed baseline, three seeds, a few steps each.
SWEEP = ["--seeds", "3", "--steps", "6", "--variants", "recommended,fixed-initial"]
RUNS = 6


def compare_args(out: Path, *extra: str) -> list[str]:
    return ["compare", str(SCENARIO), *SWEEP, "--out", str(out), *extra]


def local_compare(out: Path) -> dict[str, Any]:
    """compare.json of the sweep in this process (one worker: no pool at all)."""
    assert dqpid_main(compare_args(out, "--workers", "1")) == 0
    return read_compare(out)


def read_compare(out: Path) -> dict[str, Any]:
    data: dict[str, Any] = json.loads((out / "compare.json").read_text())
    return data


def without_wall_times(data: dict[str, Any]) -> dict[str, Any]:
    """compare.json without what may differ between two sweeps: each run's wall time."""
    runs = {name: [{k: v for k, v in run.items() if k != "wall_time_s"} for run in summaries]
            for name, summaries in data["runs"].items()}
    return {**data, "runs": runs}


def assert_same_figures(got: dict[str, Any], want: dict[str, Any]) -> None:
    assert got["aggregate"] == want["aggregate"]
    assert without_wall_times(got) == without_wall_times(want)
    seeds = [run["seed"] for run in got["runs"]["recommended"]]
    assert seeds == [1, 2, 3]
    assert load_scenario(SCENARIO).name == got["scenario"]
