"""`dqpid run` (and `dqpid compose-secrets`): the distributed run from the command line.

A plain run starts every service here and supervises it (services/supervisor/run.py); with
`--prepare` or `--external` someone else starts them (docker compose, other machines). Errors
in the command or the scenario are one line and exit 2, before anything starts. A stop signal
ends a run with 128 + its number (130 SIGINT, 143 SIGTERM), during its `--against` baseline
too: the baseline is abandoned and the run's results are kept.
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import socket
import sys
from collections.abc import Iterator
from pathlib import Path
from types import FrameType
from typing import TYPE_CHECKING, Any

from dqpid.argtypes import endpoint
from dqpid.cli_common import (
    check_out_dir,
    fail,
    format_summary,
    scenario_notes,
    scenario_with_args,
    with_service_overrides,
    write_json,
)
from dqpid.errors import ConfigError, OutputError
from dqpid.schemas.scenario import Scenario

if TYPE_CHECKING:
    from dqpid.baseline_comparison import BaselineWatch
    from dqpid.inprocess import Baseline

INSECURE_WARNING = ("warning: --insecure: the run's bus is open (no credentials, access rules or "
                    "TLS): anyone who reaches it can read it and publish on it")

def live_view_line(address: str, out: Path, insecure: bool) -> str:
    """What the console says of the live view: the URL to open, with `<live_token>` where the
    token goes. The token itself stays in credentials.json (0600): a console is often not
    private (tee'd to a log, a CI job, a shared terminal or screen, an issue pasted)."""
    from dqpid.schemas.live import live_address
    from dqpid.services.supervisor.certificates import WILDCARDS, is_loopback

    host, port = live_address(address)
    hint = ""
    if host in WILDCARDS:  # bound to every address: a viewer opens one of them, e.g. the name
        host = socket.gethostname()
        if _resolves_to_loopback_only(host):  # the name (and the certificate) is no use there
            hint = (f"; {host} names only loopback on this machine: for a viewer elsewhere, "
                    f"name one of its addresses (--live ADDRESS:{port})")
    shown = f"[{host}]" if ":" in host else host
    head = "live view: in Foxglove, Open connection -> Foxglove WebSocket -> "
    if is_loopback(host):
        return f"{head}ws://{shown}:{port}"
    if insecure:
        return f"{head}ws://{shown}:{port} (open to anyone who reaches it: --insecure{hint})"
    return (f"{head}wss://{shown}:{port}/?token=<live_token> (live_token: in "
            f"{out / 'credentials.json'}; the certificate's CA: {out / 'tls' / 'ca.pem'}{hint})")


def live_port_held(address: str) -> str:
    """Why the live view could not listen at `address` ("" if it can): another program
    holding the port is the common case, said before the run starts rather than by a failed
    live service once it has. (It can still be taken in between; the service then fails.)"""
    from dqpid.schemas.live import live_address

    host, port = live_address(address)
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    with socket.socket(family, socket.SOCK_STREAM) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)  # as a server binds
        try:
            probe.bind((host, port))
        except OSError as exc:
            return (f"--live {address}: cannot listen there ({exc.strerror or exc}); another "
                    f"program may hold port {port}: choose another (--live {host}:PORT)")
    return ""


def _resolves_to_loopback_only(host: str) -> bool:
    from dqpid.services.supervisor.certificates import is_loopback

    try:
        found = {info[4][0] for info in socket.getaddrinfo(host, None)}
    except OSError:  # unresolvable: nothing better to suggest than the name
        return False
    return bool(found) and all(is_loopback(str(a)) for a in found)


PACE_HINT = ("note: a lockstep run without --pace is over in seconds; to watch it live, hold "
             "it to a multiple of real time with --pace X (e.g. --pace 10)")


