"""Regenerate docs/results.md: every comparison table of the project, measured in one run.

    python -m dqpid.analysis.results_doc --seeds 10 --out docs/results.md     (make results)
    ... --dask tcp://SCHEDULER:8786           (make results DASK=tcp://SCHEDULER:8786)
    ... --render-only    (no runs: the page again from docs/results.json, e.g. after
                          docs/warm-start.md was measured again)

It runs `dqpid compare` for the standard variants on every benchmark scenario and the option
sweep around the recommended preset, then writes the tables, the check of the targets and the
list of places where DQPID loses to a tuned fixed PI, all computed from the numbers just measured.
"""

from __future__ import annotations

import argparse
import datetime as dt
import json
import platform
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from dqpid.analysis.compare import (
    STANDARD_VARIANTS,
    SWEEP_VARIANTS,
    aggregate,
    markdown_table,
    resolve_variants,
    run_compare,
)
from dqpid.recording import git_revision
from dqpid.schemas.scenario import load_scenario

SCENARIOS = ("husky", "husky-schedule", "quadrotor", "quadrotor-schedule")
SWEEP_SCENARIOS = ("husky-schedule", "quadrotor", "quadrotor-schedule")
# (scenario, signal, reference, dof) -> target ratio of seed means of whole-run IAE
TARGETS: dict[tuple[str, str, str], float] = {
    ("husky-schedule", "metrics", "vs_initial"): 0.8,
    ("husky-schedule", "metrics_raw", "vs_initial"): 1.0,
    ("husky-schedule", "metrics", "vs_tuned"): 1.8,
    ("quadrotor", "metrics", "vs_initial"): 0.5,
}


def _ratio(agg: dict[str, Any], variant: str, signal: str, ref: str, dof: str) -> float | None:
    value = agg[variant][signal].get(f"iae_ratio_{ref}.{dof}")
    return None if value is None else float(value)


def targets_section(aggs: dict[str, dict[str, Any]]) -> list[str]:
    lines = ["| scenario | signal | ratio of seed means of IAE | target | v_x | w_z | met |",
             "|---|---|---|---|---|---|---|"]
    for (scenario, signal, ref), target in TARGETS.items():
        agg = aggs.get(scenario)
        if agg is None:
            continue
        v = _ratio(agg, "recommended", signal, ref, "v_x")
        w = _ratio(agg, "recommended", signal, ref, "w_z")
        met = v is not None and w is not None and v <= target and w <= target
        label = "filtered" if signal == "metrics" else "raw"
        against = "fixed random initial gains" if ref == "vs_initial" else "tuned fixed PI"
        lines.append(f"| {scenario} | {label} | recommended / {against} | ≤ {target} "
                     f"| {v:.2f} | {w:.2f} | {'yes' if met else '**no**'} |")
    return lines


def losses_section(aggs: dict[str, dict[str, Any]]) -> list[str]:
    lines: list[str] = []
    for scenario, agg in aggs.items():
        for signal, label in (("metrics", "filtered"), ("metrics_raw", "raw")):
            for dof in ("v_x", "w_z"):
                r = _ratio(agg, "recommended", signal, "vs_tuned", dof)
                if r is not None and r > 1.0:
                    lines.append(f"- **{scenario}**, {dof} ({label} signal): recommended's "
                                 f"whole-run IAE is {r:.2f}× the tuned fixed PI's.")
    return lines or ["- Nowhere on these scenarios (by whole-run IAE)."]


def generate(
    seeds: int, scenarios_dir: Path, workers: int | None, dask: str | None = None
) -> tuple[str, dict[str, Any]]:
    """The document and the aggregates it was rendered from."""
    started = time.perf_counter()
    aggs: dict[str, dict[str, Any]] = {}
    sweeps: dict[str, dict[str, Any]] = {}
    for name in SCENARIOS:
        base = load_scenario(scenarios_dir / f"{name}.toml")
        variants = resolve_variants(list(STANDARD_VARIANTS))
        aggs[name] = aggregate(run_compare(base, variants, range(1, seeds + 1), workers=workers,
                                           dask=dask))
        print(f"  {name}: standard variants done", flush=True)
    for name in SWEEP_SCENARIOS:
        base = load_scenario(scenarios_dir / f"{name}.toml")
        names = ["recommended", "fixed-initial", "fixed-tuned", *SWEEP_VARIANTS]
        sweeps[name] = aggregate(run_compare(base, resolve_variants(names), range(1, seeds + 1),
                                             workers=workers, dask=dask))
        print(f"  {name}: sweep done", flush=True)
    measured = {"seeds": seeds, "wall_s": time.perf_counter() - started,
                "date": dt.date.today().isoformat(), "revision": git_revision()[:7] or "unknown",
                "machine": platform.processor() or platform.machine(),
                "python": platform.python_version()}
    data = {"standard": aggs, "sweep": sweeps, "measured": measured}
    return render(data), data


