"""`--standalone`: a service started by someone other than `dqpid run` (docker compose, a
person on another machine), supervised by `dqpid run --external`.

Under `dqpid run` the supervisor's session is up before it starts a child, so it sees every
lifecycle event, and it signals each child at the end. Started elsewhere neither holds:

- the supervisor may join after a service reported "ready", so until the run's "start"
  arrives the service repeats its last "ready" report every `ANNOUNCE_S`;
- nobody sends SIGTERM, so the run's "stop" sets the given events (normally ctx.stop): logger,
  replay and router end with the run, and `docker compose up` returns.

Invariants: the Zenoh callback only enqueues (bus.Subscription); one watcher thread republishes
and sets the events. Only "start"/"stop" for this service's own run count; anything else on the
control key is ignored here (the service's own control subscription, where it has one, counts
what it refuses; this one adds nothing to its rejects).
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import zenoh

from dqpid import topics
from dqpid.bus import Inbox, RejectCounter, Seal, Subscription
from dqpid.schemas.messages import RunControl

log = logging.getLogger("dqpid.service")
ANNOUNCE_S = 1.0
POLL_S = 0.1

# Publishes the service's last "ready" report again (a no-op before there is one).
Announce = Callable[[], None]


def _watch(
    inbox: Inbox, run: str, done: threading.Event,
    announce: Announce, on_stop: tuple[threading.Event, ...],
) -> None:
    started, announced = False, time.monotonic()
    while not done.is_set():
        if not started and time.monotonic() - announced >= ANNOUNCE_S:
            announce()
            announced = time.monotonic()
        try:
            msg = inbox.get(timeout=POLL_S).message
        except queue.Empty:
            continue
        if msg.run_id != run:
            continue
        if msg.action == "start":
            started = True
        elif msg.action == "stop":
            log.info("the run is stopping (its supervisor's stop, --standalone)")
            for event in on_stop:
                event.set()
            return


@contextmanager
def standalone(
    session: zenoh.Session, run: str, announce: Announce, on_stop: tuple[threading.Event, ...],
    seal: Seal | None = None,
) -> Iterator[None]:
    """While the block runs: announce readiness until the run starts, set `on_stop` at its stop."""
    inbox = Inbox()
    done = threading.Event()
    with Subscription(session, topics.control(run), RunControl, inbox=inbox,
                      rejects=RejectCounter(), seal=seal):
        watcher = threading.Thread(target=_watch, args=(inbox, run, done, announce, on_stop),
                                   name="standalone", daemon=True)
        watcher.start()
        try:
            yield
        finally:
            done.set()
            watcher.join(timeout=1.0)
