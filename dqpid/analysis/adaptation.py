"""Is a scenario's plant change material? Oracle gains before and after it, and what it costs
gains that stay fixed.

    python -m dqpid.analysis.adaptation scenarios/husky-adapt.toml scenarios/quadrotor-adapt.toml \
        --seeds 10 [--out docs/adaptation.md]

(prints the table; --out also writes it as a page, which `make results` includes in
docs/results.md)

A scenario's changes cut its run into phases (phase 0 before the first change, phase i from the
i-th change time to the next). Per phase, the *oracle* is the PI that grid search
(`grid_search_gains`) finds on the plant with the changes so far applied from t = 0; before it
and after it are compared gain by gain. Then the scenario runs over seeds as `dqpid sim
--baseline` would (same plant seed stream, noise, schedule): once with the relay-autotune gains
found on the nominal plant (`cached_gains(scenario, "relay")`) held throughout, once with each
phase's oracle held during its phase (gains switch at the first learning step that starts at
or after the change). The IAE of the filtered signal is summed per phase.

A change is *material* when, on every DOF, (a) one oracle gain moves by at least
`GAIN_RATIO_MIN` and (b) the fixed autotune gains cost at least `IAE_RATIO_MIN` times the
oracle's IAE over the phase after the change; the phase after the last change must also last
`LAST_PHASE_MIN_S`. The ratio of the phase before the change is reported beside it, so that a
ratio the autotune already had on the nominal plant is not mistaken for the change's doing.
"""

from __future__ import annotations

import argparse
import math
import platform
import sys
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path

import msgspec
import numpy as np
from numpy.typing import NDArray

from dqpid.plants.loop import ControlLoop
from dqpid.plants.tuning import cached_gains, grid_search_gains
from dqpid.schemas.plant import PlantChange
from dqpid.schemas.scenario import Scenario, load_scenario
from dqpid.seeding import stream

Array = NDArray[np.float64]
GAIN_RATIO_MIN = 1.5  # oracle gain after / before (or its inverse), at least, in one gain per DOF
IAE_RATIO_MIN = 1.6  # fixed autotune IAE / oracle IAE after the change, at least, per DOF
LAST_PHASE_MIN_S = 300.0  # the phase after the last change lasts at least this long

# The oracle of a scenario with these changes from t = 0: flat gains, per DOF (kp, ki[, kd]).
Tuner = Callable[[Scenario, Sequence[PlantChange]], Sequence[float]]


def grid_oracle(scenario: Scenario, changes: Sequence[PlantChange]) -> Sequence[float]:
    return grid_search_gains(scenario, changes=changes).gains


@dataclass(frozen=True)
class Phase:
    start_s: float
    end_s: float
    changes: tuple[PlantChange, ...]  # every change in force during the phase (so far)
    oracle: tuple[float, ...]  # flat oracle gains of the phase


@dataclass(frozen=True)
class ChangeRow:
    """One DOF across one change (from phase i - 1 to phase i)."""

    scenario: str
    change: str  # what changed at the phase's start, e.g. "400 s delay 3"
    dof: str
    before: tuple[float, ...]  # this DOF's oracle gains before the change
    after: tuple[float, ...]  # and after it
    gain_ratio: float  # the largest max(after/before, before/after) over the DOF's gains
    autotune: tuple[float, ...]  # this DOF's fixed relay-autotune gains
    iae_fixed_before: float  # seed mean IAE of the autotune gains over the phase before
    iae_oracle_before: float
    iae_fixed_after: float  # seed mean IAE of the autotune gains over the phase after
    iae_oracle_after: float
    after_s: float  # length of the phase after the change

    @property
    def iae_ratio_before(self) -> float:
        return self.iae_fixed_before / self.iae_oracle_before

    @property
    def iae_ratio_after(self) -> float:
        return self.iae_fixed_after / self.iae_oracle_after

    @property
    def material(self) -> bool:
        return self.gain_ratio >= GAIN_RATIO_MIN and self.iae_ratio_after >= IAE_RATIO_MIN


def phases(scenario: Scenario, tune: Tuner = grid_oracle) -> list[Phase]:
    """The scenario's phases between plant changes, each with its oracle gains."""
    changes = sorted(scenario.plant.changes, key=lambda c: c.t_s)
    end_s = scenario.steps * scenario.step_s
    starts = [0.0, *sorted({c.t_s for c in changes if 0.0 < c.t_s < end_s})]
    out: list[Phase] = []
    for i, start in enumerate(starts):
        so_far = tuple(c for c in changes if c.t_s <= start)
        stop = starts[i + 1] if i + 1 < len(starts) else end_s
        out.append(Phase(start, stop, so_far, tuple(float(g) for g in tune(scenario, so_far))))
    return out