def cmd_run(args: argparse.Namespace) -> int:
    from dqpid.schemas.scenario import check_launchable, with_overrides
    from dqpid.services.supervisor.summary import run_and_summarise

    scenario = scenario_with_args(args.scenario, args.seed, args.steps, args.preset)
    try:  # before anything is printed: a scenario error is one line naming the file
        if args.mode:
            scenario = with_overrides(scenario, mode=args.mode)
        scenario = with_service_overrides(scenario, live=args.live, pace=args.pace)
        check_launchable(scenario)
    except ConfigError as exc:
        return fail(f"{args.scenario}: {exc}")
    out: Path = args.out or Path("runs") / scenario.name
    check_out_dir(out)
    given = [f"--{k}" for k in ("seed", "steps", "preset", "mode") if getattr(args, k) is not None]
    if scenario.services.remote_agents and given and not (args.prepare or args.external):
        return fail(f"{', '.join(given)} would change only this machine's copy of the scenario; "
                    f"its remote agents read their own: change the file on every machine")
    if args.against and scenario.plant.kind == "external":  # known before the run, not after
        return fail(f"--against {args.against} runs the baseline on a simulator of the plant; "
                    f"plant kind 'external' has none here")
    if args.against and (args.prepare or args.external):  # it would be dropped unsaid
        flag = "--prepare" if args.prepare else "--external"
        return fail(f"--against is not taken with {flag} (the run's services are started "
                    f"elsewhere); compare with `dqpid sim SCENARIO --baseline {args.against}`")
    if args.credentials is not None and (args.insecure or not args.external):
        return fail("--credentials FILE is for --external, without --insecure")
    if args.prepare or args.external:
        return cmd_run_external(args, scenario, out)
    if scenario.services.live and (held := live_port_held(scenario.services.live)):
        return fail(held)  # before anything starts or says where to connect
    print(f"dqpid run {args.scenario} ({scenario.mode}) -> {out}", flush=True)
    for note in scenario_notes(scenario):
        print(note, file=sys.stderr, flush=True)
    if args.insecure:
        print(INSECURE_WARNING, file=sys.stderr, flush=True)
    if scenario.services.pace and scenario.plant.kind == "external":
        print(f"warning: services.pace {scenario.services.pace:g} is ignored: a plant of one's "
              f"own runs at its own speed (pace it there)", file=sys.stderr, flush=True)
    if scenario.services.live:
        print(live_view_line(scenario.services.live, out, args.insecure), flush=True)
        if scenario.mode == "lockstep" and not scenario.services.pace:
            print(PACE_HINT, file=sys.stderr, flush=True)
    code, summary = run_and_summarise(scenario, out, progress=not args.quiet,
                                      insecure=args.insecure)
    if args.against and code == 0 and "metrics" in summary:
        code = run_against(summary, scenario, args.against, out)
    return _report_run(summary, out, code)


def run_against(summary: dict[str, Any], scenario: Scenario, baseline: Baseline,
                out: Path) -> int:
    """Run the baseline beside a completed run into summary["against"]; 0, or 128 + the signal
    that abandoned it (then summary["against_abandoned"] says so)."""
    from dqpid.baseline_comparison import (
        BaselineAbandoned,
        BaselineWatch,
        abandoned,
        compare_to_baseline,
    )

    with contextlib.suppress(OutputError):  # _report_run writes it again and says why not
        write_json(out / "summary.json", summary)  # the run's results, whatever comes next
    watch = BaselineWatch()
    try:
        with stop_signals_abandon(watch):  # before the line: a signal after it is never missed
            print(f"against {baseline}: running the same scenario and seed in process "
                  f"({scenario.steps} steps; Ctrl-C abandons it and keeps the run's results)",
                  file=sys.stderr, flush=True)
            result = compare_to_baseline(summary, scenario, baseline, watch)
    except BaselineAbandoned:
        pass
    if watch.signum is not None:  # (one that came as it ended abandons it too)
        summary["against_abandoned"] = abandoned(baseline, watch.signum, watch, scenario.steps)
        return 128 + watch.signum
    summary["against"] = result
    return 0


@contextlib.contextmanager
def stop_signals_abandon(watch: BaselineWatch) -> Iterator[None]:
    """SIGINT and SIGTERM inside the block set `watch.signum` and raise BaselineAbandoned at
    once (the supervisor's handler, still installed after the run, only notes a stop that
    nobody waits for any more). At once, not only at the next step (where `watch` raises
    too): the baseline holds nothing to close, and `fixed-tuned` may spend seconds in a grid
    search before its first step. The first signal puts the handlers back as they were, so a
    second one cannot cut the first one's exit."""
    from dqpid.baseline_comparison import BaselineAbandoned

    before: dict[int, Any] = {}

    def restore() -> None:
        for signum, handler in before.items():
            signal.signal(signum, handler)

    def abandon(signum: int, frame: FrameType | None) -> None:
        watch.signum = signum
        restore()
        raise BaselineAbandoned(signum)

    for signum in (signal.SIGINT, signal.SIGTERM):
        before[signum] = signal.signal(signum, abandon)
    try:
        yield
    finally:
        restore()


