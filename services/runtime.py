"""What every DQPID service process shares: arguments, Zenoh session, liveliness, lifecycle.

A service is `main(argv) -> int` around a body `(ctx: ServiceContext) -> int` (context.py).
`run_service` parses the common arguments (`common_parser`), turns SIGTERM/SIGINT/SIGHUP and
its supervisor's exit into `ctx.stop` (shutdown.py), opens the session in a with-block (an
unclosed session hangs the interpreter), declares the liveliness token the supervisor waits
for, publishes lifecycle events and always reports `stopped` or `failed` on the way out.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import logging
import sys
import threading
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from dqpid import topics
from dqpid.argtypes import endpoint
from dqpid.bus import (
    PASSWORD_ENV,
    TLS_CA_ENV,
    TLS_CERT_ENV,
    TLS_KEY_ENV,
    TLS_MUTUAL_ENV,
    USER_ENV,
    Publisher,
    Seal,
    TlsFiles,
    declare_alive,
    env_credentials,
    env_credentials_file,
    env_seal,
    env_tls,
    open_session,
    zenoh_config,
)
from dqpid.bus.run_credentials import load_credentials
from dqpid.errors import BusError, DQPIDError, MismatchError
from dqpid.schemas.scenario import load_scenario
from dqpid.services.context import ServiceContext
from dqpid.services.shutdown import install_stop_handlers, supervisor_pid, watch_supervisor
from dqpid.services.standalone import standalone

log = logging.getLogger("dqpid.service")
# The exit code of a service that found the run's parts do not fit (MismatchError): the
# supervisor fails the run with its reason instead of restarting it.
MISMATCH_EXIT = 3


def common_parser(name: str, description: str,
                  needs_scenario: bool = False) -> argparse.ArgumentParser:
    """The flags every service takes; `needs_scenario`: --scenario is required (a usage error
    without it, before any session opens)."""
    p = argparse.ArgumentParser(prog=f"dqpid service {name}", description=description)
    p.add_argument("--run", default="run", help="run id: the key prefix dqpid/<run>/...")
    p.add_argument("--id", default=f"{name}0", help="this instance's id")
    p.add_argument("--scenario", type=Path, default=None, required=needs_scenario,
                   metavar="FILE", help="scenario TOML file")
    p.add_argument("--mode", choices=["peer", "client", "router"], default="peer",
                   help="Zenoh session mode")
    p.add_argument("--listen", action="append", default=[], metavar="ENDPOINT", type=endpoint,
                   help="Zenoh endpoint to listen on, e.g. tcp/127.0.0.1:7447 (repeatable)")
    p.add_argument("--connect", action="append", default=[], metavar="ENDPOINT", type=endpoint,
                   help="Zenoh endpoint to connect to, e.g. tcp/10.0.0.2:7447 (repeatable)")
    user, password = env_credentials()
    p.add_argument("--user", default=user,
                   help=f"Zenoh user name (usrpwd authentication; default ${USER_ENV})")
    p.add_argument("--password", default=password,
                   help=f"Zenoh password (default ${PASSWORD_ENV}, which keeps it out of `ps`)")
    try:
        tls = env_tls() or TlsFiles()
    except BusError as exc:  # e.g. an unreadable $DQPID_TLS_MUTUAL: a usage error (exit 2)
        p.error(str(exc))
    p.add_argument("--tls-ca", default=tls.ca, metavar="PEM",
                   help=f"CA certificate that signs the other side's (tls/ endpoints; default "
                        f"${TLS_CA_ENV})")
    p.add_argument("--tls-cert", default=tls.cert, metavar="PEM",
                   help=f"this session's certificate, needed to listen on tls/ (default "
                        f"${TLS_CERT_ENV})")
    p.add_argument("--tls-key", default=tls.key, metavar="PEM",
                   help=f"the private key of --tls-cert (default ${TLS_KEY_ENV})")
    p.add_argument("--tls-mutual", action=argparse.BooleanOptionalAction, default=tls.mutual,
                   help=f"both sides show certificates signed by --tls-ca (default "
                        f"${TLS_MUTUAL_ENV})")
    p.add_argument("--credentials", type=Path, default=None, metavar="FILE",
                   help="a run's credentials.json (from `dqpid run`): join it as the role "
                        "named by --id, a client of its hub, with its token and CA")
    p.add_argument("--log-level", default="INFO", help="logging level")
    p.add_argument("--standalone", action="store_true",
                   help="started by someone other than `dqpid run` (docker compose, another "
                        "machine): repeat 'ready' until the run starts, stop at its 'stop'")
    return p



def tls_of(args: argparse.Namespace) -> TlsFiles | None:
    """The TLS files a service's arguments name (None: no TLS setting at all)."""
    tls = TlsFiles(args.tls_ca, args.tls_cert, args.tls_key, args.tls_mutual)
    return None if tls == TlsFiles() else tls



