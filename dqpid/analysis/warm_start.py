"""Measure warm starts and adaptation against the tuners people use; write docs/warm-start.md.

    python -m dqpid.analysis.warm_start --seeds 10 --out docs/warm-start.md

For every scenario of `SCENARIOS`, the variants of `ROWS` over seeds 1..N (`dqpid sim`, the
same runs as `dqpid compare`): whole-run IAE and IAE of the phase after the run's last plant
change, seed means of the filtered and the raw signal, their ratios against `fixed-autotune` and
`adaptive`, and the check of the targets on them; beside them the per-phase oracle
(`oracle_runs`) and, after each plant change, each row's recovery time against it
(dqpid.analysis.recovery_time). `make results` includes the page.
"""

from __future__ import annotations

import argparse
import json
import platform
import re
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dqpid.analysis.adaptation import Phase, Tuner, describe, grid_oracle, held_run, phases
from dqpid.analysis.compare import encode_summary, resolve_variants, run_compare, run_toml
from dqpid.analysis.metrics import tracking_metrics
from dqpid.analysis.recovery_time import RATIO, WINDOW_S, recovery_times, step_iae, summarise
from dqpid.recording import git_revision, software_versions
from dqpid.schemas.plant import DEFAULT_DOFS
from dqpid.schemas.scenario import Scenario, load_scenario

SCENARIOS = ("husky", "quadrotor", "husky-schedule", "quadrotor-schedule", "husky-adapt",
             "quadrotor-adapt")
ROWS = ("recommended", "recommended-autotune", "recommended-no-harm", "original",
        "fixed-autotune", "adaptive", "fixed-tuned")
ORACLE = "oracle"  # the row of the per-phase oracle
DOFS = DEFAULT_DOFS  # every scenario of this study tunes the default two
SIGNALS = (("metrics", "filtered"), ("metrics_raw", "raw"))
_Y = {"metrics": "y_filt", "metrics_raw": "y_raw"}
# (scenario, variant, measure, signal, reference, bound): ratio of seed means ≤ bound per DOF
TARGETS = tuple(
    [(s, v, "whole", sig, "fixed-autotune", 1.0)
     for s in ("husky", "quadrotor") for v in ("recommended-autotune", "recommended-no-harm")
     for sig in ("metrics", "metrics_raw")]
    + [(s, v, m, "metrics", ref, bound)
       for s in ("husky-adapt", "quadrotor-adapt")
       for v in ("recommended-autotune", "recommended-no-harm")
       for m, ref, bound in (("last", "fixed-autotune", 0.8), ("whole", "fixed-autotune", 0.9),
                             ("whole", "adaptive", 1.0))]
    + [("husky-schedule", "recommended", "whole", "metrics", "fixed-tuned", 1.5)]
)


def measure(runs: list[dict[str, Any]]) -> dict[str, dict[str, dict[str, float]]]:
    """Seed means: {signal: {"whole" | "last": {dof: IAE}}}; last = after the last change."""
    out: dict[str, dict[str, dict[str, float]]] = {}
    for signal, _ in SIGNALS:
        out[signal] = {
            "whole": {d: float(np.mean([r[signal]["iae"][d] for r in runs])) for d in DOFS},
            "last": {d: float(np.mean([r[signal]["phases"][-1]["iae"][d] for r in runs]))
                     for d in DOFS},
        }
    return out


def run_job_with_steps(scenario_toml: str, baseline: str | None) -> bytes:
    """`run_job`, its summary with `step_iae`: per signal, the IAE per learning step and DOF
    after any autotune prefix (learning time, as the oracle's), for the recovery times."""
    scenario, result = run_toml(scenario_toml, baseline)
    arrays = result.trace.arrays()
    skip = int(result.summary.get("autotune", {}).get("ticks", 0))
    t = scenario.timing
    result.summary["step_iae"] = {
        signal: step_iae(arrays["ref"], arrays[y], t.control_dt_s, t.ticks_per_step, skip)
        for signal, y in _Y.items()}
    return encode_summary(result.summary)


