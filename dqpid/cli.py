"""The `dqpid` command: one entry point, one sub-command per task.

Every sub-command is `main`-style: it returns an exit code, prints results to stdout and one
clear line to stderr for a user error (exit 2) or a fault of the machine (a full disk, a
read-only file system, permissions: exit 1), never a traceback.
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, get_args

from dqpid import __version__, service_kinds
from dqpid.argtypes import (
    live_view_address,
    non_negative_int,
    positive_float,
    positive_int,
    step_count,
)
from dqpid.cli_common import (
    check_out_dir,
    fail,
    fleet_lines,
    format_summary,
    run_still_going,
    scenario_notes,
    scenario_with_args,
    variant_list,
    write_json,
)
from dqpid.cli_run import _add_external_args, cmd_compose_secrets, cmd_run
from dqpid.core.params import PresetName
from dqpid.errors import DQPIDError, OutputError, Stopped
from dqpid.schemas.plant import EXTERNAL
from dqpid.schemas.scenario import Scenario

# dqpid.inprocess.Baseline (not imported here: it loads MuJoCo; a test checks they agree)
BASELINES = ("fixed-initial", "fixed-tuned", "fixed-autotune", "adaptive")


def _add_run_args(p: argparse.ArgumentParser, default_out: str) -> None:
    p.add_argument("scenario", help="scenario TOML file, e.g. scenarios/husky.toml")
    p.add_argument("--out", type=Path, default=None,
                   help=f"output folder (default {default_out})")
    p.add_argument("--seed", type=non_negative_int, default=None,
                   help="override the scenario's seed")
    p.add_argument("--steps", type=step_count, default=None,
                   help="override the number of learning steps")
    p.add_argument(
        "--preset", choices=get_args(PresetName), default=None, help="learner preset"
    )


def sim_progress(scenario: Scenario, baseline: str | None,
                 quiet: bool) -> Callable[[int, dict[str, Any]], None]:
    """`dqpid sim`'s progress: a line every tenth of the run, its sim time (an autotune prefix
    included, and then where learning time starts) and the learner's state (a baseline has
    none: its line names it instead)."""
    from dqpid.plants.autotune import autotune_prefix_s, sim_time_text

    every = max(1, scenario.steps // 10)
    prefix_s = autotune_prefix_s(scenario, baseline)  # the steps count learning time after it

    def progress(step: int, info: dict[str, Any]) -> None:
        if quiet or not ((step + 1) % every == 0 or step + 1 == scenario.steps):
            return
        head = (f"  step {step + 1:>5}/{scenario.steps} "
                f"({sim_time_text(step + 1, scenario.step_s, prefix_s)})")
        if baseline is not None:
            print(f"{head}  baseline {baseline}", flush=True)
            return
        reward = sum(info["reward"]) / len(info["reward"])
        print(f"{head}  reward {reward:+.3f}  eps {info['epsilon']:.3f}"
              f"  depth {info['max_depth']}  tables {info['tables']}", flush=True)

    return progress


def cmd_sim(args: argparse.Namespace) -> int:
    from dqpid.inprocess import run_inprocess

    scenario = scenario_with_args(args.scenario, args.seed, args.steps, args.preset)
    if scenario.plant.kind == EXTERNAL:  # before it says where it would write
        from dqpid.plants.registry import NO_SIMULATOR

        return fail(NO_SIMULATOR)
    out: Path = args.out or Path("runs") / f"{scenario.name}-sim"
    check_out_dir(out)  # before the work, not after it
    from dqpid.services.supervisor.outdir import set_aside_earlier

    aside = set_aside_earlier(out)  # an earlier run's (or sim's) files are kept, not overwritten
    if aside is not None:
        print(f"dqpid sim: moved the earlier run's files in {out} to {aside}")
    progress = sim_progress(scenario, args.baseline, args.quiet)
    print(f"dqpid sim {args.scenario} -> {out}", flush=True)
    for note in scenario_notes(scenario):
        print(note, file=sys.stderr, flush=True)
    previous = signal.signal(signal.SIGTERM, _raise_stopped)  # SIGTERM stops it as Ctrl-C does
    try:
        if args.record:
            from dqpid.inprocess_recording import record_inprocess
            from dqpid.recording import RECORDING_FILE

            result = record_inprocess(scenario, out / RECORDING_FILE, baseline=args.baseline,
                                      progress=progress)
        else:
            result = run_inprocess(scenario, baseline=args.baseline, progress=progress)
    finally:
        signal.signal(signal.SIGTERM, previous)
    out.mkdir(parents=True, exist_ok=True)
    write_json(out / "summary.json", result.summary)
    result.trace.save(out / "trace.npz")
    print(format_summary(result.summary))
    files = [out / "summary.json", out / "trace.npz", *([out / "run.mcap"] if args.record else [])]
    print(f"wrote {', '.join(map(str, files[:-1]))} and {files[-1]}")
    if "stopped" in result.summary:  # Ctrl-C or SIGTERM: what ran is kept and summarised
        code = 143 if "SIGTERM" in result.summary["stopped"] else 130
        return fail(f"stopped {result.summary['stopped']} (the files cover those steps)", code)
    return 0


def _raise_stopped(signum: int, frame: object) -> None:
    raise Stopped(signal.Signals(signum).name)


def cmd_report(args: argparse.Namespace) -> int:
    from dqpid.analysis.report import build_report

    try:
        pair = {} if args.plant is None else {"plant_id": args.plant}
        report = build_report(args.recording, args.out, **pair)
    except OSError as exc:  # an unreadable recording, an output folder that cannot be written
        return fail(f"{exc.filename or args.recording}: {exc.strerror or exc}", 1)
    print(f"dqpid report {args.recording} -> {report.out}")
    src = Path(args.recording)
    going = run_still_going(src if src.is_dir() else src.parent)
    if going:  # the warnings below would read as if it had stopped where the file ends
        print(f"  note: {going}: this report covers it up to the last chunk its logger "
              f"flushed (about once a second)")
    for warning in report.warnings:
        print(f"  warning: {warning}")
    print(format_summary(report.metrics))
    for line in fleet_lines(report.metrics):  # the pairs its first block points at
        print(line)
    print(f"wrote {report.html}, {report.metrics_json.name} and {len(report.figures)} figures")
    return 0


def cmd_recover(args: argparse.Namespace) -> int:
    from dqpid.recording import RECORDING_FILE
    from dqpid.recovery import Recovery, recover, recover_parts

    src: Path = args.file
    going = run_still_going(src if src.is_dir() else src.parent)
    if going and args.out is None:  # in place it would move the file its logger still writes
        return fail(f"{src}: {going}: its logger is still writing the recording, which "
                    f"`dqpid run` recovers itself at the end if need be; to read it now, "
                    f"`dqpid report` it or recover a copy with --out FILE")
    if src.is_dir():
        if args.out is not None:
            return fail(f"--out: {src} is a folder; give one file to write elsewhere")
        if not (src / RECORDING_FILE).is_file():
            return fail(f"{src}: a folder without {RECORDING_FILE}")
        done: list[Recovery] = recover_parts(src / RECORDING_FILE)
        if not done:
            print(f"dqpid recover: every part of {src / RECORDING_FILE} is complete already")
    elif not src.is_file():
        return fail(f"{src}: no such file")
    else:
        one = recover(src, args.out)
        if not one.rewritten:
            print(f"dqpid recover: {src} is complete already (footer and summary read); "
                  "nothing written")
        done = [one] if one.rewritten else []
    for r in done:
        skipped = (f"; {r.attachments_skipped} attachments not carried over"
                   if r.attachments_skipped else "")
        print(f"dqpid recover: wrote {r.path}: a complete MCAP with {r.messages} messages on "
              f"{r.channels} channels and {r.metadata} metadata records; {r.lost_bytes} of "
              f"{r.source_bytes} bytes after the last intact record were lost{skipped}")
        if r.torn_copy is not None:
            print(f"dqpid recover: the torn original is kept as {r.torn_copy}")
    return 0


def cmd_compare(args: argparse.Namespace) -> int:
    from dqpid.analysis.compare import (
        STANDARD_VARIANTS,
        aggregate,
        check_simulated,
        markdown_table,
        resolve_variants,
        run_compare,
        table_notes,
    )

    if args.list:
        print(variant_list())
        return 0
    if args.scenario is None:
        return fail("compare needs a SCENARIO file (or --list)")
    scenario = scenario_with_args(args.scenario, None, args.steps, None)
    names = ([n.strip() for n in args.variants.split(",")] if args.variants is not None
             else list(STANDARD_VARIANTS))
    if not all(names):
        return fail(f"--variants {args.variants!r}: an empty variant name")
    variants = resolve_variants(names)
    seeds = range(args.seed_start, args.seed_start + args.seeds)
    out: Path = args.out or Path("runs") / f"{scenario.name}-compare"
    check_simulated(scenario)  # before it says what it will run
    print(f"dqpid compare {scenario.name}: {plural(len(variants), 'variant')} x "
          f"{plural(args.seeds, 'seed')}")
    results = run_compare(scenario, variants, seeds, steps=args.steps, workers=args.workers,
                          dask=args.dask)
    agg = aggregate(results)
    for measure, label in (("metrics", "filtered signal"), ("metrics_raw", "raw signal")):
        print(f"\n{scenario.name}, {label} (mean ± std over seeds {seeds.start}..{seeds.stop - 1})")
        print(markdown_table(agg, measure))
    print("\n" + "\n".join(table_notes(agg)))
    write_json(out / "compare.json", {"scenario": scenario.name, "aggregate": agg, "runs": results})
    print(f"\nwrote {out / 'compare.json'}")
    return 0


SERVICES = service_kinds.SERVICE_KINDS


def cmd_service(args: argparse.Namespace) -> int:
    """Forward the remaining arguments to `dqpid.services.<name>.service.main`."""
    import importlib

    try:
        module = importlib.import_module(service_kinds.kind(args.name).module + ".service")
    except ImportError as exc:
        return fail(f"service {args.name!r} is not available: {exc}")
    code: int = module.main(list(args.args))
    return code


def _add_service_parser(sub: Any) -> None:
    p = sub.add_parser(
        "service",
        help="run one service of a distributed run (what the supervisor starts)",
        description="Run one DQPID service process: " + ", ".join(SERVICES) + ". "
        "`dqpid service NAME --help` shows that service's options.",
    )
    p.add_argument("name", choices=SERVICES, metavar="NAME", help=" | ".join(SERVICES))
    p.add_argument("args", nargs=argparse.REMAINDER, help="the service's own arguments")
    p.set_defaults(func=cmd_service)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="dqpid", description="Double Q-PID: online RL tuning of PID controllers"
    )
    parser.add_argument("--version", action="version", version=f"dqpid {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    p = sub.add_parser("sim", help="run a scenario in one process (plant + PID + learner)")
    _add_run_args(p, "runs/<name>-sim")
    p.add_argument(
        "--baseline",
        choices=BASELINES,
        default=None,
        help="no learning: hold gains fixed (fixed-initial: the gains the learner starts from, "
        "its random draw, the scenario's initial_gains or their autotune; fixed-tuned: grid "
        "search; fixed-autotune: the relay's), or adapt them online (adaptive: RLS + SIMC PI)",
    )
    p.add_argument("--quiet", action="store_true", help="no progress lines")
    p.add_argument(
        "--record", action="store_true", help="also record the run to OUT/run.mcap (as `run` does)"
    )
    p.set_defaults(func=cmd_sim, writes_run=True)

    p = sub.add_parser("run", help="run a scenario as separate processes over Zenoh")
    _add_run_args(p, "runs/<name>; an earlier run's files there move to OUT/previous-<ns>/")
    p.add_argument(
        "--mode",
        choices=["lockstep", "realtime"],
        default=None,
        help="lockstep: the plant waits for the learner; realtime: its own clock",
    )
    p.add_argument("--live", type=live_view_address, default=None, metavar="[HOST:]PORT",
                   help="serve the run to Foxglove while it runs (services.live), on loopback "
                        "unless HOST is given: open ws://HOST:PORT in Foxglove; beyond "
                        "loopback wss://HOST:PORT/?token=<live_token of OUT/credentials.json> "
                        "(open ws:// with --insecure)")
    p.add_argument("--pace", type=positive_float, default=None, metavar="X",
                   help="lockstep: run at most X times real time, e.g. 10 (services.pace); "
                        "results are the same at any pace")
    p.add_argument("--against", choices=BASELINES, default=None,
                   help="then run this baseline of the same scenario in process (as dqpid sim "
                        "--baseline) and print its IAE beside the run's")
    p.add_argument("--quiet", action="store_true", help="no progress line")
    p.add_argument("--insecure", action="store_true",
                   help="an open bus: no credentials, access rules or TLS (for third-party "
                        "tools on the bus); seals and step checks still guard the run")
    _add_external_args(p)
    p.set_defaults(func=cmd_run, writes_run=True)

    p = sub.add_parser("compare", help="compare presets and baselines over seeds (in-process)")
    p.add_argument("scenario", nargs="?", default=None, help="scenario TOML file")
    p.add_argument("--list", action="store_true", help="list the variants and exit")
    p.add_argument("--seeds", type=positive_int, default=5, help="number of seeds")
    p.add_argument("--seed-start", type=non_negative_int, default=1, help="first seed")
    p.add_argument(
        "--variants",
        default=None,
        help="comma-separated variant names, or base+key=value (e.g. "
        "recommended+grid=additive); default: the standard set; see --list",
    )
    p.add_argument("--steps", type=step_count, default=None,
                   help="override the learning steps")
    p.add_argument("--workers", type=positive_int, default=None,
                   help="parallel processes (default: cores; with --dask local: its workers)")
    p.add_argument("--dask", default=None, metavar="ADDRESS",
                   help="run the runs as tasks on the Dask scheduler at ADDRESS (e.g. "
                        "tcp://10.0.0.1:8786; every worker needs DQPID installed), or 'local' "
                        "for a LocalCluster on this machine")
    p.add_argument("--out", type=Path, default=None,
                   help="output folder for compare.json (default runs/<name>-compare)")
    p.set_defaults(func=cmd_compare)
    _add_service_parser(sub)

    p = sub.add_parser(
        "compose-secrets", help="fresh credentials for docker compose profiles (Compose secrets)",
        description="Write OUT/<profile>/: every role's user and password, a CA and the "
                    "router's certificate, one file per role (0600), which docker-compose.yml "
                    "grants each container only its own of. Run it before `docker compose "
                    "--profile P up` (in the image: `docker compose run --rm secrets`).")
    p.add_argument("profiles", nargs="*", metavar="PROFILE",
                   help="profiles (scenario file names without .toml); default every one")
    p.add_argument("--scenarios", type=Path, default=Path("scenarios"),
                   help="the folder of scenario files (default scenarios)")
    p.add_argument("--out", type=Path, default=Path("secrets"),
                   help="the secrets folder docker-compose.yml reads (default secrets, "
                        "compose's ${DQPID_SECRETS:-./secrets})")
    p.set_defaults(func=cmd_compose_secrets)

    p = sub.add_parser(
        "report", help="figures, metrics.json and report.html of a recorded run (MCAP only)"
    )
    p.add_argument("recording", type=Path, metavar="RUN", help="RUN.mcap or a run folder")
    p.add_argument("--out", type=Path, default=None,
                   help="output folder (default RUN_DIR/report, RUN_DIR/report-ID for --plant)")
    p.add_argument("--plant", default=None, metavar="ID",
                   help="draw only this plant and its agent (a fleet's report without it "
                        "draws every pair, figures named with their plant id)")
    p.set_defaults(func=cmd_report)

    p = sub.add_parser(
        "recover", help="rewrite a torn recording (e.g. its logger was killed) as a complete "
                        "indexed MCAP",
        description="Read FILE up to its last intact record and write it again with MCAP's "
                    "summary and footer, so every MCAP tool opens it (as `mcap recover` does). "
                    "In place unless --out is given, keeping the torn original as FILE.torn "
                    "(FILE.torn2, ... if there is one already); a run folder recovers every "
                    "torn part.")
    p.add_argument("file", type=Path, metavar="FILE", help="an MCAP file or a run folder")
    p.add_argument("--out", type=Path, default=None, help="write here instead of in place")
    p.set_defaults(func=cmd_recover)

    from dqpid.bench.command import add_bench_parser

    add_bench_parser(sub)
    return parser


def plural(n: int, word: str) -> str:
    return f"{n} {word}" + ("" if n == 1 else "s")


def stdout_closed() -> int:
    """Exit as a pipeline's writer does when its reader has gone (128 + SIGPIPE), without a
    second error when Python flushes the closed stdout at exit."""
    from dqpid.reader_gone import to_devnull

    to_devnull(sys.stdout)
    return 141  # 128 + SIGPIPE


def main(argv: Sequence[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    from dqpid.reader_gone import reader_may_leave

    # a run goes on when the reader of its output leaves (`| head`): its files are the point
    stdout = reader_may_leave() if getattr(args, "writes_run", False) else contextlib.nullcontext()
    try:
        with stdout:
            code: int = args.func(args)
    except OutputError as exc:  # the machine (disk, permissions), not the input
        return fail(str(exc), 1)
    except DQPIDError as exc:
        return fail(str(exc))
    except BrokenPipeError:  # whoever read our output stopped (`| head`): nothing went wrong
        return stdout_closed()
    except OSError as exc:  # one not foreseen: still one line, and the machine's fault
        return fail(f"{exc.filename or 'I/O'}: {exc.strerror or exc}", 1)
    except KeyboardInterrupt:
        return fail("interrupted", 130)
    return code


if __name__ == "__main__":
    sys.exit(main())
