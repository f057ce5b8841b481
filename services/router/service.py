"""A Zenoh router in a Python process: where zenohd is not installable, this routes the run.

It opens one session in router mode (the default `--mode` here) listening on the `--listen`
endpoints (and connecting to any `--connect` ones, e.g. another router), reports "ready" and
then only waits for SIGTERM/SIGINT; the session does the routing. Clients and peers reach the
run through it with `--connect <its endpoint>`. Its log names every service that joins or
leaves (by its liveliness token, of any run: one started with another run id is pointed out).

Access control (for learners on other machines): `--credentials-file FILE` (lines
"user:password") makes the router refuse every session without valid credentials;
`--agent-user USER[=AGENT_ID]`, `--service-user USER` and `--supervisor-user USER` switch on
Zenoh access control built by `bus.access_control_rules` (each user publishes only what its
role publishes: agent users their agent's gain commands, status and replay inserts, an agent
user bound to an id only that agent's; service users the plant data and replay stats; the
run's control and metadata the supervisor users, or the service users when none is named;
unlisted users get nothing); `--acl FILE` instead loads a hand-written Zenoh `access_control`
block (JSON5). The rules filter what crosses the router,
so the sessions it protects must reach each other only through it.

`--credentials FILE` (a run's credentials.json, written by `dqpid run --prepare`): the router
is that run's hub, with its users file, the per-role rules of `dqpid.bus.roles` and, on a
`tls/` endpoint, the hub certificate of the file's tls/ folder (how docker compose runs).

`--standalone` (docker compose, where nobody signals the router): after the run's "stop" the
router keeps routing until no other session of the run holds a liveliness token (so the last
lifecycle reports still reach the supervisor), at most `--linger-s`, then exits.
"""

from __future__ import annotations

import argparse
import logging
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from dqpid import topics
from dqpid.argtypes import positive_float
from dqpid.bus import LivelinessWatch, access_control_rules
from dqpid.bus.roles import credential_rules
from dqpid.bus.run_credentials import TLS_DIR, USERS_FILE, load_credentials
from dqpid.errors import BusError, ConfigError
from dqpid.services.context import ServiceContext
from dqpid.services.runtime import common_parser, run_service

log = logging.getLogger("dqpid.router")
POLL_S = 0.2


def build_parser() -> argparse.ArgumentParser:
    p = common_parser("router", "A Zenoh router for a DQPID run (instead of zenohd).")
    p.set_defaults(mode="router")
    p.add_argument("--credentials-file", type=Path, default=None, metavar="FILE",
                   help="usrpwd dictionary (lines user:password): sessions must authenticate")
    p.add_argument("--agent-user", action="append", default=[], metavar="USER[=AGENT_ID]",
                   help="a user that may publish gain commands (only AGENT_ID's, if given); "
                        "switches access control on (repeatable)")
    p.add_argument("--service-user", action="append", default=[], metavar="USER",
                   help="a user of the plant, replay and logger services: everything but an "
                        "agent's topics (and the run's control, with --supervisor-user) "
                        "(repeatable)")
    p.add_argument("--supervisor-user", action="append", default=[], metavar="USER",
                   help="the only user(s) that may start and stop the run and publish its "
                        "metadata (repeatable)")
    p.add_argument("--acl", type=Path, default=None, metavar="FILE",
                   help="a Zenoh access_control block (JSON5) instead of the rules above")
    p.add_argument("--linger-s", type=positive_float, default=30.0,
                   help="with --standalone: longest wait after the run's stop for the other "
                        "sessions of the run to leave (s)")
    return p


def session_options(args: argparse.Namespace) -> dict[str, Any]:
    """The credentials file and access control of the router's session (ConfigError: usage)."""
    if args.credentials is not None:
        return run_hub_options(args)
    options: dict[str, Any] = {}
    if args.credentials_file is not None:
        if not args.credentials_file.is_file():
            raise ConfigError(f"--credentials-file {args.credentials_file}: not a file")
        options["credentials_file"] = str(args.credentials_file)
    flags = args.agent_user or args.service_user or args.supervisor_user
    if args.acl is not None and flags:
        raise ConfigError("give --acl FILE or --agent-user/--service-user/--supervisor-user, "
                          "not both")
    if args.acl is not None:
        try:
            options["access_control"] = args.acl.read_text(encoding="utf-8")
        except OSError as exc:
            raise ConfigError(f"--acl {args.acl}: cannot read: {exc.strerror}") from None
    elif flags:
        if args.credentials_file is None:  # no user names without usrpwd: all would be denied
            raise ConfigError("--agent-user/--service-user/--supervisor-user need "
                              "--credentials-file FILE")
        agents = dict(_agent_user(text) for text in args.agent_user)
        try:
            options["access_control"] = access_control_rules(
                agents, args.service_user, supervisors=args.supervisor_user)
        except BusError as exc:
            raise ConfigError(str(exc)) from None
    return options


