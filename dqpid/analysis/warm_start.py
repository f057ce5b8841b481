"""Measure warm starts and adaptation against the tuners people use; write docs/warm-start.md.

    python -m dqpid.analysis.warm_start --seeds 10 --out docs/warm-start.md

For every scenario of `SCENARIOS`, the variants of `ROWS` over seeds 1..N (`dqpid sim`, the
same runs as `dqpid compare`): whole-run IAE and IAE of the phase after the run's last plant
change, seed means of the filtered and the raw signal, their ratios against `fixed-autotune` and
`adaptive`, and the check of the targets on them. `make results` includes the page.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from dqpid.analysis.compare import resolve_variants, run_compare
from dqpid.recording import git_revision, software_versions
from dqpid.schemas.plant import DEFAULT_DOFS
from dqpid.schemas.scenario import load_scenario

SCENARIOS = ("husky", "quadrotor", "husky-schedule", "quadrotor-schedule", "husky-adapt",
             "quadrotor-adapt")
ROWS = ("recommended", "recommended-autotune", "recommended-no-harm", "original",
        "fixed-autotune", "adaptive", "fixed-tuned")
DOFS = DEFAULT_DOFS  # every scenario of this study tunes the default two
SIGNALS = (("metrics", "filtered"), ("metrics_raw", "raw"))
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


def collect(seeds: int, scenarios_dir: Path, workers: int | None) -> dict[str, Any]:
    data: dict[str, Any] = {}
    for name in SCENARIOS:
        base = load_scenario(scenarios_dir / f"{name}.toml")
        runs = run_compare(base, resolve_variants(ROWS), range(1, seeds + 1), workers=workers)
        data[name] = {
            "changes": len(runs[ROWS[0]][0]["metrics"]["phases"]) - 1,
            "rows": {v: measure(r) for v, r in runs.items()},
        }
        print(f"  {name}: done", flush=True)
    return data


def _ratio(data: dict[str, Any], scenario: str, variant: str, m: str, signal: str, ref: str,
           dof: str) -> float:
    rows = data[scenario]["rows"]
    den = rows[ref][signal][m][dof]
    return float(rows[variant][signal][m][dof] / den) if den > 0 else float("nan")


def render(data: dict[str, Any], seeds: int) -> str:
    versions = ", ".join(f"{k} {v}" for k, v in software_versions().items()
                         if k in ("numpy", "mujoco", "msgspec"))
    out = [
        "# Warm start and adaptation",
        "",
        f"Measured by `python -m dqpid.analysis.warm_start --seeds {seeds} --out "
        f"docs/warm-start.md` (part of `make results`), revision {git_revision()[:7] or '?'}, "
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
        "plant at the first set point).",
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
        for signal, label in SIGNALS:
            out += ["", f"## {scenario} — {label} signal ({entry['changes']} plant changes)", "",
                    "| variant | IAE v_x | IAE w_z | after last change v_x | w_z "
                    "| whole / fixed-autotune (v / w) | whole / adaptive (v / w) |",
                    "|---|---|---|---|---|---|---|"]
            for variant, row in entry["rows"].items():
                w, last = row[signal]["whole"], row[signal]["last"]
                fa = " / ".join(f"{_ratio(data, scenario, variant, 'whole', signal, 'fixed-autotune', d):.2f}" for d in DOFS)  # noqa: E501
                ad = " / ".join(f"{_ratio(data, scenario, variant, 'whole', signal, 'adaptive', d):.2f}" for d in DOFS)  # noqa: E501
                out.append(f"| {variant} | {w['v_x']:.3f} | {w['w_z']:.3f} | {last['v_x']:.3f} "
                           f"| {last['w_z']:.3f} | {fa} | {ad} |")
    return "\n".join(out) + "\n"


def main(argv: Sequence[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--seeds", type=int, default=10)
    p.add_argument("--scenarios", type=Path, default=Path("scenarios"))
    p.add_argument("--workers", type=int, default=None)
    p.add_argument("--out", type=Path, default=Path("docs/warm-start.md"))
    args = p.parse_args(argv)
    data = collect(args.seeds, args.scenarios, args.workers)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.with_suffix(".json").write_text(json.dumps(data, indent=1) + "\n")
    args.out.write_text(render(data, args.seeds))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