def render(data: dict[str, Any], docs: Path = Path("docs")) -> str:
    """The page of `generate`'s data; the sections other commands measured are read now."""
    aggs, sweeps, m = data["standard"], data["sweep"], data["measured"]
    seeds = m["seeds"]
    out = [
        "# Results",
        "",
        "Measured by `make results` (`python -m dqpid.analysis.results_doc --seeds "
        f"{seeds}`) on {m['date']}, revision {m['revision']}, {m['machine']}, Python "
        f"{m['python']}; {m['wall_s'] / 60:.0f} min on this machine. Every number is a mean ± "
        f"std over seeds "
        f"1..{seeds} of in-process runs (`dqpid sim`, identical to `dqpid run` in lockstep).",
        "",
        "Columns: whole-run IAE (∫|e|dt) and RMSE per DOF, mean settling time over each DOF's "
        "set-point steps (an unsettled step counts as its segment's length), and the **ratio "
        "of seed means "
        "of whole-run IAE** against the fixed random initial gains and against the tuned fixed "
        "PI (grid search at the scenario's first set point on the nominal plant). Filtered = the "
        "signal the PID and the learner see; raw = the measurement before the filter, which shows "
        "overshoot that filtering hides.",
        "",
        # The variants measured (a page rendered again may predate a newer standard variant).
        "Variants: " + "; ".join(f"`{v.name}`: {v.about}" for v in STANDARD_VARIANTS.values()
                                 if any(v.name in agg for agg in aggs.values())),
        "",
        "## Targets",
        "",
        *targets_section(aggs),
        "",
        "## Where DQPID loses",
        "",
        *losses_section(aggs),
        "",
        DISCUSSION,
        *extras(docs),
    ]
    for name, agg in aggs.items():
        for signal, label in (("metrics", "filtered signal"), ("metrics_raw", "raw signal")):
            out += [f"## {name} — {label}", "", markdown_table(agg, signal), ""]
    out += ["## Option sweep around `recommended`", "",
            "Each row changes one thing relative to `recommended` (see "
            "`dqpid.analysis.compare.SWEEP_VARIANTS`): "
            + "; ".join(f"`{v.name}`: {v.about}" for v in SWEEP_VARIANTS.values()), ""]
    for name, agg in sweeps.items():
        for signal, label in (("metrics", "filtered signal"), ("metrics_raw", "raw signal")):
            out += [f"### {name} — {label}", "", markdown_table(agg, signal), ""]
    return "\n".join(out)


