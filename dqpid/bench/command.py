"""`dqpid bench [--quick] [--json FILE] [--markdown FILE]`: run the bench, print, write files."""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path
from typing import Any

from dqpid.cli_common import write_json


def add_bench_parser(sub: Any) -> None:
    p = sub.add_parser(
        "bench", help="measure the system side by side (distributed vs in-process, transport, "
        "replay, logger, agent) and check the performance targets",
    )
    p.add_argument("--quick", action="store_true",
                   help="small samples of every measurement (CI: under a minute)")
    p.add_argument("--json", type=Path, default=None, metavar="FILE", help="write the results")
    p.add_argument("--markdown", type=Path, default=None, metavar="FILE",
                   help="write the results page (e.g. docs/benchmarks.md)")
    p.add_argument("--husky", type=Path, default=Path("scenarios/husky.toml"),
                   help="Husky scenario (default scenarios/husky.toml)")
    p.add_argument("--husky-schedule", type=Path, default=Path("scenarios/husky-schedule.toml"),
                   help="Husky set-point schedule, where the learner samples replay "
                        "(default scenarios/husky-schedule.toml)")
    p.add_argument("--quadrotor", type=Path, default=Path("scenarios/quadrotor.toml"),
                   help="quadrotor scenario (default scenarios/quadrotor.toml)")
    p.add_argument("--workdir", type=Path, default=None,
                   help="keep the runs and recordings here (default: a temporary folder)")
    p.set_defaults(func=cmd_bench)


def summary_lines(result: dict[str, Any]) -> list[str]:
    h, t, rp, lg = result["husky_lockstep"], result["rtt"], result["replay"], result["logger"]
    hs = result["husky_schedule_lockstep"]
    step = result["agent"]["step_ms"]
    lines = [
        f"husky lockstep: distributed {h['distributed_wall_s']:.2f} s vs in-process "
        f"{h['inprocess_wall_s']:.2f} s (x{h['ratio']:.2f}), {h['sim_speed_x']:.0f}x real "
        f"time, start-up {h['startup_s']:.2f} s; quadrotor in-process "
        f"{result['quadrotor_lockstep']['sim_speed_x']:.0f}x real time",
        f"husky-schedule lockstep: distributed {hs['distributed_wall_s']:.2f} s vs in-process "
        f"{hs['inprocess_wall_s']:.2f} s (x{hs['ratio']:.2f})",
        f"round trip p50/p99: zenoh {t['zenoh_p50_us']:.0f}/{t['zenoh_p99_us']:.0f} us, bare "
        f"zenoh-python {t['zenoh_raw_p50_us']:.0f}/{t['zenoh_raw_p99_us']:.0f} us, tcp "
        f"{t['tcp_p50_us']:.0f}/{t['tcp_p99_us']:.0f} us",
        f"replay: {rp['inserts_per_s']:,.0f} inserts/s (in-process "
        f"{rp['inprocess_inserts_per_s']:,.0f}), sample p50/p99 {rp['sample_p50_ms']:.2f}/"
        f"{rp['sample_p99_ms']:.2f} ms, an agent's store-and-sample p99 "
        f"{rp['after_insert_p99_ms']:.2f} ms",
        f"logger: {lg['msgs_per_s']:,.0f} msgs/s vs raw mcap {lg['raw_mcap_msgs_per_s']:,.0f} "
        f"(x{lg['ratio']:.2f})",
        "agent step ms: " + ", ".join(f"{int(n):,} centroids {v:.3f}" for n, v in step.items()),
        "peak RSS MiB: " + ", ".join(f"{k} {v:.0f}" for k, v in sorted(result["rss_mb"].items())),
        f"machine: other processes kept {result['load']['other_cores_busy']:.2f} cores busy",
    ]
    for target in result["targets"]:
        verdict = "met" if target["met"] else "MISSED"
        lines.append(f"  [{verdict:>6}] {target['name']}: {target['value']:.4g} "
                     f"{target['op']} {target['bound']:g}")
    return lines


def cmd_bench(args: argparse.Namespace) -> int:
    from dqpid.bench.markdown import render_markdown
    from dqpid.bench.runner import FULL, QUICK, run_bench

    cfg = QUICK if args.quick else FULL
    print(f"dqpid bench ({cfg.mode})", flush=True)
    result = run_bench(cfg, args.husky, args.husky_schedule, args.quadrotor, args.workdir,
                       log=lambda line: print(line, flush=True))
    command = "dqpid " + shlex.join(sys.argv[1:]) if sys.argv[1:2] == ["bench"] else "dqpid bench"
    result["command"] = command
    print("\n".join(summary_lines(result)))
    if args.json is not None:
        write_json(args.json, result)
        print(f"wrote {args.json}")
    if args.markdown is not None:
        args.markdown.parent.mkdir(parents=True, exist_ok=True)
        args.markdown.write_text(render_markdown(result, command))
        print(f"wrote {args.markdown}")
    return 0
