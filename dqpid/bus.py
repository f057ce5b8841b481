"""Thin helpers over Zenoh 1.x: config, sessions, publishers, subscriptions, queries, liveliness.

Invariants:
- A session is only opened as a context manager (`with open_session(cfg) as session:`): an
  unclosed Zenoh session keeps the interpreter from exiting.
- Multicast scouting is off unless asked for; peers find each other through explicit endpoints
  (loopback in tests), so parallel test runs on one machine never discover each other.
- Publishers take congestion control, reliability and payload type from the topic table
  (`dqpid.topics`): BLOCK + reliable for everything that must arrive, since Zenoh's default
  DROP lost 35-46 % of a fast stream here.
- Callbacks run on Zenoh's threads; they only decode, validate and enqueue into a `queue.Queue`
  (never block, never call Zenoh), and count rejected payloads by reason in a `RejectCounter`
  instead of raising. The service loop does the work.
"""

from __future__ import annotations

import json
import os
import queue
import socket
import threading
import time
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any, Generic, Literal, TypeVar

import msgspec
import zenoh

from dqpid import topics
from dqpid.errors import BusError, MessageError
from dqpid.schemas.messages import TYPES_BY_TAG, Message, decode_message, encode_message

M = TypeVar("M", bound=msgspec.Struct)
ENCODING = "application/msgpack"
_CONGESTION = {"block": zenoh.CongestionControl.BLOCK, "drop": zenoh.CongestionControl.DROP}
_RELIABILITY = {"reliable": zenoh.Reliability.RELIABLE,
                "best_effort": zenoh.Reliability.BEST_EFFORT}


# Where services and the supervisor read Zenoh credentials when no --user/--password is given
# (a password on a command line is visible to every local user in `ps`). Zenoh's usrpwd is
# all-or-nothing per link: a session with credentials only links to listeners that check them
# (a credentials file), and such a listener refuses sessions without. So every session of a
# secured host gets all three.
USER_ENV = "DQPID_ZENOH_USER"
PASSWORD_ENV = "DQPID_ZENOH_PASSWORD"
CREDENTIALS_FILE_ENV = "DQPID_ZENOH_CREDENTIALS_FILE"


def env_credentials() -> tuple[str | None, str | None]:
    """(user, password) from $DQPID_ZENOH_USER / $DQPID_ZENOH_PASSWORD (None when unset)."""
    return os.environ.get(USER_ENV) or None, os.environ.get(PASSWORD_ENV) or None


def env_credentials_file() -> str | None:
    """$DQPID_ZENOH_CREDENTIALS_FILE: the usrpwd dictionary a listening session checks."""
    return os.environ.get(CREDENTIALS_FILE_ENV) or None


def zenoh_config(
    mode: Literal["peer", "client", "router"] = "peer",
    listen: Iterable[str] = (),
    connect: Iterable[str] = (),
    *,
    multicast_scouting: bool = False,
    user: str | None = None,
    password: str | None = None,
    credentials_file: str | None = None,
    access_control: Mapping[str, Any] | str | None = None,
) -> zenoh.Config:
    """A Zenoh config with explicit endpoints (e.g. "tcp/127.0.0.1:7447").

    user/password authenticate this session to its peers (usrpwd); a listening side checks
    incoming peers against `credentials_file` (lines "user:password") and refuses every
    session without valid credentials. `access_control` is Zenoh's `access_control` block (a
    mapping, e.g. from `access_control_rules`, or JSON5 text): on a router it filters what the
    sessions that reach the run through it may publish, subscribe and query.
    """
    if (user is None) != (password is None):
        raise BusError("zenoh_config: give both user and password, or neither")
    cfg = zenoh.Config()
    cfg.insert_json5("mode", json.dumps(mode))
    cfg.insert_json5("listen/endpoints", json.dumps(list(listen)))
    cfg.insert_json5("connect/endpoints", json.dumps(list(connect)))
    cfg.insert_json5("scouting/multicast/enabled", json.dumps(multicast_scouting))
    if user is not None:
        cfg.insert_json5("transport/auth/usrpwd/user", json.dumps(user))
        cfg.insert_json5("transport/auth/usrpwd/password", json.dumps(password))
    if credentials_file is not None:
        cfg.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(credentials_file))
    if access_control is not None:
        text = access_control if isinstance(access_control, str) else json.dumps(access_control)
        try:
            cfg.insert_json5("access_control", text)
        except zenoh.ZError as exc:  # Zenoh checks every key and value of the block here
            raise BusError(f"invalid access_control block: {exc}") from exc
    return cfg


