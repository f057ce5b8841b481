"""Does sharing one replay memory speed up a fleet's learning? Measure it with real runs.

    python -m dqpid.services.supervisor.fleet_sharing scenarios/husky-fleet.toml \
        --seeds 1 2 3 4 --steps 800 --out runs/fleet-sharing

For every seed, the scenario runs twice through the supervisor (`dqpid run`, lockstep):
replay_scope "own" (independent learners) and "all" (each learner also replays the other
plants' transitions). Per agent it reads the whole-run IAE, the IAE of the last quarter and the
learner's skipped_foreign count from each run's summary, and prints a Markdown table of the
means ± sample standard deviations over seeds, plus the paired per-seed differences (all − own:
negative means sharing helped). Runs are sequential (each run is already 2N + 2 processes).
Scope "own" is reproducible bit for bit; scope "all" samples in arrival order, so it is not.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from dqpid.schemas.scenario import load_scenario, with_overrides

SCOPES = ("own", "all")


def run_one(scenario_path: Path, seed: int, steps: int | None, scope: str, out: Path,
            ) -> dict[str, Any]:
    import msgspec

    from dqpid.services.supervisor.summary import run_and_summarise

    sc = with_overrides(load_scenario(scenario_path), seed=seed, steps=steps)
    sc = msgspec.structs.replace(sc, services=msgspec.structs.replace(sc.services,
                                                                      replay_scope=scope))
    t0 = time.perf_counter()
    code, summary = run_and_summarise(sc, out, progress=False)
    (out / "summary.json").write_text(json.dumps(summary, indent=2, default=str) + "\n")
    if code != 0:
        raise SystemExit(f"{out}: run failed (exit {code}): {summary.get('failed')}")
    print(f"  seed {seed} scope {scope}: {time.perf_counter() - t0:.0f} s wall", flush=True)
    return summary


def per_agent(summary: dict[str, Any]) -> dict[str, dict[str, float]]:
    rows = {}
    for p in summary["plants"].values():
        m = p["metrics"]
        rows[p["agent"]] = {
            "iae_v_x": m["iae"]["v_x"], "iae_w_z": m["iae"]["w_z"],
            "iae_final_v_x": m["iae_final"]["v_x"], "iae_final_w_z": m["iae_final"]["w_z"],
            "skipped_foreign": float(p.get("skipped_foreign", 0)),
        }
    return rows


def mean_std(xs: Sequence[float]) -> str:
    sd = statistics.stdev(xs) if len(xs) > 1 else 0.0
    return f"{statistics.fmean(xs):.3f} ± {sd:.3f}"


COLUMNS = ("iae_v_x", "iae_w_z", "iae_final_v_x", "iae_final_w_z", "skipped_foreign")


def table(results: dict[str, dict[int, dict[str, dict[str, float]]]]) -> str:
    """Markdown: one row per (agent, scope) and a paired difference row per agent."""
    head = "| agent | scope | IAE v_x | IAE w_z | IAE v_x last 25 % | IAE w_z last 25 % " \
           "| skipped_foreign |"
    lines = [head, "|" + "---|" * 7]
    agents = sorted(next(iter(results["own"].values())))
    seeds = sorted(results["own"])
    for agent in agents:
        for scope in SCOPES:
            cells = [mean_std([results[scope][s][agent][c] for s in seeds]) for c in COLUMNS]
            lines.append(f"| {agent} | {scope} | " + " | ".join(cells) + " |")
        diffs = [mean_std([results["all"][s][agent][c] - results["own"][s][agent][c]
                           for s in seeds]) for c in COLUMNS[:4]]
        lines.append(f"| {agent} | all − own | " + " | ".join(diffs) + " | |")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="python -m dqpid.services.supervisor.fleet_sharing",
                                description=__doc__.split("\n\n")[0] if __doc__ else None)
    p.add_argument("scenario", type=Path, help="a fleet scenario (services.plants >= 2)")
    p.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    p.add_argument("--steps", type=int, default=None, help="learning steps (default: scenario)")
    p.add_argument("--out", type=Path, default=Path("runs/fleet-sharing"))
    args = p.parse_args(argv)
    results: dict[str, dict[int, dict[str, dict[str, float]]]] = {s: {} for s in SCOPES}
    for seed in args.seeds:
        for scope in SCOPES:
            summary = run_one(args.scenario, seed, args.steps, scope,
                              args.out / f"seed{seed}-{scope}")
            results[scope][seed] = per_agent(summary)
    (args.out / "fleet_sharing.json").write_text(json.dumps(results, indent=2) + "\n")
    print(f"\n{args.scenario}, seeds {args.seeds}, mean ± std over seeds:\n")
    print(table(results))
    print(f"\nwrote {args.out / 'fleet_sharing.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