def run_hub_options(args: argparse.Namespace) -> dict[str, Any]:
    """With --credentials (a run's credentials.json, from `dqpid run --prepare`): the router is
    the run's hub, as `dqpid run` is its own: the users file next to it, the per-role rules
    of `dqpid.bus.roles` and, for a tls/ listener, the hub's certificate from its tls/
    folder."""
    if args.acl is not None or args.agent_user or args.service_user or args.supervisor_user:
        raise ConfigError("--credentials makes the rules of the run's roles: give no --acl, "
                          "--agent-user, --service-user or --supervisor-user with it")
    folder = args.credentials.parent
    creds = load_credentials(args.credentials)
    if args.tls_cert is None and (folder / TLS_DIR / "hub.pem").is_file():
        args.tls_cert = str(folder / TLS_DIR / "hub.pem")
        args.tls_key = str(folder / TLS_DIR / "hub.key")
    try:
        rules = credential_rules(creds, args.run)
    except BusError as exc:
        raise ConfigError(str(exc)) from None
    return {"credentials_file": str(folder / USERS_FILE), "access_control": rules}


def _agent_user(text: str) -> tuple[str, str | None]:
    user, sep, agent_id = text.partition("=")
    return user, (agent_id if sep else None)


def body(ctx: ServiceContext) -> int:
    if not ctx.args.listen:
        raise ConfigError("the router needs at least one --listen ENDPOINT")
    log.info("routing on %s (mode %s, zid %s)", ", ".join(ctx.args.listen), ctx.args.mode,
             ctx.session.info.zid())
    ctx.lifecycle("ready", "listening on " + ", ".join(ctx.args.listen))
    own = topics.alive(ctx.run, "router", ctx.id)
    # Every run's tokens, not only --run's: a service started with another run id is named too.
    with LivelinessWatch(ctx.session, topics.wildcard(topics.ALIVE)) as alive:
        sessions = SessionLog(ctx.run, {own})
        while not ctx.stop.wait(POLL_S):
            ctx.beat()
            sessions.update(alive.alive())
            if ctx.args.standalone and ctx.run_stopped.is_set():
                break
        if not ctx.args.standalone:
            return 0
        deadline = time.monotonic() + ctx.args.linger_s
        while not ctx.stop.is_set() and time.monotonic() < deadline:
            now = alive.alive()
            sessions.update(now)
            if not {k for k in now if topics.in_run(k, ctx.run)} - {own}:
                log.info("the run has stopped and every other session has left")
                break
            ctx.stop.wait(POLL_S)
    return 0


class SessionLog:
    """Logs each service that joins or leaves (its liveliness token), so the router's log
    shows who reached the run through it, and who came with another run id."""

    def __init__(self, run: str, ignore: set[str]) -> None:
        self.run, self.ignore, self.seen = run, ignore, frozenset[str]()

    def update(self, alive: frozenset[str]) -> None:
        now = alive - self.ignore
        for key in sorted(now - self.seen):
            name, run = self._describe(key)
            other = "" if run == self.run else f" (this router was started with --run {self.run})"
            log.info("%s joined%s", name, other)
        for key in sorted(self.seen - now):
            log.info("%s left", self._describe(key)[0])
        self.seen = now

    @staticmethod
    def _describe(key: str) -> tuple[str, str]:
        """("<service>/<id> of run <run>", run) of a liveliness token's key."""
        try:
            spec, parts = topics.match(key)
        except BusError:
            return key, ""
        if spec is not topics.ALIVE:
            return key, ""
        return f"{parts['service']}/{parts['id']} of run {parts['run']}", parts["run"]


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    if not parser.parse_args(argv).listen:  # a usage error (exit 2) before anything starts
        parser.error("the router needs at least one --listen ENDPOINT")
    return run_service("router", parser, body, argv, session_options=session_options,
                       stop_on_run_stop=False)
