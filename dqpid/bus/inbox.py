"""The service loop's inbox: pushed, streamed and blocking sources taken in turn (see Inbox)."""

from __future__ import annotations

import math
import queue
import threading
import time
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Generic, Protocol, TypeVar

import msgspec

from dqpid.errors import BusError

M = TypeVar("M", bound=msgspec.Struct)


@dataclass(frozen=True, slots=True)
class Delivery(Generic[M]):
    """A validated message as the service loop took it from its inbox."""

    key: str
    message: M
    received_wall_ns: int


# What a source's poll (or a pushed sample's conversion) returns for a sample it consumed but
# rejected, or a non-PUT sample: the inbox goes on without waiting.
_SKIP: Any = object()
Poll = Callable[[], Any]  # returns an item, _SKIP, or None when the source is empty
Convert = Callable[[Any], Any]  # a pushed Zenoh sample or query -> an item or _SKIP

# Polling streams: after a pass that found nothing the loop sleeps, doubling from NAP_MIN_S up
# to NAP_ACTIVE_S while items came within ACTIVE_S, else up to NAP_IDLE_S (an idle loop wakes
# a few hundred times a second, a fraction of a percent of a core). A pushed sample wakes the
# loop at once whatever the nap.
NAP_MIN_S = 20e-6
NAP_ACTIVE_S = 200e-6
NAP_IDLE_S = 2e-3
ACTIVE_S = 0.05
STREAM_BURST = 32  # samples taken from one stream per pass: fewer passes, still fair
CHANNEL_CAPACITY = 1 << 16  # samples a stream buffers before Zenoh holds back (BLOCK) its sender
BELL_JOIN_S = 1.0  # how long closing a blocking source waits for its bell thread
WAKE = b"dqpid/inbox-bell"  # attachment of the session-local sample that ends a blocking wait


class Blocking(Protocol):
    """A source the loop can wait in: `poll` never waits, `block` waits until an item (or the
    bell's `_SKIP`), `ring` makes a waiting `block` return. Items are as for `Poll`."""

    def poll(self) -> Any: ...

    def block(self) -> Any: ...

    def ring(self) -> None: ...


