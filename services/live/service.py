"""The live service: serves a run over the Foxglove WebSocket protocol while it runs.

Input: `dqpid/<run>/**`, one subscription the loop waits in (as the logger's). Output: a
Foxglove WebSocket server (foxglove-sdk, subprotocol foxglove.sdk.v1) on the scenario's
`services.live` address, `[HOST:]PORT`, loopback unless a host is named: the run's channels
with the recording's JSON Schemas, plus pose, tracking and learning channels
(`dqpid.live_view`). Open it in Foxglove: Open connection → Foxglove WebSocket →
ws://HOST:PORT.

Invariants:
- Read-only: it publishes nothing on the bus but its own lifecycle and heartbeats.
- Its loop only decodes and hands on: the SDK's `log` never blocks on a client, so a slow or
  absent viewer never holds back a publisher's BLOCK put for long (the subscription's channel
  of 65536 samples is drained as fast as the messages come).
- The counts of what it served and refused go into its final Lifecycle (`served`,
  `served:<key under the run>` for the first 60 channels, `channels_not_listed` past them,
  `dropped:<reason>`).
- The server stops on every exit path; a port already taken is one line and exit 1.
"""

from __future__ import annotations

import argparse
import logging
import queue
from collections.abc import Sequence

from dqpid import topics
from dqpid.bus import Inbox, Subscription
from dqpid.errors import ConfigError
from dqpid.live_view import LiveView
from dqpid.schemas.live import live_address
from dqpid.services.context import ServiceContext
from dqpid.services.live.foxglove_sink import FoxgloveSink
from dqpid.services.runtime import common_parser, run_service

log = logging.getLogger("dqpid.services.live")

NAME = "live"
POLL_S = 0.05
_LISTED = 60  # channels counted by name in the final Lifecycle (its detail holds 4096 chars)


def build_parser() -> argparse.ArgumentParser:
    return common_parser(NAME, "Serve a DQPID run live over the Foxglove WebSocket protocol "
                               "(on the scenario's services.live address).", needs_scenario=True)


def body(ctx: ServiceContext) -> int:
    if ctx.scenario is None or not ctx.scenario.services.live:
        raise ConfigError("the live service needs a scenario with services.live = "
                          "\"[HOST:]PORT\" (dqpid run --live PORT sets it)")
    host, port = live_address(ctx.scenario.services.live)
    with FoxgloveSink(host, port, name=f"dqpid {ctx.run}") as sink:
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
                        continue
                    view.publish(d.key, d.message, d.received_wall_ns)
            finally:
                report(ctx, view)
    return 0


def report(ctx: ServiceContext, view: LiveView) -> None:
    served = sum(view.counts.values())
    log.info("served %d messages on %d channels; refused %s", served, len(view.counts),
             view.dropped or "none")
    ctx.counters["served"] = served
    ctx.counters.update({f"dropped:{k}": v for k, v in view.dropped.items()})
    listed = sorted(view.counts.items())
    for topic, n in listed[:_LISTED]:
        ctx.counters[f"served:{topics.relative(topic, ctx.run)}"] = n
    if len(listed) > _LISTED:
        ctx.counters["channels_not_listed"] = len(listed) - _LISTED


def main(argv: Sequence[str] | None = None) -> int:
    return run_service(NAME, build_parser(), body, argv)