def _add_external_args(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("services started elsewhere (docker compose, other machines)")
    g.add_argument("--prepare", action="store_true",
                   help="only write OUT/scenario.toml for them (an earlier run's files in OUT "
                        "move to OUT/previous-<ns>/) and exit; with --run-id and --connect "
                        "(the router's endpoint; default services.router) also the run's "
                        "credentials (OUT/credentials.json; not with --insecure)")
    g.add_argument("--external", action="store_true",
                   help="start no services: wait for the ones the scenario names (run with "
                        "--run RUN_ID --scenario OUT/scenario.toml), start, watch, stop and "
                        "summarise the run")
    g.add_argument("--run-id", default=None,
                   help="the run id the services were given (default services.run_id)")
    g.add_argument("--connect", action="append", default=[], metavar="ENDPOINT", type=endpoint,
                   help="--external: Zenoh endpoint to connect to, e.g. tcp/router:7447")
    g.add_argument("--listen", action="append", default=[], metavar="ENDPOINT", type=endpoint,
                   help="--external: Zenoh endpoint to listen on, e.g. tcp/0.0.0.0:7447")
    g.add_argument("--credentials", type=Path, default=None, metavar="FILE",
                   help="--external: the supervisor's credentials (a run's credentials.json "
                        "or its credentials-supervisor.json; default OUT/credentials.json if "
                        "there is one)")


def cmd_run_external(args: argparse.Namespace, scenario: Scenario, out: Path) -> int:
    from dqpid.services.supervisor.external import run_external
    from dqpid.services.supervisor.prepare import prepare

    run_id = args.run_id or scenario.services.run_id
    if args.prepare:
        # With the router's endpoint and the run id known, the run's credentials too.
        hub = None if args.insecure else (args.connect or [scenario.services.router or None])[0]
        path = prepare(scenario, out, run_id, hub)
        secured = " and credentials.json" if hub is not None and run_id else ""
        print(f"dqpid run --prepare: wrote {path}{secured}", flush=True)
        return 0
    if not run_id:
        return fail("--external needs --run-id ID (or services.run_id): the id the services "
                    "were started with")
    print(f"dqpid run {args.scenario} ({scenario.mode}, services started elsewhere, run "
          f"{run_id}) -> {out}", flush=True)
    if args.insecure:
        print(INSECURE_WARNING, file=sys.stderr, flush=True)
    code, summary = run_external(scenario, out, run_id, connect=args.connect,
                                 listen=args.listen, progress=not args.quiet,
                                 insecure=args.insecure, credentials=args.credentials)
    return _report_run(summary, out, code)


def cmd_compose_secrets(args: argparse.Namespace) -> int:
    from dqpid.services.supervisor.compose_secrets import chosen_profiles, make_secrets

    check_out_dir(args.out)
    made = make_secrets(args.out, chosen_profiles(args.scenarios, args.profiles))
    for profile, creds in made.items():
        print(f"{profile}: fresh credentials for {', '.join(creds.roles)} in "
              f"{args.out / profile}", flush=True)
    return 0


def _report_run(summary: dict[str, Any], out: Path, code: int) -> int:
    from dqpid.services.supervisor.summary import final_line, report_lines

    try:
        write_json(out / "summary.json", summary)
    except OutputError as exc:  # e.g. the disk that filled up during the run
        summary["failed"] = "; ".join(filter(None, (summary.get("failed"), str(exc))))
        code = code or 1
    if "metrics" in summary:
        print(format_summary(summary))
    if "against" in summary:
        from dqpid.baseline_comparison import comparison_lines

        print("\n".join(comparison_lines(summary["against"])))
    print("\n".join(report_lines(summary, out)), flush=True)
    if "against_abandoned" in summary and not summary.get("failed"):  # the baseline did not
        from dqpid.baseline_comparison import abandoned_line

        print(abandoned_line(summary["against_abandoned"], out, code), file=sys.stderr,
              flush=True)
    elif code != 0:  # the last line says what went wrong, whatever was printed before
        print(final_line(summary, out, code), file=sys.stderr, flush=True)
    return code