DISCUSSION = """## What the sweep says

- At a **fixed set point** (`husky`, `quadrotor`) there is almost nothing to learn: every
  random PI in [0, 2] with integral action settles within seconds and Δu ≈ 0 afterwards, so the
  learner mostly pays for its exploration. `recommended` is then no better, or worse, than its
  own random initial gains, and far from a tuned PI. `original` reaches depth 8 by stickiness,
  not by choosing better gains. This is why the targets are set on the schedules.
- On the **schedules** the learner's gains must travel far (ki is the lever: the IAE of a step
  is about |Δref| / ki). The option that made the difference is the **hybrid recentring grid**
  (`grid = "hybrid"`, new): moves by the larger of an additive step and a factor, so a random
  ki of 0.04 climbs by 0.7 per move while a large ki halves quickly. Against the multiplicative
  ×2 grid of the earlier best framework (`rec-multiplicative`) it cut the Husky schedule's yaw
  IAE ratio against the tuned PI from about 3.2× to 1.8×, and on the quadrotor schedule it beats
  the tuned PI on both DOFs (that PI was tuned at the first set point on the nominal plant).
- Removing the **learning gate** or the **per-DOF factoring**, or going back to **state
  centroids**, the `iae` reward or optimistic Q initialisation, each makes it worse. The update
  rule (van Hasselt, cross_max, single) and N 4 / 8 are within the seed noise (per-seed std of
  IAE is 20–40 % of the mean, so at 10 seeds only differences above about 0.1 in a ratio are
  real).
- On the **quadrotor**, random starts with a large ki_v/kp_v limit-cycle on the forward speed
  (|e|≈ 0.5 m/s, period ≈ 5 s). Without help the learner escaped in only some seeds
  (`rec-no-osc-guard`): in a cycle the `rel` reward depends on the phase a step starts in, not on
  the gains, and a damping gain vector must be held for about 6–20 s before the cycle dies, so
  one-step trials of it are never rewarded. The **oscillation guard** (`osc_guard`, new) detects 3
  crossings of ±6 settling bands within 12 steps and moves that DOF's grid to its lowest ki and
  highest kp, held for 5 steps; on the Husky runs of seeds 1..10 it never fired (results identical
  to `rec-no-osc-guard`). Without raising kp (`rec-osc-ki-only`) or without the hold
  (`rec-osc-no-hold`) it still helps but less; with a 2-band threshold (`rec-osc-amp2`) it also
  fires on small ripple of the quadrotor schedule and raised kp_v there far too much. The guard
  has a price: on the quadrotor schedule it costs some yaw (compare `rec-no-osc-guard`), and
  since every firing raises kp, a plant whose oscillation comes from too much kp would see kp
  climb towards `gain_max` (not observed on our plants; a direction chosen from the cycle's
  period would be the fix).
- **Where DQPID loses:** a tuned fixed PI is still better on the Husky schedule's yaw (1.8×
  filtered, 1.6× raw) and on the quadrotor at its fixed set point (the tuned PI settles within
  seconds; the learner first has to escape the random start). The raw-signal ratios are kept
  beside the filtered ones because gains tuned on the filtered signal make the true velocity
  overshoot.
"""


LOCKSTEP_SECTION = [
    "## Distributed run vs in-process",
    "",
    "In lockstep, the default Husky run as separate processes over Zenoh (`dqpid run`) learns "
    "exactly what it learns in one process (`dqpid sim`): the end-to-end tests check that "
    "their metrics are equal to 1e-9. How long each takes, and their ratio, are measured side "
    "by side by `make bench` and written to `docs/benchmarks.md` (not copied here, so that "
    "this page does not go stale when the bench is re-run).",
    "",
]


def extras(docs: Path) -> list[str]:
    """Sections measured by other commands, included verbatim with their own commands."""
    out = list(LOCKSTEP_SECTION)
    fleet = docs / "fleet.md"
    if fleet.exists():
        body = fleet.read_text().split("\n", 1)[1]
        out += ["## Fleet: does sharing one replay memory speed up learning?", body, ""]
    warm = docs / "warm-start.md"  # python -m dqpid.analysis.warm_start --out
    if warm.exists():
        body = warm.read_text().split("\n", 1)[1]
        out += ["## Warm start and adaptation", body.replace("\n## ", "\n### "), ""]
    adaptation = docs / "adaptation.md"  # python -m dqpid.analysis.adaptation --out
    if adaptation.exists():
        body = adaptation.read_text().split("\n", 1)[1]
        out += ["## Adaptation scenarios", body, ""]
    return out


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--scenarios", type=Path, default=Path("scenarios"))
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--dask", default=None, metavar="ADDRESS",
                   help="run on the Dask scheduler at ADDRESS ('local': a LocalCluster)")
    p.add_argument("--out", type=Path, default=Path("docs/results.md"))
    p.add_argument("--render-only", action="store_true",
                   help="no runs: render OUT again from the results.json beside it, with "
                        "the sections other commands measured as they are now "
                        "(docs/warm-start.md, ...)")
    args = p.parse_args(argv)
    data_file = args.out.parent / "results.json"
    if args.render_only:
        text = render(json.loads(data_file.read_text()))
    else:
        text, data = generate(args.seeds, args.scenarios, args.workers, args.dask)
        args.out.parent.mkdir(parents=True, exist_ok=True)
        data_file.write_text(json.dumps(data, indent=1) + "\n")
    args.out.write_text(text + "\n")
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