def held_run(scenario: Scenario, seed: int, schedule: Sequence[Phase],
             gains: Sequence[float] | None = None) -> dict[str, Array]:
    """Per-tick arrays (t_s, ref, y_filt, y_raw) of one seed's run: `gains` held throughout,
    or (None) each phase's oracle held during its phase (the per-phase oracle run)."""
    run = msgspec.structs.replace(scenario, seed=seed)
    loop = ControlLoop(run, seed=stream(seed, "plant"))
    loop.reset()
    first_step = [math.ceil(p.start_s / run.step_s - 1e-9) for p in schedule]
    parts: dict[str, list[Array]] = {"t_s": [], "ref": [], "y_filt": [], "y_raw": []}
    for step in range(run.steps):
        if gains is not None:
            wanted: Sequence[float] = gains
        else:
            wanted = schedule[max(i for i, s in enumerate(first_step) if s <= step)].oracle
        res = loop.step(wanted)  # given every step, as `dqpid sim --baseline` does
        for key, chunk in parts.items():
            chunk.append(getattr(res, key))
    return {key: np.concatenate(chunk) for key, chunk in parts.items()}


def phase_iae(scenario: Scenario, seed: int, schedule: Sequence[Phase],
              gains: Sequence[float] | None = None) -> Array:
    """(phases, DOFs) IAE of the filtered signal of one seed's `held_run`."""
    ticks = held_run(scenario, seed, schedule, gains)
    ends = np.array([p.end_s for p in schedule])
    which = np.searchsorted(ends, ticks["t_s"] - 1e-9)  # tick ending at t belongs to (start, end]
    total = np.zeros((len(schedule), scenario.n_dof))
    np.add.at(total, np.minimum(which, len(schedule) - 1),
              np.abs(ticks["ref"] - ticks["y_filt"]) * scenario.timing.control_dt_s)
    return total


def measure(scenario: Scenario, seeds: Sequence[int], *, tune: Tuner = grid_oracle,
            autotune: Sequence[float] | None = None) -> list[ChangeRow]:
    """One row per change and DOF (see the module docstring). autotune: the fixed gains to
    judge (default: the scenario's cached relay autotune)."""
    schedule = phases(scenario, tune)
    fixed = tuple(float(g) for g in (cached_gains(scenario, "relay") if autotune is None
                                     else autotune))
    iae_fixed = np.mean([phase_iae(scenario, s, schedule, fixed) for s in seeds], axis=0)
    iae_oracle = np.mean([phase_iae(scenario, s, schedule) for s in seeds], axis=0)
    per = len(fixed) // scenario.n_dof
    rows: list[ChangeRow] = []
    for i in range(1, len(schedule)):
        before, after = schedule[i - 1], schedule[i]
        label = ", ".join(describe(c) for c in after.changes if c.t_s == after.start_s)
        for d, dof in enumerate(scenario.dofs):
            b, a = before.oracle[d * per:(d + 1) * per], after.oracle[d * per:(d + 1) * per]
            rows.append(ChangeRow(
                scenario=scenario.name, change=label, dof=dof, before=b, after=a,
                gain_ratio=gain_ratio(b, a), autotune=fixed[d * per:(d + 1) * per],
                iae_fixed_before=float(iae_fixed[i - 1, d]),
                iae_oracle_before=float(iae_oracle[i - 1, d]),
                iae_fixed_after=float(iae_fixed[i, d]), iae_oracle_after=float(iae_oracle[i, d]),
                after_s=after.end_s - after.start_s))
    return rows


def gain_ratio(before: Sequence[float], after: Sequence[float]) -> float:
    """The largest factor by which one gain moved (a gain leaving or reaching 0: inf)."""
    worst = 1.0
    for b, a in zip(before, after, strict=True):
        if a == b:
            continue
        worst = max(worst, math.inf if min(a, b) <= 0.0 else max(a / b, b / a))
    return worst


def describe(change: PlantChange) -> str:
    value = f"{int(change.value)}" if change.kind == "delay" else f"{change.value:g}"
    return f"{change.t_s:g} s {change.kind} {value}"


def _gains(g: Sequence[float]) -> str:
    return " / ".join(f"{v:.3g}" for v in g)


