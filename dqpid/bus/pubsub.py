"""Publishers, subscriptions, queryables and queries on the topic table's keys, with the
payload type and QoS the table gives each, decoded and validated in the loop."""

from __future__ import annotations

import contextlib
import threading
import time
from dataclasses import dataclass
from typing import Any, Generic

import zenoh

from dqpid import topics
from dqpid.bus.inbox import _SKIP, CHANNEL_CAPACITY, WAKE, Convert, Delivery, Inbox, M
from dqpid.bus.seal import Seal
from dqpid.errors import BusError, MessageError
from dqpid.schemas.messages import (
    TYPES_BY_TAG,
    EncodedSampleReply,
    Message,
    decode_message,
    encode_message,
)

ENCODING = "application/msgpack"
_CONGESTION = {"block": zenoh.CongestionControl.BLOCK, "drop": zenoh.CongestionControl.DROP}
_RELIABILITY = {"reliable": zenoh.Reliability.RELIABLE,
                "best_effort": zenoh.Reliability.BEST_EFFORT}


def _undeclare(entity: Any) -> None:
    # Zenoh's stubs leave undeclare()/drop() unannotated; calling them through Any keeps mypy
    # strict elsewhere.
    entity.undeclare()


def _drop(query: Any) -> None:
    query.drop()


def publisher_matched(publisher: Any) -> bool:
    """Whether a Zenoh publisher has a matching subscriber now."""
    # zenoh 1.10 returns a MatchingStatus object here (always truthy), not the bool its stub says.
    return bool(publisher.matching_status.matching)


