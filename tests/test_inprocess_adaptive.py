"""`dqpid sim --baseline adaptive` end to end: the run's trace shows the gains it adapted."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from dqpid.analysis.compare import STANDARD_VARIANTS

ROOT = Path(__file__).parents[1]


def test_sim_with_the_adaptive_baseline_changes_its_gains(tmp_path: Path) -> None:
    out = tmp_path / "sim"
    done = subprocess.run(
        [sys.executable, "-m", "dqpid", "sim", "scenarios/husky-schedule.toml",
         "--baseline", "adaptive", "--steps", "100", "--quiet", "--out", str(out)],
        capture_output=True, text=True, timeout=120, cwd=ROOT, check=False)
    assert done.returncode == 0, done.stderr
    summary = json.loads((out / "summary.json").read_text())
    assert (summary["baseline"], summary["steps"]) == ("adaptive", 100)
    assert summary["metrics"]["iae"]["v_x"] > 0 and summary["metrics_raw"]["iae"]["w_z"] > 0
    with np.load(out / "trace.npz") as trace:
        gains = trace["gains"]
    prefix = summary["autotune"]["ticks"]  # the relay autotune it starts from, as fixed-autotune
    assert prefix == 800 and gains.shape == (prefix + 100 * 10, 4)  # the gains of every tick
    gains = gains[prefix:]
    assert np.all(gains[0] == summary["autotune"]["gains"])
    assert np.all((gains >= 0) & (gains <= 50.0))
    changes = np.flatnonzero(np.any(np.diff(gains, axis=0) != 0, axis=1)) + 1
    assert len(changes) > 0 and np.all(changes % 10 == 0)  # only at learning-step boundaries
    assert summary["agent"]["final_gains"] != summary["agent"]["initial_gains"]
    assert sum(summary["agent"]["retunes"]) > 0


def test_adaptive_is_in_the_standard_comparison() -> None:
    assert STANDARD_VARIANTS["adaptive"].baseline == "adaptive"