def markdown(rows: Sequence[ChangeRow], seeds: Sequence[int]) -> str:
    """The table of `measure` rows (seed means over `seeds`)."""
    span = f"{min(seeds)}..{max(seeds)}" if seeds else "-"
    lines = [
        f"| scenario | change | DOF | oracle kp / ki before | after | gain ratio "
        f"| autotune kp / ki | IAE autotune / oracle before | IAE autotune after "
        f"| IAE oracle after | ratio after (seeds {span}) | phase after [s] | material |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r.scenario} | {r.change} | {r.dof} | {_gains(r.before)} | {_gains(r.after)} "
            f"| {r.gain_ratio:.2f} | {_gains(r.autotune)} | {r.iae_ratio_before:.2f} "
            f"| {r.iae_fixed_after:.3f} | {r.iae_oracle_after:.3f} | {r.iae_ratio_after:.2f} "
            f"| {r.after_s:g} | {'yes' if r.material else '**no**'} |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("scenarios", type=Path, nargs="+", help="scenario TOML files")
    p.add_argument("--seeds", type=int, default=10, help="seeds 1..N (default 10)")
    p.add_argument("--steps", type=int, default=None, help="override the scenarios' steps")
    p.add_argument("--change", type=parse_change, action="append", default=None,
                   metavar="T_S:KIND:VALUE",
                   help="replace the scenarios' plant changes (repeatable), e.g. 380:delay:2")
    p.add_argument("--out", type=Path, default=None,
                   help="also write the table as a markdown page here")
    args = p.parse_args(argv)
    seeds = list(range(1, args.seeds + 1))
    rows: list[ChangeRow] = []
    for path in args.scenarios:
        scenario = load_scenario(path)
        if args.steps is not None:
            scenario = msgspec.structs.replace(scenario, steps=args.steps)
        if args.change is not None:
            plant = msgspec.structs.replace(scenario.plant, changes=tuple(args.change))
            scenario = msgspec.structs.replace(scenario, plant=plant)
        rows += measure(scenario, seeds)
    table = markdown(rows, seeds)
    print(table)
    if args.out is not None:
        command = " ".join(["python -m dqpid.analysis.adaptation",
                            *(str(a) for a in (argv if argv is not None else sys.argv[1:]))])
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(page(table, command))
    for r in rows:
        if r.change and r.after_s < LAST_PHASE_MIN_S and r is rows[-1]:
            print(f"\nnote: the phase after the last change of {r.scenario} lasts {r.after_s:g} s, "
                  f"less than {LAST_PHASE_MIN_S:g} s")
    return 0


def page(table: str, command: str) -> str:
    """The table as a page: title, what it measures, the command and the versions."""
    versions = ", ".join(f"{name} {_version(name)}" for name in ("numpy", "mujoco", "msgspec"))
    return "\n".join([
        "# Adaptation scenarios", "",
        "Is each plant change material? Oracle = grid-searched PI on the plant with the changes "
        "so far applied from t = 0 (scenario's first set point, no noise); autotune = relay "
        "autotune + ZN PI on the nominal plant, held for the whole run. IAE of the filtered "
        "signal over the phase before / after the change, on the scenario's own schedule and "
        f"noise, seed means. Material: a gain ratio >= {GAIN_RATIO_MIN} and an IAE ratio after "
        f">= {IAE_RATIO_MIN} on the DOF.", "",
        f"    {command}", "",
        f"Python {platform.python_version()}, {versions} (the pins of constraints.txt).", "",
        table, "", NOTES])


NOTES = """\
What the changes model: Husky `delay 2` = 200 ms of latency added by a congested Wi-Fi link
between an off-board velocity loop and the robot; quadrotor `torque_derate 0.8` = battery sag
(80 % of the thrust, and of the rotor yaw torque, per command: a LiPo under load at the end of
its discharge); quadrotor `delay 3` = 300 ms of latency on a congested command radio link.

Tried and not material (seed 1, or seeds 1..3; reproduce with `--change T_S:KIND:VALUE`). Husky
(on husky-schedule's set points): payload +100 % (IAE ratio after 0.47 / 0.73, oracle unmoved),
motor derating 0.3 (0.62 / 0.84, unmoved), wet grass friction 0.3 (0.94 / 2.09, gain ratio 1.43
/ 1.40), delay 1 (3.01 / 4.17, but gain ratio 1.43 / 1.00). The Husky's stiff, torque-limited
wheel servos hide mass and torque changes, and its relay autotune (ZN, kp ≈ 6-11, ki ≈ 28-64)
is already as good as the
grid oracle before any change (0.95×); only latency turns those gains into a limit
cycle. Quadrotor: payload +50 % (v_x 0.61, w_z 1.38), drag ×2 (0.41 / 0.87), delay 1 or 2 alone
(w_z or v_x only), battery sag with latency at the same instant (one DOF only). On v_x the grid
oracle (tuned on a 20 s step from rest at the first set point) is a P or near-P controller that
costs 2-3× the autotune on the schedule before any change, so only a change that destabilises
the autotune gains (latency) is material there; on w_z, behind 300 ms no fixed PI does well
(oracle IAE ≈ 17× that before it), so the ratio stays near 1.2-1.5. No single plausible
change was material on both quadrotor DOFs: its scenario has two, each material on one DOF.
"""


def _version(name: str) -> str:
    try:
        return metadata.version(name)
    except metadata.PackageNotFoundError:
        return "?"


def parse_change(text: str) -> PlantChange:
    """'T_S:KIND:VALUE' (e.g. '380:delay:2') as a validated PlantChange."""
    try:
        t_s, kind, value = text.split(":")
        return msgspec.convert({"t_s": float(t_s), "kind": kind, "value": float(value)},
                               PlantChange)
    except (ValueError, msgspec.ValidationError) as exc:
        raise argparse.ArgumentTypeError(f"expected T_S:KIND:VALUE, got {text!r}: {exc}") from exc


if __name__ == "__main__":
    sys.exit(main())
