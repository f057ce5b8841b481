"""What every DQPID service process shares: arguments, Zenoh session, liveliness, shutdown.

A service is `main(argv) -> int` around a body `(ctx: ServiceContext) -> int`. `run_service`
parses the common arguments, turns SIGTERM/SIGINT/SIGHUP into `ctx.stop` (a threading.Event
the body's loop polls), opens the session in a with-block (an unclosed session hangs the
interpreter), declares the liveliness token the supervisor waits for, publishes lifecycle
events and always reports `stopped` or `failed` on the way out. The body's loop calls
`ctx.beat()` on every pass, which publishes a Heartbeat at most every HEARTBEAT_S, so the
supervisor can tell a stuck loop from a waiting one (a stuck loop's Zenoh threads keep its
liveliness token alive). Bad input never raises out of a callback; bodies count it in
`ctx.rejects`. A service started by `dqpid run` (SUPERVISOR_PID_ENV set) also stops when its
supervisor is gone, even one killed by SIGKILL that could not stop its children: it finishes
its files as on SIGTERM instead of running on as an orphan.
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import functools
import json
import logging
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from types import FrameType
from typing import Any

import zenoh

from dqpid import __version__, topics
from dqpid.argtypes import endpoint
from dqpid.bus import (
    PASSWORD_ENV,
    TLS_CA_ENV,
    TLS_CERT_ENV,
    TLS_KEY_ENV,
    TLS_MUTUAL_ENV,
    USER_ENV,
    Publisher,
    RejectCounter,
    TlsFiles,
    declare_alive,
    env_credentials,
    env_credentials_file,
    env_tls,
    open_session,
    zenoh_config,
)
from dqpid.errors import BusError, DQPIDError
from dqpid.schemas.messages import Heartbeat, Lifecycle, ServiceState
from dqpid.schemas.scenario import Scenario, load_scenario, scenario_digest
from dqpid.services.standalone import standalone

log = logging.getLogger("dqpid.service")

# `dqpid run` puts its pid here in every child's environment.
SUPERVISOR_PID_ENV = "DQPID_SUPERVISOR_PID"
# The supervisor's own Zenoh user (where the router lets only it start and stop the run);
# its children never see these.
SUPERVISOR_USER_ENV = "DQPID_SUPERVISOR_USER"
SUPERVISOR_PASSWORD_ENV = "DQPID_SUPERVISOR_PASSWORD"
SUPERVISOR_ONLY_ENV = frozenset({SUPERVISOR_USER_ENV, SUPERVISOR_PASSWORD_ENV})
SUPERVISOR_CHECK_S = 0.5  # how often a supervised service looks for its supervisor
PR_SET_PDEATHSIG = 1  # prctl option: the signal to get when the parent exits (linux/prctl.h)
# What the kernel sends when the supervisor exits: not SIGTERM, so the stop handler can say why.
PARENT_DEATH_SIGNAL = signal.SIGHUP
HEARTBEAT_S = 1.0  # a service loop's heartbeat period (the topic table's "1 Hz wall")


@dataclass
class ServiceContext:
    """Handles a service body works with."""

    name: str
    args: argparse.Namespace
    session: zenoh.Session
    stop: threading.Event
    scenario: Scenario | None
    rejects: RejectCounter = field(default_factory=RejectCounter)
    # Service-specific figures reported when the service stops (e.g. replay_skipped).
    counters: dict[str, int] = field(default_factory=dict)
    # Set when the run's RunControl "stop" arrived and --standalone was given (standalone.py).
    run_stopped: threading.Event = field(default_factory=threading.Event)
    _lifecycle: Publisher | None = None
    _heartbeat: Publisher | None = None
    _beats: int = 0
    _next_beat: float = 0.0  # monotonic time of the next heartbeat
    _ready_detail: str | None = None  # the detail of "ready" while it is the latest state
    # Held while a state is published, so a repeated "ready" never follows a later state.
    _state_lock: threading.RLock = field(default_factory=threading.RLock)

    @functools.cached_property
    def scenario_sha256(self) -> str:
        """What every "ready" carries (the scenario never changes while the service runs)."""
        return "" if self.scenario is None else scenario_digest(self.scenario)

    @property
    def run(self) -> str:
        return str(self.args.run)

    @property
    def id(self) -> str:
        return str(self.args.id)

    def lifecycle(self, state: ServiceState, detail: str = "") -> None:
        with self._state_lock:
            self._ready_detail = detail if state == "ready" else None
            if self._lifecycle is not None:
                ready = state == "ready"
                self._lifecycle.put(
                    Lifecycle(
                        service=self.name, id=self.id, state=state, detail=detail,
                        wall_t_ns=time.time_ns(),
                        scenario_sha256=self.scenario_sha256 if ready else "",
                        version=__version__ if ready else "",
                    )
                )

    def beat(self) -> None:
        """Publish a Heartbeat if HEARTBEAT_S have passed since the last one.

        Call it from the service's own loop (never from another thread): a heartbeat means the
        loop still runs. Cheap enough for every pass (one clock read when nothing is due).
        """
        now = time.monotonic()
        if now < self._next_beat or self._heartbeat is None:
            return
        self._next_beat = now + HEARTBEAT_S
        self._beats += 1
        self._heartbeat.put(Heartbeat(service=self.name, id=self.id, seq=self._beats,
                                      wall_t_ns=time.time_ns(), pid=os.getpid()))

    def announce_ready(self) -> None:
        """Repeat the "ready" report if it is still the latest state (--standalone)."""
        with self._state_lock:
            if self._ready_detail is not None:
                self.lifecycle("ready", self._ready_detail)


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
    p.add_argument("--log-level", default="INFO", help="logging level")
    p.add_argument("--standalone", action="store_true",
                   help="started by someone other than `dqpid run` (docker compose, another "
                        "machine): repeat 'ready' until the run starts, stop at its 'stop'")
    return p


def install_stop_handlers(stop: threading.Event, supervisor: int | None = None) -> None:
    """SIGTERM, SIGINT and SIGHUP set `stop`. When the `supervisor` pid is this process's
    parent, SIGHUP is the kernel's `die_with_parent` signal, and is logged so."""
    from_supervisor = supervisor is not None and os.getppid() == supervisor

    def handler(signum: int, frame: FrameType | None) -> None:
        if stop.is_set():
            return  # a repeat: a dying parent signals once per thread it loses
        if signum == PARENT_DEATH_SIGNAL and from_supervisor:
            log.error("the supervisor (pid %d) is gone: stopping", supervisor)
        else:
            log.info("signal %s: stopping", signal.Signals(signum).name)
        # Set it from another thread: this handler runs in the main thread, which may hold the
        # Event's lock right now (inside stop.set(), or inside this handler for an earlier
        # signal); setting it here would then wait for itself for ever.
        threading.Thread(target=stop.set, name="dqpid-stop", daemon=True).start()

    for signum in (signal.SIGTERM, signal.SIGINT, PARENT_DEATH_SIGNAL):
        signal.signal(signum, handler)


