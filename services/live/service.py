"""The live service: serves a run over the Foxglove WebSocket protocol while it runs.

Input: `dqpid/<run>/**`, one subscription the loop waits in (as the logger's). Output: a
Foxglove WebSocket server (foxglove-sdk, subprotocol foxglove.sdk.v1) on the scenario's
`services.live` address, `[HOST:]PORT`, loopback unless a host is named: the run's channels
with the recording's JSON Schemas, plus pose, tracking and learning channels
(`dqpid.live_view`). Open it in Foxglove: Open connection → Foxglove WebSocket →
ws://HOST:PORT.

Who may watch: on loopback anyone on this machine, as any loopback port. Beyond loopback only
a viewer whose URL carries the run's live token (`wss://HOST:PORT/?token=<live_token>`,
from $DQPID_LIVE_TOKEN, which `dqpid run` sets, or --credentials' `live_token`), checked by a
`TokenGate` in front of the SDK, over wss with --view-cert/--view-key (`dqpid run` passes the
run's `tls/live.pem`); `--open` (what
`dqpid run --insecure` passes) serves beyond loopback to anyone, and says so.

Invariants:
- Read-only: it publishes nothing on the bus but its own lifecycle and heartbeats.
- Latched: a viewer that subscribes to a channel gets its newest message at once (a run's
  RunMetadata goes out once), within one loop pass (`resent` counts them).
- Its loop only decodes and hands on: the SDK's `log` never blocks on a client, so a slow or
  absent viewer never holds back a publisher's BLOCK put for long (the subscription's channel
  of 65536 samples is drained as fast as the messages come).
- The counts of what it served and refused go into its final Lifecycle (`served`, `resent`,
  `served:<key under the run>` for the first 60 channels, `channels_not_listed` past them,
  `dropped:<reason>`; behind the gate `viewers_admitted` and `viewers_refused:<reason>`).
- The token is never logged or published: the URLs it reports hold `<live_token>`.
- The server stops on every exit path; a port already taken is one line and exit 1.
"""

from __future__ import annotations

import argparse
import logging
import os
import queue
import ssl
from collections.abc import Sequence

from dqpid import topics
from dqpid.bus import Inbox, Subscription
from dqpid.bus.run_credentials import LIVE_TOKEN_ENV, load_credentials
from dqpid.errors import ConfigError, LiveViewError
from dqpid.live_view import LiveView
from dqpid.schemas.live import live_address
from dqpid.services.context import ServiceContext
from dqpid.services.live.foxglove_sink import FoxgloveSink
from dqpid.services.live.token_gate import TokenGate
from dqpid.services.runtime import common_parser, run_service
from dqpid.services.supervisor.certificates import is_loopback

log = logging.getLogger("dqpid.services.live")

NAME = "live"
POLL_S = 0.05
_LISTED = 60  # channels counted by name in the final Lifecycle (its detail holds 4096 chars)


def build_parser() -> argparse.ArgumentParser:
    p = common_parser(NAME, "Serve a DQPID run live over the Foxglove WebSocket protocol "
                            "(on the scenario's services.live address).", needs_scenario=True)
    g = p.add_argument_group("viewers beyond loopback")
    g.add_argument("--open", action="store_true",
                   help="admit anyone who reaches the address (no token; an --insecure run)")
    g.add_argument("--view-cert", default=None, metavar="PEM",
                   help="serve wss with this certificate (dqpid run: OUT/tls/live.pem)")
    g.add_argument("--view-key", default=None, metavar="PEM",
                   help="the private key of --view-cert")
    return p


def admission(args: argparse.Namespace, host: str) -> tuple[str | None, ssl.SSLContext | None]:
    """(token, TLS) a viewer of `host` needs: none on loopback or with --open; beyond it the
    run's live token (LiveViewError if there is none) and, if given, the view certificate."""
    if is_loopback(host):
        return None, None
    if args.open:
        log.warning("the live view on %s admits anyone who reaches it (--open: an --insecure "
                    "run); prefer an SSH tunnel to a loopback live view", host)
        return None, None
    token = os.environ.get(LIVE_TOKEN_ENV) or (
        load_credentials(args.credentials).live_token if args.credentials else "")
    if not token:
        raise LiveViewError(f"the live view on {host} (beyond loopback) needs the run's live "
                            f"token (${LIVE_TOKEN_ENV}, or --credentials with a live_token), "
                            f"or --open to admit anyone")
    if args.view_cert is None:
        return token, None
    tls = ssl.SSLContext(ssl.PROTOCOL_TLS_SERVER)
    try:
        tls.load_cert_chain(args.view_cert, args.view_key)
    except (OSError, ssl.SSLError) as exc:
        raise LiveViewError(f"cannot load the live view's certificate {args.view_cert}: "
                            f"{exc}") from None
    return token, tls


def body(ctx: ServiceContext) -> int:
    if ctx.scenario is None or not ctx.scenario.services.live:
        raise ConfigError("the live service needs a scenario with services.live = "
                          "\"[HOST:]PORT\" (dqpid run --live PORT sets it)")
    host, port = live_address(ctx.scenario.services.live)
    token, tls = admission(ctx.args, host)
    with FoxgloveSink(host, port, name=f"dqpid {ctx.run}", token=token, tls=tls) as sink:
        view = LiveView(sink, ctx.run, ctx.scenario.dofs)
        inbox = Inbox()
        with Subscription(ctx.session, topics.everything(ctx.run), None, inbox=inbox,
                          rejects=ctx.rejects, wait=True):
            ctx.lifecycle("ready", f"serving {sink.url}")
            log.info("serving run %s on %s (Foxglove: open connection, %s)", ctx.run, sink.url,
                     sink.url)
            try:
                while not ctx.stop.is_set():
                    ctx.beat()
                    try:
                        d = inbox.get(timeout=POLL_S)
                    except queue.Empty:
                        d = None
                    if d is not None:
                        view.publish(d.key, d.message, d.received_wall_ns)
                    view.resend(sink.subscribed())
            finally:
                report(ctx, view)
    if sink.gate is not None:  # stopped with the sink: its counts are final
        report_viewers(ctx, sink.gate)
    return 0


def report_viewers(ctx: ServiceContext, gate: TokenGate) -> None:
    refused = sum(gate.refused.values())
    log.info("viewers: %d admitted, %d refused%s", gate.admitted, refused,
             "" if not refused else " (" + ", ".join(f"{k} {v}" for k, v in
                                                      sorted(gate.refused.items())) + ")")
    ctx.counters["viewers_admitted"] = gate.admitted
    ctx.counters.update({f"viewers_refused:{k}": v for k, v in gate.refused.items()})


def report(ctx: ServiceContext, view: LiveView) -> None:
    served = sum(view.counts.values())
    log.info("served %d messages on %d channels; refused %s", served, len(view.counts),
             view.dropped or "none")
    ctx.counters["served"] = served
    ctx.counters["resent"] = view.resent
    ctx.counters.update({f"dropped:{k}": v for k, v in view.dropped.items()})
    listed = sorted(view.counts.items())
    for topic, n in listed[:_LISTED]:
        ctx.counters[f"served:{topics.relative(topic, ctx.run)}"] = n
    if len(listed) > _LISTED:
        ctx.counters["channels_not_listed"] = len(listed) - _LISTED


def main(argv: Sequence[str] | None = None) -> int:
    return run_service(NAME, build_parser(), body, argv)
