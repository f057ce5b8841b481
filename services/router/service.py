"""A Zenoh router in a Python process: where zenohd is not installable, this routes the run.

It opens one session in router mode (the default `--mode` here) listening on the `--listen`
endpoints (and connecting to any `--connect` ones, e.g. another router), reports "ready" and
then only waits for SIGTERM/SIGINT; the session does the routing. Clients and peers reach the
run through it with `--connect <its endpoint>`.
"""

from __future__ import annotations

import argparse
import logging
from collections.abc import Sequence

from dqpid.errors import ConfigError
from dqpid.services.runtime import ServiceContext, common_parser, run_service

log = logging.getLogger("dqpid.router")
POLL_S = 0.2


def build_parser() -> argparse.ArgumentParser:
    p = common_parser("router", "A Zenoh router for a DQPID run (instead of zenohd).")
    p.set_defaults(mode="router")
    return p


def body(ctx: ServiceContext) -> int:
    if not ctx.args.listen:
        raise ConfigError("the router needs at least one --listen ENDPOINT")
    log.info("routing on %s (mode %s, zid %s)", ", ".join(ctx.args.listen), ctx.args.mode,
             ctx.session.info.zid())
    ctx.lifecycle("ready", "listening on " + ", ".join(ctx.args.listen))
    while not ctx.stop.wait(POLL_S):
        pass
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_service("router", build_parser(), body, argv)