def tls_of(args: argparse.Namespace) -> TlsFiles | None:
    """The TLS files a service's arguments name (None: no TLS setting at all)."""
    tls = TlsFiles(args.tls_ca, args.tls_cert, args.tls_key, args.tls_mutual)
    return None if tls == TlsFiles() else tls


def supervisor_pid() -> int | None:
    """The supervisor's pid from the environment (None: not started by `dqpid run`)."""
    text = os.environ.get(SUPERVISOR_PID_ENV, "")
    return int(text) if text.isdigit() and int(text) > 1 else None


def supervisor_gone(pid: int, parent_at_start: int) -> bool:
    """Whether the supervisor `pid` has exited (or this process was re-parented away)."""
    if os.getppid() != parent_at_start:
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    except PermissionError:  # alive, another user's
        return False
    return False


def die_with_parent(signum: int) -> bool:
    """Have Linux send `signum` to this process once its parent exits (prctl); False where
    that is not available. It is kept across exec and survives a SIGKILLed parent."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return int(libc.prctl(PR_SET_PDEATHSIG, int(signum), 0, 0, 0)) == 0
    except (OSError, AttributeError):
        return False


def watch_supervisor(stop: threading.Event, pid: int) -> threading.Thread:
    """Set `stop` once the supervisor is gone.

    When the supervisor is this process's parent (as `dqpid run` starts it), the kernel sends
    PARENT_DEATH_SIGNAL the moment it exits (`die_with_parent`); checking the parent right
    after asking closes the window in which it died first (the stop handler then says why the
    service stops). A daemon thread checks every 0.5 s as well (another launcher in between, or no
    prctl).
    """
    parent = os.getppid()
    if parent == pid and die_with_parent(PARENT_DEATH_SIGNAL) and os.getppid() != parent:
        log.error("the supervisor (pid %d) is gone: stopping", pid)
        stop.set()  # gone before the kernel was asked: no signal will come

    def watch() -> None:
        while not stop.wait(SUPERVISOR_CHECK_S):
            if supervisor_gone(pid, parent):
                log.error("the supervisor (pid %d) is gone: stopping", pid)
                stop.set()
                return

    thread = threading.Thread(target=watch, name="dqpid-supervisor-watch", daemon=True)
    thread.start()
    return thread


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
                Publisher(session, topics.lifecycle(args.run, name, args.id)) as lifecycle, \
                Publisher(session, topics.heartbeat(args.run, name, args.id)) as heartbeat:
            ctx = ServiceContext(name, args, session, stop, scenario, _lifecycle=lifecycle,
                                 _heartbeat=heartbeat)
            ctx.lifecycle("starting")
            on_run_stop = (ctx.run_stopped, stop) if stop_on_run_stop else (ctx.run_stopped,)
            watch = (standalone(session, args.run, ctx.announce_ready, on_run_stop)
                     if args.standalone else contextlib.nullcontext())
            try:
                with watch:
                    code = body(ctx)
            except DQPIDError as exc:
                log.error("%s", exc)
                ctx.lifecycle("failed", str(exc))
                return 1
            except Exception as exc:  # a bug: report it, then exit non-zero with the traceback
                log.exception("unexpected error")
                ctx.lifecycle("failed", f"{type(exc).__name__}: {exc}")
                return 1
            ctx.lifecycle("stopped" if code == 0 else "failed", final_report(ctx, code))
            return code
    except BusError as exc:  # no session (e.g. nothing listens where --connect points)
        print(f"dqpid service {name}: {exc}", file=sys.stderr)
        return 1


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