class RejectCounter:
    """Thread-safe counts of rejected payloads by reason (MessageError reasons)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._counts: dict[str, int] = {}

    def add(self, reason: str, n: int = 1) -> None:
        with self._lock:
            self._counts[reason] = self._counts.get(reason, 0) + n

    def snapshot(self) -> dict[str, int]:
        with self._lock:
            return dict(self._counts)

    def total(self) -> int:
        with self._lock:
            return sum(self._counts.values())


class Publisher:
    """Publishes messages on one key with the QoS and payload type the topic table gives it.

    With `seal` every sample carries its seal as attachment (see `dqpid.bus.seal`).
    """

    def __init__(self, session: zenoh.Session, key: str, seal: Seal | None = None) -> None:
        spec, _ = topics.match(key)
        if spec.kind != "pubsub":
            raise BusError(f"{key!r} is a {spec.kind} key, not a publish/subscribe topic")
        self.key = key
        self._seal = seal
        self._payload = TYPES_BY_TAG[spec.payload]
        self._pub = session.declare_publisher(
            key, encoding=zenoh.Encoding(ENCODING), congestion_control=_CONGESTION[spec.congestion],
            reliability=_RELIABILITY[spec.reliability],
        )

    @property
    def congestion_control(self) -> zenoh.CongestionControl:
        return self._pub.congestion_control

    def put(self, msg: Message) -> None:
        if type(msg) is not self._payload:
            raise BusError(f"{self.key} carries {self._payload.__name__}, "
                           f"not {type(msg).__name__}")
        data = encode_message(msg)
        if self._seal is None:
            self._pub.put(data)
        else:
            self._pub.put(data, attachment=self._seal.of(self.key, data))

    def wait_matched(self, timeout_s: float) -> bool:
        """Wait until a subscriber matches this key (True) or the timeout passes (False)."""
        deadline = time.monotonic() + timeout_s
        while not publisher_matched(self._pub):
            if time.monotonic() >= deadline:
                return False
            time.sleep(0.01)
        return True

    def close(self) -> None:
        _undeclare(self._pub)

    def __enter__(self) -> Publisher:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class Subscription(Generic[M]):
    """Receives every sample on `key` into `inbox`, decoded and validated there (never raises).

    A malformed sample is counted in `rejects` by reason and skipped. `stream=True` for a
    high-rate key: samples wait in Zenoh's channel (up to `capacity`, then BLOCK publishers
    wait) until the loop polls them, instead of a callback per sample. `wait=True` for the one
    key a lockstep loop waits on: the loop blocks in Zenoh's channel (see `Inbox`).
    """

    def __init__(
        self, session: zenoh.Session, key: str, expected: type[M] | None = None, *,
        inbox: Inbox | None = None, rejects: RejectCounter | None = None,
        stream: bool = False, wait: bool = False, capacity: int = CHANNEL_CAPACITY,
        seal: Seal | None = None,
    ) -> None:
        if stream and wait:
            raise BusError("a subscription is streamed or waited in, not both")
        self.key = key
        self.expected = expected
        self.inbox = inbox if inbox is not None else Inbox()
        self.rejects = rejects if rejects is not None else RejectCounter()
        self._seal = seal
        self._stream = stream
        self._waited: _WaitedChannel | None = None
        self._sub: Any  # a channel subscriber (try_recv) or a callback subscriber
        if wait:
            self._waited = _WaitedChannel(session, key, self._convert, self.inbox, capacity)
            self._sub = self._waited.subscriber
            try:
                self.inbox.attach_blocking(self._waited)
            except BusError:
                self._waited.close()
                raise
        elif stream:
            self._sub = session.declare_subscriber(key, zenoh.handlers.FifoChannel(capacity))
            self.inbox.attach(self._poll)
        else:
            inbox_ = self.inbox
            convert = self._convert
            self._sub = session.declare_subscriber(key, lambda s: inbox_.push(convert, s))

    def _poll(self) -> Delivery[M] | None:
        try:
            sample = self._sub.try_recv()
        except zenoh.ZError:  # closed from another thread while the loop looked
            return None
        return None if sample is None else self._convert(sample)

    def _convert(self, sample: zenoh.Sample) -> Delivery[M]:
        if sample.kind != zenoh.SampleKind.PUT:
            return _SKIP
        data = sample.payload.to_bytes()
        if self._seal is not None:
            attachment = sample.attachment
            if not self._seal.check(str(sample.key_expr), data,
                                    None if attachment is None else attachment.to_bytes()):
                self.rejects.add("unsealed")
                return _SKIP
        try:
            msg: Any = decode_message(data, self.expected)
        except MessageError as exc:
            self.rejects.add(exc.reason)
            return _SKIP
        return Delivery(str(sample.key_expr), msg, time.time_ns())

    def close(self) -> None:
        if self._waited is not None:
            self.inbox.detach_blocking(self._waited)
            self._waited.close()
            return
        if self._stream:
            self.inbox.detach(self._poll)
        _undeclare(self._sub)

    def __enter__(self) -> Subscription[M]:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class _WaitedChannel:
    """A subscription's Zenoh channel as an Inbox's blocking source.

    The bell is a session-local put on the same key (it never leaves this session), marked by
    its attachment so the loop drops it; `ring` runs on the inbox's bell thread, never in a
    Zenoh callback.
    """

    def __init__(self, session: zenoh.Session, key: str, convert: Convert, inbox: Inbox,
                 capacity: int) -> None:
        self._convert, self._inbox = convert, inbox
        self.subscriber: Any = session.declare_subscriber(key,
                                                          zenoh.handlers.FifoChannel(capacity))
        self._bell: Any = session.declare_publisher(
            key, congestion_control=zenoh.CongestionControl.DROP,
            allowed_destination=zenoh.Locality.SESSION_LOCAL)

    def _item(self, sample: zenoh.Sample) -> Any:
        attachment = sample.attachment
        if attachment is not None and attachment.to_bytes() == WAKE:
            return _SKIP
        return self._convert(sample)

    def poll(self) -> Any:
        try:
            sample = self.subscriber.try_recv()
        except zenoh.ZError:  # closed
            return None
        return None if sample is None else self._item(sample)

    def block(self) -> Any:
        try:
            sample = self.subscriber.recv()
        except zenoh.ZError:  # closed under the loop: wait on the inbox's other sources
            self._inbox.detach_blocking(self)
            return _SKIP
        return self._item(sample)

    def ring(self) -> None:
        with contextlib.suppress(zenoh.ZError):  # closed while ringing
            self._bell.put(b"", attachment=WAKE)

    def close(self) -> None:
        _undeclare(self._bell)
        _undeclare(self.subscriber)


@dataclass(frozen=True, slots=True)
class PendingQuery(Generic[M]):
    """A validated request waiting for the service loop's reply (exactly one reply or decline).

    The reply goes out on the query's own key (a queryable may serve a wildcard), which is
    also the key the service checks the request's claims against.
    """

    query: zenoh.Query
    reply_key: str  # the query's key
    message: M

    def reply(self, msg: Message | EncodedSampleReply) -> None:
        """Send the one reply and finalize the query (the querier stops waiting)."""
        try:
            self.query.reply(self.reply_key, encode_message(msg), encoding=zenoh.Encoding(ENCODING))
        finally:
            _drop(self.query)

    def decline(self) -> None:
        """Finalize without a reply (e.g. at shutdown): the querier's request ends at once."""
        _drop(self.query)


