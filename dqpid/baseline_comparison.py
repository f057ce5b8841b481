"""A run's IAE beside a baseline's: the same scenario and seed in process, gains not learned.

`dqpid run --against fixed-initial` says in numbers what the learner bought: the whole-run
IAE (filtered, per DOF) of the run next to that of the same run with its initial gains held
fixed (`dqpid sim --baseline fixed-initial`: the same plant, noise stream and initial gains).
The baseline runs in process after the run, so it costs that run's in-process time (seconds).
For a fleet the run's numbers are plant0's (the in-process runner has one plant). A stop signal
while it runs abandons it (`BaselineAbandoned`): the run's own results stand without it.

Like with like where it can: fixed-initial holds the gains the learner started from (its
random draw, the scenario's list, or, with `initial_gains = "autotune"`, the same relay
experiment's gains). Where one side ran the 80 s relay prefix and the other did not (a random
start against fixed-autotune or adaptive, or the other way round), each IAE covers its own
prefix too, and the block says so under the ratio.
"""

from __future__ import annotations

import signal
from pathlib import Path
from typing import Any

from dqpid.cli_common import dof_header, iae_unit
from dqpid.core.observation import StepObservation
from dqpid.errors import DQPIDError
from dqpid.inprocess import Baseline, RunObserver, run_inprocess
from dqpid.learning.ports import NoOutbox
from dqpid.plants.loop import StepResult
from dqpid.schemas.scenario import Scenario


class BaselineAbandoned(DQPIDError):
    """A stop signal (SIGINT, SIGTERM) came while the baseline ran."""

    def __init__(self, signum: int) -> None:
        super().__init__(f"the baseline was abandoned by {signal.Signals(signum).name}")
        self.signum = signum


class BaselineWatch(NoOutbox):
    """How far the baseline got (steps of its autotune prefix, then learning steps), and the
    stop: once `signum` is set (by a signal handler), the next step raises BaselineAbandoned.

    The handler raises at once as well; this catches the case where that exception landed in
    code that swallows every exception (importlib.metadata, which the tuning cache's key
    calls, has `suppress(Exception)` around a listdir), so a signal is never lost."""

    def __init__(self) -> None:
        self.prefix_steps = self.steps = 0
        self.signum: int | None = None

    def check(self) -> None:
        if self.signum is not None:
            raise BaselineAbandoned(self.signum)

    def autotuned(self, res: StepResult) -> None:
        self.check()
        self.prefix_steps += 1

    def started(self, obs: StepObservation, autotune_gains: tuple[float, ...]) -> None:
        self.check()

    def stepped(self, step: int, res: StepResult) -> None:
        self.check()
        self.steps = step + 1


def abandoned(baseline: Baseline, signum: int, count: BaselineWatch,
              steps: int) -> dict[str, Any]:
    """The summary's `against_abandoned`: which baseline, the signal, how far it got."""
    return {"baseline": baseline, "signal": signal.Signals(signum).name,
            "steps_done": count.steps, "steps": steps, "prefix_steps_done": count.prefix_steps}


def abandoned_line(info: dict[str, Any], out: Path, code: int) -> str:
    """The one line `dqpid run` ends with when its baseline was abandoned."""
    where = (f"after {info['steps_done']} of {info['steps']} steps"
             if info["steps_done"] or not info.get("prefix_steps_done")
             else f"in its autotune prefix ({info['prefix_steps_done']} steps in)")
    return (f"dqpid run: --against {info['baseline']} abandoned by {info['signal']} {where}; "
            f"the run completed and its results are kept in {out / 'summary.json'}, without "
            f"the comparison (exit code {code})")


def compare_to_baseline(summary: dict[str, Any], scenario: Scenario,
                        baseline: Baseline, observer: RunObserver | None = None
                        ) -> dict[str, Any]:
    """{"baseline", "iae", "baseline_iae", "ratio"} for a run's summary (filtered IAE);
    `observer` sees the baseline's steps (e.g. a BaselineWatch)."""
    theirs = run_inprocess(scenario, baseline=baseline, observer=observer).summary
    other = theirs["metrics"]["iae"]
    ours, dofs = summary["metrics"]["iae"], scenario.dofs
    return {"baseline": baseline, "iae": {d: ours[d] for d in dofs},
            "baseline_iae": {d: other[d] for d in dofs},
            "ratio": {d: ours[d] / other[d] if other[d] > 0 else None for d in dofs},
            "prefix_s": _prefix_s(summary), "baseline_prefix_s": _prefix_s(theirs)}


def _prefix_s(summary: dict[str, Any]) -> float:
    """Simulated seconds of the run's autotune prefix (0: it had none)."""
    autotune = summary.get("autotune")
    return float(autotune["t1_s"]) if autotune else 0.0


def comparison_lines(cmp: dict[str, Any]) -> list[str]:
    """The comparison as a block under the run's summary."""
    name, dofs = cmp["baseline"], list(cmp["iae"])

    def row(label: str, vals: dict[str, float | None], spec: str, suffix: str = "") -> str:
        cells = [f"{'—':>10}" if vals[d] is None else f"{vals[d]:>{10 - len(suffix)}{spec}}{suffix}"
                 for d in dofs]
        return f"  {label:<17} " + "   ".join(cells)

    label = f"IAE {name}" if len(name) <= 13 else "IAE baseline"  # labels are 17 wide
    lines = [
        f"against {name} (the same scenario and seed in process, gains not learned):",
        dof_header(dofs),
        row("IAE this run", cmp["iae"], ".4f") + f"   {iae_unit(dofs)}",
        row(label, cmp["baseline_iae"], ".4f") + f"   {iae_unit(dofs)}",
        row("ratio", cmp["ratio"], ".2f", "x"),
    ]
    ours, theirs = cmp.get("prefix_s", 0.0), cmp.get("baseline_prefix_s", 0.0)
    if ours != theirs:  # each IAE covers its own relay experiment: not the same span
        who = "this run's" if ours else f"{name}'s"
        lines.append(f"  note: {who} IAE includes its {max(ours, theirs):.0f} s relay autotune "
                     f"prefix and the other's does not: they cover different spans")
    return lines
