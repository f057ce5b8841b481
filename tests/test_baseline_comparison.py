"""`--against`'s baseline under a stop signal: abandoned at once, and said so in one line."""

from __future__ import annotations

import os
import signal
from pathlib import Path

import pytest

from dqpid.baseline_comparison import (
    BaselineAbandoned,
    StepCount,
    abandoned,
    abandoned_line,
    compare_to_baseline,
)
from dqpid.cli_common import scenario_with_args
from dqpid.cli_run import run_against, stop_signals_abandon
from dqpid.inprocess import run_inprocess
from dqpid.plants.loop import StepResult

ROOT = Path(__file__).resolve().parents[1]


class SignalAt(StepCount):
    """Sends this process `signum` once step `at` has run."""

    def __init__(self, at: int, signum: int) -> None:
        super().__init__()
        self.at, self.signum = at, signum

    def stepped(self, step: int, res: StepResult) -> None:
        super().stepped(step, res)
        if self.steps == self.at:
            os.kill(os.getpid(), self.signum)


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_stop_signal_abandons_the_baseline_at_once(signum: int) -> None:
    sc = scenario_with_args(str(ROOT / "scenarios" / "husky-demo.toml"), None, 30, None)
    summary = run_inprocess(sc).summary
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    count = SignalAt(5, signum)
    with pytest.raises(BaselineAbandoned) as info, stop_signals_abandon():
        compare_to_baseline(summary, sc, "fixed-initial", count)
    assert info.value.signum == signum and count.steps == 5  # not one step more
    assert {s: signal.getsignal(s) for s in before} == before  # put back as they were


def test_without_a_signal_the_comparison_is_made_and_nothing_abandoned(tmp_path: Path) -> None:
    sc = scenario_with_args(str(ROOT / "scenarios" / "husky-demo.toml"), None, 10, None)
    summary = run_inprocess(sc).summary
    assert run_against(summary, sc, "fixed-initial", tmp_path) == 0
    assert summary["against"]["baseline"] == "fixed-initial"
    assert "against_abandoned" not in summary
    assert (tmp_path / "summary.json").is_file()  # the run's, written before the baseline ran


def test_the_abandoned_line_says_how_far_the_baseline_got(tmp_path: Path) -> None:
    count = StepCount()
    count.steps = 120
    info = abandoned("fixed-initial", signal.SIGINT, count, 300)
    assert abandoned_line(info, tmp_path, 130) == (
        f"dqpid run: --against fixed-initial abandoned by SIGINT after 120 of 300 steps; the "
        f"run completed and its results are kept in {tmp_path / 'summary.json'}, without the "
        f"comparison (exit code 130)")
    count.steps, count.prefix_steps = 0, 37
    line = abandoned_line(abandoned("fixed-autotune", signal.SIGTERM, count, 300), tmp_path, 143)
    assert "abandoned by SIGTERM in its autotune prefix (37 steps in);" in line