# Everything a DQPID session does besides publishing: declaring subscribers, queryables and
# liveliness tokens, querying and replying. Zenoh 1.x ACL message names.
_OBSERVE = ("declare_subscriber", "declare_queryable", "query", "reply", "liveliness_token",
            "declare_liveliness_subscriber", "liveliness_query")


def access_control_rules(
    agents: Mapping[str, str | None], services: Iterable[str] = (), *, run: str | None = None,
) -> dict[str, Any]:
    """A Zenoh `access_control` block for a router: only agents may publish gain commands.

    `agents` maps a user name to the agent id whose `agent/<id>/gains` it may publish (None:
    any agent's); `services` are the other services' user names (plant, replay, logger,
    supervisor). Everyone listed may subscribe, query, reply and declare liveliness anywhere
    under `dqpid/`, and publish on every DQPID topic except gains. Anything else, and every
    session whose user is not listed, is denied (default_permission "deny"). `run` limits
    the rules to one run id (default: every run). Only traffic that crosses the router is
    filtered: sessions must reach each other through it (client mode, or peers whose own
    endpoints the others cannot reach).
    """
    services = tuple(services)
    users = [*agents, *services]
    if not agents or len(set(users)) != len(users) or not all(_user_ok(u) for u in users):
        raise BusError(f"access_control_rules: need at least one agent user and distinct, "
                       f"non-empty user names without ':', got agents {sorted(agents)}, "
                       f"services {sorted(services)}")
    fixed = {} if run is None else {"run": run}
    everything = f"dqpid/{topics.check_id(run, 'run id')}/**" if run else "dqpid/**"
    publish = [topics.wildcard(spec, **fixed) for spec in topics.TOPICS
               if spec.kind == "pubsub" and spec is not topics.AGENT_GAINS]
    rules: list[dict[str, Any]] = [
        _rule("dqpid-observe", _OBSERVE, ["ingress", "egress"], [everything]),
        _rule("dqpid-deliver", ["put"], ["egress"], [everything]),
        _rule("dqpid-publish", ["put"], ["ingress"], publish),
    ]
    subjects: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []
    base = ["dqpid-observe", "dqpid-deliver", "dqpid-publish"]
    for i, (user, agent_id) in enumerate(agents.items()):
        parts = fixed if agent_id is None else {**fixed, "agent": agent_id}
        rules.append(_rule(f"dqpid-gains-{i}", ["put"], ["ingress"],
                           [topics.wildcard(topics.AGENT_GAINS, **parts)]))
        subjects.append({"id": f"dqpid-agent-{i}", "usernames": [user]})
        policies.append({"id": f"dqpid-agent-{i}", "subjects": [f"dqpid-agent-{i}"],
                         "rules": [*base, f"dqpid-gains-{i}"]})
    if services:
        subjects.append({"id": "dqpid-services", "usernames": list(services)})
        policies.append({"id": "dqpid-services", "subjects": ["dqpid-services"], "rules": base})
    return {"enabled": True, "default_permission": "deny", "rules": rules,
            "subjects": subjects, "policies": policies}


def _rule(rid: str, messages: Iterable[str], flows: list[str], keys: list[str]) -> dict[str, Any]:
    return {"id": rid, "permission": "allow", "messages": list(messages), "flows": flows,
            "key_exprs": keys}


def _user_ok(user: str) -> bool:
    return bool(user) and ":" not in user and user.strip() == user