def oracle_runs(base: Scenario, seeds: Sequence[int], tune: Tuner = grid_oracle
                ) -> tuple[list[dict[str, Any]], list[Phase]]:
    """Per seed, the metrics and `step_iae` of the per-phase oracle run, and its phases.

    Grid tuning sees no noise and no seed, so each phase's oracle is tuned once per scenario
    (`adaptation.phases`); the seeds only change the measurement noise of the runs."""
    schedule = phases(base, tune)
    t, a = base.timing, base.agent
    runs = []
    for seed in seeds:
        ticks = held_run(base, seed, schedule)
        run: dict[str, Any] = {"seed": seed, "step_iae": {}}
        for signal, y in _Y.items():
            run[signal] = tracking_metrics(ticks["t_s"], ticks["ref"], ticks[y], t.control_dt_s,
                                           a.band_rel, a.band_abs,
                                           [c.t_s for c in base.plant.changes])
            run["step_iae"][signal] = step_iae(ticks["ref"], ticks[y], t.control_dt_s,
                                               t.ticks_per_step)
        runs.append(run)
    return runs, schedule


def recovery(runs: list[dict[str, Any]], oracle: list[dict[str, Any]], schedule: list[Phase],
             step_s: float) -> dict[str, list[dict[str, Any]]]:
    """Per signal and change: recovery times per DOF and seed against the seed's oracle run,
    and their `summarise`d seed mean."""
    spans = [(p.start_s, p.end_s) for p in schedule[1:]]
    out: dict[str, list[dict[str, Any]]] = {}
    for signal, _ in SIGNALS:
        times = [recovery_times(np.asarray(r["step_iae"][signal]),
                                np.asarray(o["step_iae"][signal]), step_s, spans)
                 for r, o in zip(runs, oracle, strict=True)]
        out[signal] = []
        for i, p in enumerate(schedule[1:]):
            entry: dict[str, Any] = {"change": _label(p), "t_s": p.start_s,
                                     "phase_s": p.end_s - p.start_s}
            for d, dof in enumerate(DOFS):
                per_seed = [t[i][d] for t in times]
                stat = summarise(per_seed, p.end_s - p.start_s)
                entry[dof] = {"per_seed": per_seed, "mean_s": stat.mean_s, "never": stat.never,
                              "text": stat.text}
            out[signal].append(entry)
    return out


def _label(phase: Phase) -> str:
    return ", ".join(describe(c) for c in phase.changes if c.t_s == phase.start_s)


def collect(seeds: int, scenarios_dir: Path, workers: int | None,
            names: Sequence[str] = SCENARIOS) -> dict[str, Any]:
    data: dict[str, Any] = {}
    for name in names:
        base = load_scenario(scenarios_dir / f"{name}.toml")
        runs = run_compare(base, resolve_variants(ROWS), range(1, seeds + 1), workers=workers,
                           job=run_job_with_steps)
        entry: dict[str, Any] = {"changes": len(runs[ROWS[0]][0]["metrics"]["phases"]) - 1}
        if base.plant.changes:
            oracle, schedule = oracle_runs(base, range(1, seeds + 1))
            entry["oracle"] = [{"t0_s": p.start_s, "t1_s": p.end_s, "change": _label(p),
                                "gains": list(p.oracle)} for p in schedule]
            entry["rows"] = {v: {**measure(r), "recovery": recovery(r, oracle, schedule,
                                                                    base.step_s)}
                             for v, r in runs.items()}
            entry["rows"][ORACLE] = measure(oracle)
        else:  # one phase: its oracle is the grid-tuned PI, which fixed-tuned holds
            entry["oracle"] = "fixed-tuned"
            entry["rows"] = {v: measure(r) for v, r in runs.items()}
            entry["rows"][ORACLE] = measure(runs["fixed-tuned"])
        data[name] = entry
        print(f"  {name}: done", flush=True)
    return data