class QueryServer(Generic[M]):
    """A queryable whose requests are pushed into `inbox`; the loop decodes and answers them.

    A malformed request is counted in `rejects` and finalized at once (the querier is not left
    waiting for its timeout); a valid one becomes a PendingQuery the loop must answer.
    """

    def __init__(
        self, session: zenoh.Session, key: str, expected: type[M], *,
        inbox: Inbox | None = None, rejects: RejectCounter | None = None,
        seal: Seal | None = None,
    ) -> None:
        spec = topics.spec_of(key)
        if spec.kind != "query":
            raise BusError(f"{key!r} is a {spec.kind} key, not a queryable")
        self.key = key
        self.expected = expected
        self.inbox = inbox if inbox is not None else Inbox()
        self.rejects = rejects if rejects is not None else RejectCounter()
        self._seal = seal
        inbox_, convert = self.inbox, self._convert
        self._queryable = session.declare_queryable(key, lambda q: inbox_.push(convert, q))

    def _convert(self, query: zenoh.Query) -> PendingQuery[M]:
        payload = query.payload
        data = payload.to_bytes() if payload is not None else b""
        if self._seal is not None:
            attachment = query.attachment
            if not self._seal.check(str(query.key_expr), data,
                                    None if attachment is None else attachment.to_bytes()):
                self.rejects.add("unsealed")
                _drop(query)
                return _SKIP
        try:
            msg = decode_message(data, self.expected)
        except MessageError as exc:
            self.rejects.add(exc.reason)
            _drop(query)
            return _SKIP
        return PendingQuery(query, str(query.key_expr), msg)

    def close(self) -> None:
        _undeclare(self._queryable)

    def __enter__(self) -> QueryServer[M]:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def request(
    session: zenoh.Session, key: str, msg: Message, expected: type[M], *, timeout_s: float,
    seal: Seal | None = None,
) -> M:
    """Send one query and return the first valid reply; BusError if none arrives in time.

    With `seal` the query carries its seal (a sealed QueryServer refuses it otherwise).
    Blocking: call it from a service loop, never from a callback.
    """
    started = time.monotonic()
    sent = encode_message(msg)
    attachment = None if seal is None else seal.of(key, sent)
    replies = session.get(key, payload=sent, timeout=timeout_s, attachment=attachment,
                          congestion_control=zenoh.CongestionControl.BLOCK)
    problems: list[str] = []
    timed_out = False
    for reply in replies:
        if reply.ok is None:
            text = reply.err.payload.to_bytes() if reply.err else b"?"
            if text == b"Timeout":  # what Zenoh answers when the timeout ends a held query
                timed_out = True
            else:
                problems.append(f"error reply: {text!r}")
            continue
        data: bytes = reply.ok.payload.to_bytes()
        try:
            answer: M = decode_message(data, expected)
        except MessageError as exc:
            problems.append(f"rejected reply ({exc.reason}): {exc.detail}")
            continue
        return answer
    if problems:
        raise BusError(f"query {key!r} expected a {expected.__name__}: {'; '.join(problems)}")
    if timed_out:
        raise BusError(f"query {key!r}: no {expected.__name__} within {timeout_s} s (a service "
                       "took the query and did not answer in time)")
    # Zenoh ends a query at once when nothing serves its key, or when the queryable dropped it
    # unanswered.
    raise BusError(f"query {key!r} ended after {(time.monotonic() - started) * 1e3:.0f} ms "
                   f"without a {expected.__name__}: no service took it, or it refused it (is "
                   "the service running and connected? its log says why it refused)")