@contextmanager
def open_session(cfg: zenoh.Config) -> Iterator[zenoh.Session]:
    """Open a session that is closed on every exit path (a failure to open is a BusError)."""
    opened = False
    try:
        with zenoh.open(cfg) as session:
            opened = True
            yield session
    except zenoh.ZError as exc:
        if opened:
            raise
        raise BusError(f"cannot open Zenoh session: {exc}") from exc


def free_tcp_port() -> int:
    """A TCP port on 127.0.0.1 that was free a moment ago (for tests and local runs)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def loopback(port: int) -> str:
    """The loopback TCP endpoint for `port`."""
    return f"tcp/127.0.0.1:{port}"


def _undeclare(entity: Any) -> None:
    # Zenoh's stubs leave undeclare()/drop() unannotated; calling them through Any keeps mypy
    # strict elsewhere.
    entity.undeclare()


def _drop(query: Any) -> None:
    query.drop()


def _matching(publisher: Any) -> bool:
    # zenoh 1.10 returns a MatchingStatus object here (always truthy), not the bool its stub says.
    return bool(publisher.matching_status.matching)


class RejectCounter:
    """Thread-safe counts of rejected payloads by reason (MessageError reasons + queue_full)."""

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
    """Publishes messages on one key with the QoS and payload type the topic table gives it."""

    def __init__(self, session: zenoh.Session, key: str) -> None:
        spec, _ = topics.match(key)
        if spec.kind != "pubsub":
            raise BusError(f"{key!r} is a {spec.kind} key, not a publish/subscribe topic")
        self.key = key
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
        self._pub.put(encode_message(msg))

    def wait_matched(self, timeout_s: float) -> bool:
        """Wait until a subscriber matches this key (True) or the timeout passes (False)."""
        deadline = time.monotonic() + timeout_s
        while not _matching(self._pub):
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


@dataclass(frozen=True, slots=True)
class Delivery(Generic[M]):
    """A validated message as it arrived."""

    key: str
    message: M
    received_wall_ns: int


class Subscription(Generic[M]):
    """Decodes, validates and enqueues every sample on `key` into `inbox` (never raises)."""

    def __init__(
        self, session: zenoh.Session, key: str, expected: type[M] | None = None, *,
        inbox: queue.Queue[Delivery[M]] | None = None, rejects: RejectCounter | None = None,
    ) -> None:
        self.key = key
        self.expected = expected
        self.inbox: queue.Queue[Delivery[M]] = inbox if inbox is not None else queue.Queue()
        self.rejects = rejects if rejects is not None else RejectCounter()
        self._sub = session.declare_subscriber(key, self._on_sample)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        if sample.kind != zenoh.SampleKind.PUT:
            return
        try:
            msg: Any = decode_message(sample.payload.to_bytes(), self.expected)
        except MessageError as exc:
            self.rejects.add(exc.reason)
            return
        try:
            self.inbox.put_nowait(Delivery(str(sample.key_expr), msg, time.time_ns()))
        except queue.Full:
            self.rejects.add("queue_full")

    def close(self) -> None:
        _undeclare(self._sub)

    def __enter__(self) -> Subscription[M]:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


@dataclass(frozen=True, slots=True)
class PendingQuery(Generic[M]):
    """A validated request waiting for the service loop's reply (exactly one reply or decline).

    A request may be held (e.g. until the replay memory holds `min_seq`); the querier waits
    until its own timeout.
    """

    query: zenoh.Query
    reply_key: str
    message: M

    def reply(self, msg: Message) -> None:
        """Send the one reply and finalize the query (the querier stops waiting)."""
        try:
            self.query.reply(self.reply_key, encode_message(msg), encoding=zenoh.Encoding(ENCODING))
        finally:
            _drop(self.query)

    def decline(self) -> None:
        """Finalize without a reply (e.g. at shutdown); the querier sees "no reply" at once."""
        _drop(self.query)


class QueryServer(Generic[M]):
    """A queryable whose callback only decodes and enqueues requests; the loop replies."""

    def __init__(
        self, session: zenoh.Session, key: str, expected: type[M], *,
        inbox: queue.Queue[PendingQuery[M]] | None = None, rejects: RejectCounter | None = None,
    ) -> None:
        spec, _ = topics.match(key)
        if spec.kind != "query":
            raise BusError(f"{key!r} is a {spec.kind} key, not a queryable")
        self.key = key
        self.expected = expected
        self.inbox: queue.Queue[PendingQuery[M]] = inbox if inbox is not None else queue.Queue()
        self.rejects = rejects if rejects is not None else RejectCounter()
        self._queryable = session.declare_queryable(key, self._on_query)

    def _on_query(self, query: zenoh.Query) -> None:
        payload = query.payload
        try:
            msg = decode_message(payload.to_bytes() if payload is not None else b"", self.expected)
            self.inbox.put_nowait(PendingQuery(query, self.key, msg))
        except (MessageError, queue.Full) as exc:
            self.rejects.add(exc.reason if isinstance(exc, MessageError) else "queue_full")
            _drop(query)  # finalize now, so the querier is not left waiting for its timeout

    def close(self) -> None:
        _undeclare(self._queryable)

    def __enter__(self) -> QueryServer[M]:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def request(
    session: zenoh.Session, key: str, msg: Message, expected: type[M], *, timeout_s: float
) -> M:
    """Send one query and return the first valid reply; BusError if none arrives in time.

    Blocking: call it from a service loop, never from a callback.
    """
    replies = session.get(key, payload=encode_message(msg), timeout=timeout_s,
                          congestion_control=zenoh.CongestionControl.BLOCK)
    problems: list[str] = []
    for reply in replies:
        if reply.ok is None:
            problems.append(f"error reply: {reply.err.payload.to_bytes()!r}" if reply.err else "?")
            continue
        data: bytes = reply.ok.payload.to_bytes()
        try:
            answer: M = decode_message(data, expected)
        except MessageError as exc:
            problems.append(f"rejected reply ({exc.reason}): {exc.detail}")
            continue
        return answer
    detail = "; ".join(problems) if problems else "no reply"
    raise BusError(f"query {key!r} expected a {expected.__name__} within {timeout_s} s: {detail}")


def declare_alive(
    session: zenoh.Session, run: str, service: str, service_id: str
) -> zenoh.LivelinessToken:
    """This service's liveliness token (alive while the session is; use it in a with-block)."""
    return session.liveliness().declare_token(topics.alive(run, service, service_id))