def _ratio(data: dict[str, Any], scenario: str, variant: str, m: str, signal: str, ref: str,
           dof: str) -> float:
    rows = data[scenario]["rows"]
    den = rows[ref][signal][m][dof]
    return float(rows[variant][signal][m][dof] / den) if den > 0 else float("nan")


def render(data: dict[str, Any], seeds: int, revision: str | None = None) -> str:
    """The page; `revision`: the one measured at (default: the checkout's)."""
    revision = revision or git_revision()[:7] or "?"
    versions = ", ".join(f"{k} {v}" for k, v in software_versions().items()
                         if k in ("numpy", "mujoco", "msgspec"))
    only = "".join(f" --only {n}" for n in data) if set(data) != set(SCENARIOS) else ""
    out = [
        "# Warm start and adaptation",
        "",
        f"Measured by `python -m dqpid.analysis.warm_start --seeds {seeds}{only} --out "
        f"docs/warm-start.md` (part of `make results`), revision {revision}, "
        f"Python {platform.python_version()}, {versions} (the pins of constraints.txt). Seed "
        f"means over "
        f"seeds 1..{seeds} of `dqpid sim` runs. Whole run: the autotune prefix included "
        "wherever a variant runs it (its 80 s and IAE count). After the last change: the phase "
        "from the run's last plant change to its end (the whole run where there is none).",
        "",
        "Rows: `recommended` from its random start; `recommended-autotune` from the run's relay "
        "autotune; `recommended-no-harm` the same with the no-harm guard (`no_harm = true`, see "
        "docs/spec-notes.md); `original`; `fixed-autotune` (relay + ZN PI, held); `adaptive` "
        "(relay start, RLS + SIMC retuned online); `fixed-tuned` (grid search on the nominal "
        "plant at the first set point); `oracle (per phase)`, see below.",
        "",
        ABOUT_ORACLE,
        "",
        "## Targets",
        "",
        "| scenario | variant | IAE | signal | against | bound | v_x | w_z | met |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for scenario, variant, m, signal, ref, bound in TARGETS:
        if scenario not in data:
            continue
        r = [_ratio(data, scenario, variant, m, signal, ref, d) for d in DOFS]
        met = all(x <= bound for x in r)
        out.append(f"| {scenario} | {variant} | {'after last change' if m == 'last' else 'whole'}"
                   f" | {dict(SIGNALS)[signal]} | {ref} | ≤ {bound} | {r[0]:.2f} | {r[1]:.2f} "
                   f"| {'yes' if met else '**no**'} |")
    for scenario, entry in data.items():
        out += _oracle_lines(scenario, entry)
        for signal, label in SIGNALS:
            n = entry["changes"]
            changes = f"{n} plant change{'' if n == 1 else 's'}"
            out += ["", f"## {scenario} — {label} signal ({changes})", "",
                    *_scenario_table(data, scenario, signal)]
    return "\n".join(out) + "\n"


ABOUT_ORACLE = (
    f"Per-phase oracle: on a scenario with plant changes, the run with each phase's oracle PI "
    "(grid search on the plant with the changes so far, as in docs/adaptation.md) held during "
    "its phase and switched at each change (at the first learning step from the change on); "
    "tuned once per scenario, since grid tuning sees no noise and no seed, and run per seed, "
    "whose seed changes only the measurement noise. No autotune prefix: its whole-run IAE "
    "covers the learning time only. On a scenario without changes it is the fixed-tuned PI (the "
    "same runs). Recovery after a change, per DOF: from the per-step IAE in learning time "
    f"(which the set points and the changes count in, so rows with and without the autotune "
    f"prefix line up), the rolling {WINDOW_S:g} s IAE (trailing window) of the run against that "
    f"of the oracle run of the same seed; the run *leaves* at the first step after the change "
    f"whose rolling IAE exceeds {RATIO:g}× the oracle's and *recovers* at the first step back "
    f"within it; the time from the change to that step (1 s resolution; 0: it never left). "
    "Seed mean, a seed that does not recover before the next change or the run's end counted "
    "as the phase length: shown `≥ mean (k/N never)` when k seeds never recovered, `> phase` "
    "when none did. The first return counts: a run back within the bound may leave it again "
    "(the set-point steps move both rolling IAEs), so read a short recovery time beside the "
    "IAE after the last change. The oracle is the best fixed PI of a grid search on a 20 s "
    "step from rest at the first set point, not a lower bound: a row may cost less than it.")


def _oracle_lines(scenario: str, entry: dict[str, Any]) -> list[str]:
    if not isinstance(entry["oracle"], list):
        return []
    phases_text = "; ".join(
        f"{p['t0_s']:g}-{p['t1_s']:g} s{' (' + p['change'] + ')' if p['change'] else ''}: "
        + " / ".join(f"{g:.3g}" for g in p["gains"]) for p in entry["oracle"])
    return ["", f"## {scenario} — per-phase oracle", "",
            f"Oracle gains (kp / ki per DOF, v_x then w_z) per phase: {phases_text}."]


def _scenario_table(data: dict[str, Any], scenario: str, signal: str) -> list[str]:
    entry = data[scenario]
    rows = entry["rows"]
    changes: list[dict[str, Any]] = next(
        (r["recovery"][signal] for r in rows.values() if "recovery" in r), [])
    head = ("| variant | IAE v_x | IAE w_z | after last change v_x | w_z "
            "| whole / fixed-autotune (v / w) | whole / adaptive (v / w) |"
            + "".join(f" recovery after {c['change']} (v / w) |" for c in changes))
    lines = [head, "|" + "---|" * (7 + len(changes))]
    for variant, row in rows.items():
        w, last = row[signal]["whole"], row[signal]["last"]
        fa = " / ".join(f"{_ratio(data, scenario, variant, 'whole', signal, 'fixed-autotune', d):.2f}" for d in DOFS)  # noqa: E501
        ad = " / ".join(f"{_ratio(data, scenario, variant, 'whole', signal, 'adaptive', d):.2f}" for d in DOFS)  # noqa: E501
        # the oracle is the reference: no recovery of its own
        rec = ("".join(f" {' / '.join(c[d]['text'] for d in DOFS)} |"
                       for c in row["recovery"][signal]) if "recovery" in row
               else " – |" * len(changes))
        name = "oracle (per phase)" if variant == ORACLE else variant
        lines.append(f"| {name} | {w['v_x']:.3f} | {w['w_z']:.3f} | {last['v_x']:.3f} "
                     f"| {last['w_z']:.3f} | {fa} | {ad} |{rec}")
    return lines


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--scenarios", type=Path, default=Path("scenarios"))
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--out", type=Path, default=Path("docs/warm-start.md"))
    p.add_argument("--only", action="append", choices=SCENARIOS, default=None,
                   help="measure only this scenario (repeatable; for a quick look elsewhere "
                        "than docs/)")
    p.add_argument("--render-only", action="store_true",
                   help="write the page again from the JSON beside --out, without running")
    args = p.parse_args(argv)
    data_path = args.out.with_suffix(".json")
    revision = None
    if args.render_only:
        data = json.loads(data_path.read_text())
        # The page rendered again still names the revision its numbers were measured at.
        earlier = re.search(r"revision (\w+),", args.out.read_text()) if args.out.exists() else None
        revision = earlier[1] if earlier else None
    else:
        data = collect(args.seeds, args.scenarios, args.workers, args.only or SCENARIOS)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        data_path.write_text(json.dumps(data, indent=1) + "\n")
    args.out.write_text(render(data, args.seeds, revision))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