class Inbox:
    """Where a service loop receives everything its subscriptions and queryables deliver.

    Two kinds of sources, chosen per subscription:
    - pushed (the default, for the lockstep exchange, control, queries): Zenoh's thread runs a
      callback that only appends the raw sample and wakes the loop, so a waiting loop answers
      within a thread wake-up;
    - streamed (`stream=True`, for high-rate keys: PlantStates into the logger, replay inserts):
      samples wait in Zenoh's bounded channel on the Rust side and no Python runs on Zenoh's
      thread. A callback must take the GIL for every sample and competes with the loop for it:
      on this machine that halved a stream's throughput. The loop polls the channels.
    Either way samples are decoded and validated in the loop's thread as it takes them
    (rejections are counted by the source, never raised), the sources take turns so a flood on
    one does not starve another, and each source's order is kept. It mimics `queue.Queue`
    (`get`, `get_nowait`, `empty`, raising `queue.Empty`), so a loop waits on one object.

    A third kind, for the one key a lockstep loop waits on (the plant's GainCommands, the
    agent's StepResults): a blocking source (`attach_blocking`). The loop waits inside Zenoh's
    channel, so a sample costs one thread wake-up and no Python on Zenoh's thread; measured
    here a callback and a Condition cost about 0.1 ms more per hop. The loop cannot wait on
    two things at once, so a bell thread makes the blocking wait return (`ring`) when a pushed
    sample arrives or the timeout passes. An inbox has at most one blocking source and then no
    streams (the bell would have to poll them).

    One consumer: call get/get_nowait/empty/drain from one thread (callbacks may push from any).
    """

    def __init__(self) -> None:
        self._streams: tuple[Poll, ...] = ()  # replaced, never mutated: safe to iterate
        self._pushed: deque[tuple[Convert, Any]] = deque()
        self._wake = threading.Condition(threading.Lock())
        self._held: deque[Any] = deque()
        self._turn = 0
        self._last_item = time.monotonic()
        self._blocking: Blocking | None = None
        self._bell: threading.Thread | None = None
        # While the loop waits in the blocking source: the monotonic time at which the bell
        # must ring (math.inf: only for a pushed sample); None while it does not wait there.
        self._waiting_until: float | None = None
        # When the bell thread wakes by itself (math.inf: only when notified).
        self._bell_until = math.inf

    def attach(self, poll: Poll) -> None:
        """Poll `poll` for items (a streamed source)."""
        if self._blocking is not None:
            raise BusError("an Inbox with a blocking source takes no streams")
        self._streams = (*self._streams, poll)

    def detach(self, poll: Poll) -> None:
        self._streams = tuple(p for p in self._streams if p != poll)  # bound methods: ==

    def attach_blocking(self, source: Blocking) -> None:
        """Wait in `source` (see the class docstring); starts the bell thread."""
        if self._blocking is not None or self._streams:
            raise BusError("an Inbox takes one blocking source and then no streams")
        self._blocking = source
        self._streams = (source.poll,)
        self._bell = threading.Thread(target=self._ring_when_due, args=(source,),
                                      name="dqpid-inbox-bell", daemon=True)
        self._bell.start()

    def detach_blocking(self, source: Blocking) -> None:
        """Stop waiting in `source` and stop the bell (call it from the loop's thread)."""
        with self._wake:
            if self._blocking is not source:
                return
            self._blocking = None
            self._streams = ()
            self._wake.notify_all()
        bell, self._bell = self._bell, None
        if bell is not None and bell is not threading.current_thread():
            bell.join(timeout=BELL_JOIN_S)

    def _ring_when_due(self, source: Blocking) -> None:
        """The bell thread: ring once per wait, when a pushed sample came or time is up.

        It sleeps until the deadline of the last wait it saw (or was told of), even after that
        wait ended, and a new wait whose deadline is no earlier does not wake it: it reads the
        new deadline when it wakes. A loop that waits with the same timeout each pass therefore
        wakes this thread about once per timeout, not once per wait (each wake-up is one more thread
        competing for a vCPU and the GIL right when the loop's sample arrives).
        """
        while True:
            with self._wake:
                while True:
                    if self._blocking is not source:
                        return
                    until = self._waiting_until
                    now = time.monotonic()
                    if until is not None and (self._pushed or now >= until):
                        self._waiting_until = None
                        break
                    if until is None:  # the loop is busy: keep the old wake-up if still ahead
                        until = self._bell_until if self._bell_until > now else math.inf
                    self._bell_until = until
                    if until == math.inf:
                        self._wake.wait()
                    else:
                        self._wake.wait(until - now)
            source.ring()  # outside the lock: callbacks must never wait for the bell

    def push(self, convert: Convert, raw: Any) -> None:
        """From a callback on any thread: `raw` arrived; the loop converts it when it takes it."""
        with self._wake:
            self._pushed.append((convert, raw))
            self._wake.notify()  # the waiting loop, or the bell if it waits in a blocking source

    def _take(self) -> bool:
        """Move a burst of what has arrived (pushed first, then each stream) to `_held`."""
        came = False
        pushed = self._pushed
        for _ in range(STREAM_BURST):  # pushed sources are the latency-critical ones: first
            if not pushed:
                break
            convert, raw = pushed.popleft()
            came = True
            item = convert(raw)
            if item is not _SKIP:
                self._held.append(item)
        held = self._held
        streams = self._streams  # a blocking source's poll is one of them
        n = len(streams)
        for i in range(n):
            poll = streams[(self._turn + i) % n]
            for _ in range(STREAM_BURST):
                item = poll()
                if item is None:
                    break
                came = True
                if item is not _SKIP:
                    held.append(item)
        if n:
            self._turn = (self._turn + 1) % n
        if came:
            self._last_item = time.monotonic()
        return came

    def get(self, block: bool = True, timeout: float | None = None) -> Any:
        """The next item; queue.Empty if none came within `timeout` (None: wait for ever)."""
        if not block:
            return self.get_nowait()
        deadline = None if timeout is None else time.monotonic() + timeout
        nap = 0.0
        while True:
            if self._held:
                return self._held.popleft()
            if self._take():
                nap = 0.0
                continue
            now = time.monotonic()
            left = None if deadline is None else deadline - now
            if left is not None and left <= 0:
                raise queue.Empty
            if self._blocking is not None:
                self._wait_blocking(self._blocking, deadline)
                continue
            wait: float | None
            if self._streams:
                cap = NAP_ACTIVE_S if now - self._last_item < ACTIVE_S else NAP_IDLE_S
                nap = min(max(2 * nap, NAP_MIN_S), cap)
                wait = nap if left is None else min(nap, left)
            else:
                wait = left  # only pushed sources: sleep until one wakes us
            with self._wake:
                if not self._pushed:
                    self._wake.wait(wait)

    def _wait_blocking(self, source: Blocking, deadline: float | None) -> None:
        """Wait in the blocking source until it yields or the bell rings (pushed/timeout)."""
        with self._wake:
            if self._pushed:
                return
            until = math.inf if deadline is None else deadline
            self._waiting_until = until
            if until < self._bell_until:  # the bell would wake too late for this wait
                self._bell_until = until  # what it sleeps toward at the latest from now on
                self._wake.notify_all()
        try:
            item = source.block()
        finally:
            with self._wake:
                self._waiting_until = None
        if item is not None and item is not _SKIP:
            self._held.append(item)
            self._last_item = time.monotonic()

    def get_nowait(self) -> Any:
        """The next item already received; queue.Empty if there is none."""
        if self.empty():
            raise queue.Empty
        return self._held.popleft()

    def empty(self) -> bool:
        """True if nothing has been received that `get` has not returned yet."""
        while not self._held and self._take():  # a pass may consume only rejected samples
            pass
        return not self._held

    def drain(self) -> list[Any]:
        """Everything received so far that `get` has not returned yet."""
        while self._take():
            pass
        items = list(self._held)
        self._held.clear()
        return items


