"""A tiny service for the round-trip bench: answers each GainCommand with a StepResult.

It is built like the plant service (the `runtime.run_service` skeleton, a loop that waits in
its GainCommand subscription's channel through an Inbox, decodes and publishes), minus the
simulation: on
GainCommand(step=k) for `plant0` it publishes a StepResult(step=k+1) with one learning step's
ticks on `plant/plant0/step`, BLOCK and reliable as the topic table says. So a round trip
measured against it is what one lockstep exchange costs in transport and codec alone.

Run: `python -m dqpid.bench.zenoh_echo --run R --listen EP --connect EP`.
"""

from __future__ import annotations

import queue
import sys
import time
from collections.abc import Sequence

import msgspec

from dqpid import topics
from dqpid.bench.samples import AGENT, PLANT, step_result
from dqpid.bus import Inbox, Publisher, Subscription
from dqpid.schemas.messages import GainCommand
from dqpid.services.context import ServiceContext
from dqpid.services.runtime import common_parser, run_service

NAME = "bench-echo"
POLL_S = 0.05


def body(ctx: ServiceContext) -> int:
    inbox = Inbox()
    template = step_result(1)
    echoed = 0
    with Subscription(ctx.session, topics.agent_gains(ctx.run, AGENT), GainCommand, inbox=inbox,
                      rejects=ctx.rejects, wait=True), \
            Publisher(ctx.session, topics.plant_step(ctx.run, PLANT)) as steps:
        steps.wait_matched(10.0)
        ctx.lifecycle("ready")
        while not ctx.stop.is_set():
            try:
                cmd = inbox.get(timeout=POLL_S).message
            except queue.Empty:
                continue
            if cmd.plant_id != PLANT:
                ctx.rejects.add("wrong_plant")
                continue
            steps.put(msgspec.structs.replace(template, step=cmd.step + 1,
                                              wall_t_ns=time.time_ns()))
            echoed += 1
    ctx.counters["echoed"] = echoed
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    return run_service(NAME, common_parser(NAME, "Echo GainCommand -> StepResult (bench)."),
                       body, argv)


if __name__ == "__main__":
    sys.exit(main())