class LivelinessWatch:
    """Tracks which liveliness tokens under a key expression are alive (event-driven)."""

    def __init__(self, session: zenoh.Session, key_expr: str) -> None:
        self._alive: set[str] = set()
        self._changed = threading.Condition()
        self._sub = session.liveliness().declare_subscriber(key_expr, self._on_sample,
                                                            history=True)

    def _on_sample(self, sample: zenoh.Sample) -> None:
        with self._changed:
            if sample.kind == zenoh.SampleKind.PUT:
                self._alive.add(str(sample.key_expr))
            else:
                self._alive.discard(str(sample.key_expr))
            self._changed.notify_all()

    def alive(self) -> frozenset[str]:
        with self._changed:
            return frozenset(self._alive)

    def wait_for(self, keys: Iterable[str], timeout_s: float) -> frozenset[str]:
        """Wait until every key is alive; return the keys still missing (empty: all alive)."""
        wanted = frozenset(keys)
        with self._changed:
            self._changed.wait_for(lambda: wanted <= self._alive, timeout=timeout_s)
            return wanted - self._alive

    def close(self) -> None:
        _undeclare(self._sub)

    def __enter__(self) -> LivelinessWatch:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def wait_alive(session: zenoh.Session, run: str, keys: Iterable[str], timeout_s: float) -> None:
    """Block until every liveliness token in `keys` is alive; BusError naming the missing ones."""
    with LivelinessWatch(session, topics.alive_all(run)) as watch:
        missing = watch.wait_for(keys, timeout_s)
    if missing:
        raise BusError(f"not alive after {timeout_s} s: {sorted(missing)}")