Body = Callable[[ServiceContext], int]
# Extra keyword arguments of bus.zenoh_config from a service's own arguments (the router's
# credentials file and access control); it may raise a DQPIDError for a usage error (exit 2).
SessionOptions = Callable[[argparse.Namespace], dict[str, Any]]


def run_service(
    name: str, parser: argparse.ArgumentParser, body: Body, argv: Sequence[str] | None,
    session_options: SessionOptions | None = None, stop_on_run_stop: bool = True,
) -> int:
    """Parse, connect, run the body until it returns or a stop signal; exit code out.

    With --standalone the run's "stop" sets ctx.run_stopped and, unless `stop_on_run_stop`
    is False (the router, which outlives the others), ctx.stop.
    """
    args = parser.parse_args(argv)
    logging.basicConfig(
        level=args.log_level.upper(), stream=sys.stderr,
        # The pid tells a restarted service's lines from its earlier process's in one log.
        format=f"%(asctime)s {name}[{args.id} pid %(process)d] %(levelname)s %(message)s",
    )
    stop = threading.Event()
    supervisor = supervisor_pid()
    install_stop_handlers(stop, supervisor)
    if supervisor is not None:
        watch_supervisor(stop, supervisor)
    try:
        seal = join_with_credentials(args)
        scenario = load_scenario(args.scenario) if args.scenario else None
        extra = session_options(args) if session_options is not None else {}
        extra.setdefault("credentials_file", env_credentials_file())
        cfg = zenoh_config(args.mode, args.listen, args.connect,
                           user=args.user, password=args.password, tls=tls_of(args), **extra)
        topics.check_id(args.run, "run id")
        topics.check_id(args.id, "service id")
    except DQPIDError as exc:
        print(f"dqpid service {name}: {exc}", file=sys.stderr)
        return 2
    try:
        with open_session(cfg) as session, declare_alive(session, args.run, name, args.id), \
                Publisher(session, topics.lifecycle(args.run, name, args.id),
                          seal=seal) as lifecycle, \
                Publisher(session, topics.heartbeat(args.run, name, args.id)) as heartbeat:
            ctx = ServiceContext(name, args, session, stop, scenario, seal=seal,
                                 _lifecycle=lifecycle, _heartbeat=heartbeat)
            ctx.lifecycle("starting")
            on_run_stop = (ctx.run_stopped, stop) if stop_on_run_stop else (ctx.run_stopped,)
            watch = (standalone(session, args.run, ctx.announce_ready, on_run_stop, seal)
                     if args.standalone else contextlib.nullcontext())
            try:
                with watch:
                    code = body(ctx)
            except DQPIDError as exc:
                log.error("%s", exc)
                ctx.lifecycle("failed", str(exc))
                return MISMATCH_EXIT if isinstance(exc, MismatchError) else 1
            except Exception as exc:  # a bug: report it, then exit non-zero with the traceback
                log.exception("unexpected error")
                ctx.lifecycle("failed", f"{type(exc).__name__}: {exc}")
                return 1
            ctx.lifecycle("stopped" if code == 0 else "failed", final_report(ctx, code))
            return code
    except BusError as exc:  # no session (e.g. nothing listens where --connect points)
        print(f"dqpid service {name}: {exc}", file=sys.stderr)
        return 1


def join_with_credentials(args: argparse.Namespace) -> Seal | None:
    """Apply --credentials (a run's credentials.json) to `args`; the run's seal, if any.

    The file gives this role's user and password (unless --user is given), the hub to connect
    to as a client (unless --connect/--listen are), its CA (unless --tls-ca is) and the run's
    token; without it the token comes from $DQPID_RUN_TOKEN (set by `dqpid run`).
    """
    if args.credentials is None:
        return env_seal()
    creds = load_credentials(args.credentials)
    if args.user is None:
        role = creds.role(args.id)
        args.user, args.password = role.user, role.password
    if not args.connect and not args.listen:
        args.mode, args.connect = "client", [creds.hub]
    ca = (creds.tls or {}).get("root_ca_certificate")
    if ca is not None and args.tls_ca is None:
        args.tls_ca = str(args.credentials.parent / ca)  # relative to the file: a copied folder
    return creds.seal()


def final_report(ctx: ServiceContext, code: int) -> str:
    """The detail of the last lifecycle event: exit code, rejects by reason, counters (JSON)."""
    return json.dumps(
        {"exit_code": code, "rejected": ctx.rejects.snapshot(), "counters": ctx.counters},
        sort_keys=True,
    )


def pre_parse_index(argv: Sequence[str] | None) -> int:
    """The --index value, read before the full parse so that a default id can follow it."""
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--index", type=int, default=0)
    known, _ = pre.parse_known_args(argv)
    return max(int(known.index), 0)
