"""`--against`'s baseline under a stop signal: abandoned at once, and said so in one line."""

from __future__ import annotations

import contextlib
import os
import signal
from pathlib import Path

import pytest

from dqpid.baseline_comparison import (
    BaselineAbandoned,
    BaselineWatch,
    abandoned,
    abandoned_line,
    compare_to_baseline,
)
from dqpid.cli_common import scenario_with_args
from dqpid.cli_run import run_against, stop_signals_abandon
from dqpid.inprocess import run_inprocess
from dqpid.plants.loop import StepResult

ROOT = Path(__file__).resolve().parents[1]


class SignalAt(BaselineWatch):
    """Sends this process `signum` once step `at` has run; `swallowed`: from inside code that
    swallows every exception, as importlib.metadata's `suppress(Exception)` does."""

    def __init__(self, at: int, signum: int, swallowed: bool = False) -> None:
        super().__init__()
        self.at, self.signum_to_send, self.swallowed = at, signum, swallowed

    def stepped(self, step: int, res: StepResult) -> None:
        super().stepped(step, res)
        if self.steps == self.at:
            with contextlib.suppress(Exception) if self.swallowed else contextlib.nullcontext():
                os.kill(os.getpid(), self.signum_to_send)


@pytest.mark.parametrize("swallowed", [False, True], ids=["raised", "swallowed"])
@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_stop_signal_abandons_the_baseline_at_once(signum: int, swallowed: bool) -> None:
    sc = scenario_with_args(str(ROOT / "scenarios" / "husky-demo.toml"), None, 30, None)
    summary = run_inprocess(sc).summary
    before = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    watch = SignalAt(5, signum, swallowed)
    with pytest.raises(BaselineAbandoned) as info, stop_signals_abandon(watch):
        compare_to_baseline(summary, sc, "fixed-initial", watch)
    # Raised in the handler, or (swallowed there) at the next step: not one step more.
    assert info.value.signum == watch.signum == signum and watch.steps == 5
    assert {s: signal.getsignal(s) for s in before} == before  # put back as they were


def test_without_a_signal_the_comparison_is_made_and_nothing_abandoned(tmp_path: Path) -> None:
    sc = scenario_with_args(str(ROOT / "scenarios" / "husky-demo.toml"), None, 10, None)
    summary = run_inprocess(sc).summary
    assert run_against(summary, sc, "fixed-initial", tmp_path) == 0
    assert summary["against"]["baseline"] == "fixed-initial"
    assert "against_abandoned" not in summary
    assert (tmp_path / "summary.json").is_file()  # the run's, written before the baseline ran


def test_the_abandoned_line_says_how_far_the_baseline_got(tmp_path: Path) -> None:
    count = BaselineWatch()
    count.steps = 120
    info = abandoned("fixed-initial", signal.SIGINT, count, 300)
    assert abandoned_line(info, tmp_path, 130) == (
        f"dqpid run: --against fixed-initial abandoned by SIGINT after 120 of 300 steps; the "
        f"run completed and its results are kept in {tmp_path / 'summary.json'}, without the "
        f"comparison (exit code 130)")
    count.steps, count.prefix_steps = 0, 37
    line = abandoned_line(abandoned("fixed-autotune", signal.SIGTERM, count, 300), tmp_path, 143)
    assert "abandoned by SIGTERM in its autotune prefix (37 steps in);" in line
